"""Checkpoint selection, checked after the fact: a run's kept (best-scoring) weights beside its last ones.

For each run folder given, the checkpoint's weights (what checkpoint selection kept) and the last
weights the learner had (the acting network in its ``resume.safetensors``: DQN's ``q/``, the
on-policy learners' ``policy/``) play the run's own evaluation seeds (``--eval.seed`` + k, k <
``--eval.episodes``, from its config.json) greedily. It prints one row per run and, over the runs
whose two sets of weights differ, the mean of (kept - last) with its standard error across runs: a
negative mean says selection, with that run's settings, kept worse weights than simply stopping.

    python bench/best_vs_last.py runs/figures/dqn-20k-sel-*            # one or more run folders
    python bench/best_vs_last.py --episodes 100 runs/sb3/lanebus-dqn-s*  # more seeds than the run used
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch

from lanebus.actors.evaluation.evaluate import play_episode, policy_by_name, summarize
from lanebus.common.bus.weights import load_checkpoint
from lanebus.common.config import RunConfig
from lanebus.common.config.options import from_dict
from lanebus.common.envs.factory import make_env
from lanebus.learner.resume import ResumeState

# the acting network's name in each trainer's resume state (learner/dqn/trainer.py, learner/policy_gradient/onpolicy.py parts())
ACTING = {"dqn": "q", "reinforce": "policy", "ppo": "policy"}


def compare_run(run: Path, episodes: int | None) -> dict:
    cfg = from_dict(RunConfig, json.loads((run / "config.json").read_text()))
    if cfg.algo not in ACTING:
        raise SystemExit(f"{run}: algo {cfg.algo!r} has no single acting network to compare; "
                         f"choose runs of {sorted(ACTING)}")
    _, meta = load_checkpoint(run / "checkpoint.safetensors")
    env = make_env(cfg.env, seed=0)
    policy = policy_by_name("trained", env, cfg, run / "checkpoint.safetensors")
    n = episodes or cfg.eval.episodes
    seeds = [cfg.eval.seed + k for k in range(n)]
    kept = summarize("kept", [play_episode(env, policy, s) for s in seeds])
    ResumeState.load(run / "resume.safetensors").load_module(ACTING[cfg.algo], policy.net)
    last = summarize("last", [play_episode(env, policy, s) for s in seeds])
    return {"run": run.name, "selected": meta.get("selected", "?"), "kept_updates": meta.get("selected_updates"),
            "updates": meta.get("updates"), "kept": kept, "last": last}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="lanebus run folders (config.json, checkpoint.safetensors "
                                                           "and resume.safetensors in each)")
    parser.add_argument("--episodes", type=int, default=None,
                        help="evaluation episodes per set of weights (default: each run's --eval.episodes)")
    args = parser.parse_args()
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be >= 1")
    torch.set_num_threads(1)
    print("| run | kept (updates) | kept return ± s.e. | kept crash rate | last (updates) | last return ± s.e. | "
          "last crash rate | kept - last |")
    print("|---|---|---|---|---|---|---|---|")
    diffs = []
    for run in args.runs:
        for name in ("config.json", "checkpoint.safetensors", "resume.safetensors"):
            if not (run / name).is_file():
                raise SystemExit(f"{run}: no {name}; is it a finished lanebus run folder?")
        r = compare_run(run, args.episodes)
        k, last = r["kept"], r["last"]
        same = r["selected"] != "best" or r["kept_updates"] == r["updates"]
        diff = k.mean_return - last.mean_return
        if not same:
            diffs.append(diff)
        print(f"| {r['run']} | {r['selected']} ({r['kept_updates']}) | {k.mean_return:.2f} ± {k.stderr_return:.2f} | "
              f"{k.crash_rate:.2f} | last ({r['updates']}) | {last.mean_return:.2f} ± {last.stderr_return:.2f} | "
              f"{last.crash_rate:.2f} | {'the same weights' if same else f'{diff:+.2f}'} |", flush=True)
    if diffs:
        d = np.asarray(diffs)
        se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan")
        print(f"\nover the {len(d)} runs whose kept and last weights differ: kept - last = {d.mean():+.2f} ± {se:.2f} "
              f"(kept better in {int((d > 0).sum())}, last better in {int((d < 0).sum())})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
