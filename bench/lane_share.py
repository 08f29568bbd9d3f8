"""Where a lane-switching policy drives: the share of its steps in each lane, and of each action.

For each run folder given, the checkpoint's greedy policy plays the run's own evaluation seeds
(``--eval.seed`` + k, k < ``--episodes``) on the run's env (its config.json, the guard and
observation included); ``--expert`` adds the rule-based expert on the same seeds. At every decision
step it counts the ego's lane (0 is the leftmost) and the action taken, and how many lane changes
the guard refused (``info["guarded"]``), and the mean return. It tells apart runs that end at the
same return by where they drive: a policy that keeps to the outer lanes spends few of its steps in the
middle lane.

``--every K`` also plays the weights the run's archive recorded (every broadcast, with the default
``--record.weights-every 1``) at versions 0, K, 2K, ...: one row each, so it shows when a run
settled where it ended.

    python bench/lane_share.py runs/ppo-g2-s* --expert           # one or more run folders
    python bench/lane_share.py --episodes 100 runs/dqn-g2-s0-*
    python bench/lane_share.py --every 20 runs/ppo-g2-s0-*       # and its weights over training
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np
import torch

from lanebus.actors.evaluation.evaluate import greedy_policy, policy_by_name
from lanebus.common.archive.pieces import read_archive
from lanebus.common.bus import keys, wire
from lanebus.common.bus.weights import from_message
from lanebus.common.config import LANE_SWITCH_ID, RunConfig
from lanebus.common.config.options import from_dict
from lanebus.common.envs.factory import make_env


def lane_share(cfg: RunConfig, name: str, checkpoint: Path | None, episodes: int, weights=None) -> dict:
    """Fractions of the decision steps per lane and per action, refused lane changes per episode and the
    mean return; ``weights`` (a Weights message) instead of ``name``'s policy: the run's own network."""
    env = make_env(cfg.env, seed=0)
    policy = (policy_by_name(name, env, cfg, checkpoint) if weights is None
              else greedy_policy(cfg, from_message(weights), env))
    lanes, actions, guarded, steps, total = collections.Counter(), collections.Counter(), 0, 0, 0.0
    for k in range(episodes):
        obs, _ = env.reset(seed=cfg.eval.seed + k)
        done = False
        while not done:
            action, _ = policy.select_action(np.asarray(obs, dtype=np.float32))
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
            lanes[int(env.unwrapped.vehicle.lane_index[2])] += 1
            actions[int(action)] += 1
            guarded += int(bool(info.get("guarded", False)))
            steps += 1
    env.close()
    return {"lanes": {lane: c / steps for lane, c in sorted(lanes.items())},
            "actions": {a: c / steps for a, c in sorted(actions.items())}, "guarded": guarded / episodes,
            "return": total / episodes}


def archived_weights(run: Path, cfg: RunConfig, every: int):
    """(version, Weights) of the run's archive at versions 0, every, 2*every, ..., each version once."""
    seen: set[int] = set()
    for m in read_archive(run, {keys.weights(cfg.run)}):
        msg = wire.decode("Weights", m.data)
        version = int(msg.version)
        if version % every == 0 and version not in seen:
            seen.add(version)
            yield version, msg
    if not seen:
        raise SystemExit(f"{run}: its archive holds no weights on {keys.weights(cfg.run)!r}")


def percents(shares: dict[int, float]) -> str:
    """'42%, 6%, 52%': the shares of indices 0..max, a missing index as 0%."""
    return ", ".join(f"{100 * shares.get(i, 0.0):.0f}%" for i in range(max(shares, default=-1) + 1))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="lanebus run folders of lane switching (config.json and "
                                                           "checkpoint.safetensors in each)")
    parser.add_argument("--episodes", type=int, default=30, help="episodes per policy, the run's first evaluation "
                                                                 "seeds (default: 30)")
    parser.add_argument("--expert", action="store_true", help="also the rule-based expert, on the first run's env "
                                                              "and seeds")
    parser.add_argument("--every", type=int, default=0, metavar="K",
                        help="also the archived weights of versions 0, K, 2K, ... of each run, one row each "
                             "(default 0: only the checkpoint)")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be >= 1")
    if args.every < 0:
        parser.error(f"--every {args.every}: must be >= 0 (0: only the checkpoint)")
    torch.set_num_threads(1)
    rows = []
    for run in args.runs:
        for name in ("config.json", "checkpoint.safetensors"):
            if not (run / name).is_file():
                raise SystemExit(f"{run}: no {name}; is it a finished lanebus run folder?")
        cfg = from_dict(RunConfig, json.loads((run / "config.json").read_text()))
        if cfg.env.id != LANE_SWITCH_ID:
            raise SystemExit(f"{run}: env {cfg.env.id!r}; lane shares are for {LANE_SWITCH_ID}")
        rows.append((run.name, cfg, "trained", run / "checkpoint.safetensors", None))
        if args.every:
            rows += [(f"{run.name} v{v}", cfg, "trained", None, w) for v, w in archived_weights(run, cfg, args.every)]
    if args.expert:
        rows.append(("expert", rows[0][1], "expert", None, None))
    print("| policy | steps in lane 0, 1, 2 (0: leftmost) | actions 0, 1, 2 | refused changes per episode | "
          "mean return |")
    print("|---|---|---|---|---|")
    for label, cfg, name, checkpoint, weights in rows:
        r = lane_share(cfg, name, checkpoint, args.episodes, weights)
        print(f"| {label} | {percents(r['lanes'])} | {percents(r['actions'])} | {r['guarded']:.2f} | "
              f"{r['return']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
