"""lanebus DQN beside stable-baselines3 DQN on the same task, budget and recipe, one after the other.

SB3 runs highway-env's published DQN recipe (MLP 256-256, lr 5e-4, gamma 0.8,
buffer 15000, batch 32, one update per step, target update every 50 updates,
learning starts at 200) in one process with one torch thread, as its users run
it; lanebus runs `lanebus train --algo dqn` with the same hyperparameters (its
defaults) on this machine's cores. Both greedy policies then play the same
fixed evaluation seeds. Needs `pip install stable-baselines3`.

    python bench/sb3_side_by_side.py                   # 20k env steps each: about 12 minutes on 2 cores
    python bench/sb3_side_by_side.py --steps 5000 --out /tmp/sb3
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from common.run_folder import RunFolder


class _SB3Greedy:
    def __init__(self, model):
        self.model = model

    def select_action(self, obs):
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action), 0.0


def run_sb3(steps: int, seed: int, eval_seed: int, episodes: int) -> dict:
    import torch
    from stable_baselines3 import DQN

    from actors.evaluate import play_episode, summarize
    from common.config import EnvConfig
    from common.envs import make_env

    torch.set_num_threads(1)
    env = make_env(EnvConfig(), seed=seed)
    model = DQN("MlpPolicy", env, policy_kwargs=dict(net_arch=[256, 256]), learning_rate=5e-4, buffer_size=15000,
                learning_starts=200, batch_size=32, gamma=0.8, train_freq=1, gradient_steps=1,
                target_update_interval=50, exploration_fraction=0.1, exploration_final_eps=0.05, seed=seed,
                device="cpu", verbose=0)
    start = time.monotonic()
    model.learn(total_timesteps=steps)
    train_s = time.monotonic() - start
    eval_env = make_env(EnvConfig())
    result = summarize("sb3 dqn (greedy)", [play_episode(eval_env, _SB3Greedy(model), eval_seed + k)
                                            for k in range(episodes)])
    return {"eval": result.as_dict(), "train_seconds": train_s, "steps": steps}


def run_lanebus(steps: int, seed: int, out: Path, episodes: int, actors: int, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "deploy.cli", "train", "--algo", "dqn", "--steps", str(steps), "--seed", str(seed),
           "--run", "lanebus-dqn", "--out", str(out), "--eval.episodes", str(episodes), "--quiet", *extra]
    if actors:
        cmd += ["--actors", str(actors)]
    start = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - start
    if res.returncode != 0:
        raise SystemExit(f"lanebus train failed:\n{res.stderr[-3000:]}")
    summary = json.loads(sorted(out.glob("lanebus-dqn-*/summary.json"))[-1].read_text())
    summary["command_seconds"] = wall
    summary["actors"] = json.loads(RunFolder(summary["run_dir"]).config.read_text())["actors"]
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000, help="env steps of each training run (default: 20000)")
    parser.add_argument("--seed", type=int, default=0, help="training seed of both (default: 0)")
    parser.add_argument("--episodes", type=int, default=30, help="evaluation episodes, seeds 10000+k (default: 30)")
    parser.add_argument("--actors", type=int, default=0, help="lanebus actors (default 0: one per core)")
    parser.add_argument("--out", type=Path, default=Path("runs/sb3"), help="folder for lanebus's run folder")
    parser.add_argument("--lanebus-args", default="", metavar="FLAGS",
                        help="more `lanebus train` flags, one string (e.g. \"--eval.select-every 0\": keep the last "
                             "weights, as SB3 does, instead of scoring checkpoints while training)")
    args = parser.parse_args()
    sb3 = run_sb3(args.steps, args.seed, 10_000, args.episodes)
    print(f"sb3: trained in {sb3['train_seconds']:.0f} s", flush=True)
    lb = run_lanebus(args.steps, args.seed, args.out, args.episodes, args.actors, shlex.split(args.lanebus_args))
    by_name = {r["policy"]: r for r in lb["eval"]}
    rows = [("lanebus dqn (greedy)", by_name["dqn (greedy)"], lb["train_seconds"]),
            ("sb3 dqn (greedy)", sb3["eval"], sb3["train_seconds"])]
    rows += [(name, by_name[name], None) for name in ("always-stay", "expert") if name in by_name]
    print(f"\n{args.steps} env steps each, {args.episodes} fixed eval seeds; lanebus with "
          f"{lb['actors']} actor processes\n")
    print("| policy | mean return ± s.e. | crash rate | mean speed m/s | training wall time | env steps/s |")
    print("|---|---|---|---|---|---|")
    for name, r, wall in rows:
        timing = f"{wall:.0f} s | {args.steps / wall:.0f}" if wall else " | "
        print(f"| {name} | {r['mean_return']:.2f} ± {r['stderr_return']:.2f} | {r['crash_rate']:.2f} | "
              f"{r['mean_speed']:.2f} | {timing} |")
    ratio = lb["train_seconds"] / sb3["train_seconds"]
    diff = by_name["dqn (greedy)"]["mean_return"] - sb3["eval"]["mean_return"]
    se = float(np.hypot(by_name["dqn (greedy)"]["stderr_return"], sb3["eval"]["stderr_return"]))
    print(f"\nwall-time ratio lanebus / sb3: {ratio:.2f} (goal <= 0.5); return lanebus - sb3: {diff:+.2f} ± {se:.2f}")
    (args.out / "sb3_side_by_side.json").write_text(json.dumps({"sb3": sb3, "lanebus": lb, "ratio": ratio}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
