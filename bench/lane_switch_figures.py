"""Lane switching for every algorithm: each one's training run, its evaluation beside every reference.

Runs `lanebus train` for each experiment one after another (each uses every
core), or with ``--collect`` only reads run folders already there, then prints
a markdown table (greedy policy and references on the same fixed seeds, 100 by default; mean
± standard error, crash rate, mean speed, lane changes) and draws the learning
curves into a PNG (deploy/observe/plot.py, as `lanebus plot` does).

    python bench/lane_switch_figures.py                         # the default budget, all five algorithms
    python bench/lane_switch_figures.py --budget long           # the documented longer budgets
    python bench/lane_switch_figures.py --collect --out runs/figures --png docs/curves.png
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

from lanebus.actors.evaluation.evaluate import EvalResult, compare
from lanebus.deploy.observe.plot import plot_archives

CURVES_TITLE = "lane switching: mean return of the last 20 episodes"

# name -> `lanebus train` flags; "default" is each algorithm's default budget (16000 env steps). Most long DQN
# runs keep their last weights (--eval.select-every 0), as the long recipes in deploy/configs/ do
# (docs/algorithms.md, "Which weights the checkpoint keeps").
EXPERIMENTS = {
    "default": {algo: ["--algo", algo] for algo in ("dqn", "reinforce", "ppo", "hillclimb", "es")},
    "long": {
        "dqn-20k": ["--algo", "dqn", "--steps", "20000", "--eval.select-every", "0"],
        "dqn-20k-g09": ["--algo", "dqn", "--steps", "20000", "--eval.select-every", "0", "--dqn.gamma", "0.9"],
        "dqn-20k-double": ["--algo", "dqn", "--steps", "20000", "--eval.select-every", "0", "--dqn.double", "true"],
        "dqn-20k-n3": ["--algo", "dqn", "--steps", "20000", "--dqn.n-step", "3", "--eval.select-every", "0"],
        "dqn-20k-sel": ["--algo", "dqn", "--steps", "20000", "--eval.select-every", "2000", "--eval.select-episodes", "10"],
        "dqn-lanes-20k": ["--algo", "dqn", "--steps", "20000", "--env.observation", "lanes", "--eval.select-every", "0"],
        "dqn-occ-20k": ["--algo", "dqn", "--steps", "20000", "--eval.select-every", "0", "--env.observation", "occupancy"],
        "dqn-40k": ["--config", "deploy/configs/lane_switch_dqn.toml"],
        "dqn-duel-20k": ["--algo", "dqn", "--steps", "20000", "--dqn.dueling", "true", "--eval.select-every", "0"],
        "dqn-duel-50k": ["--algo", "dqn", "--steps", "50000", "--dqn.dueling", "true", "--dqn.buffer-size", "50000",
                         "--dqn.lr-end-fraction", "0.1", "--eval.select-every", "5000", "--eval.select-episodes", "20"],
        "dqn-duel-lanes-50k": ["--algo", "dqn", "--steps", "50000", "--dqn.dueling", "true", "--dqn.buffer-size",
                               "50000", "--dqn.lr-end-fraction", "0.1", "--eval.select-every", "5000",
                               "--eval.select-episodes", "20", "--env.observation", "lanes"],
        "dqn-kr-50k": ["--config", "deploy/configs/lane_switch_dqn_50k.toml"],
        "dqn-kr-per-50k": ["--config", "deploy/configs/lane_switch_dqn_50k.toml", "--dqn.prioritized", "true"],
        "ppo-50k": ["--algo", "ppo", "--steps", "50000"],
        "ppo-recipe-50k": ["--config", "deploy/configs/lane_switch_ppo.toml"],
        "ppo-kr-cp20-mask": ["--config", "deploy/configs/lane_switch_ppo.toml", "--env.observation", "kinematics+road",
                             "--env.crash-penalty", "20", "--env.mask-no-ops", "true"],
        "ppo-50k-b": ["--algo", "ppo", "--steps", "50000", "--ppo.gamma", "0.9", "--ppo.entropy-coef", "0.01",
                      "--ppo.lr", "3e-4"],
        "reinforce-30k": ["--algo", "reinforce", "--steps", "30000"],
        "reinforce-mask-30k": ["--algo", "reinforce", "--steps", "30000", "--env.mask-no-ops", "true"],
        "es-20k": ["--algo", "es", "--steps", "20000"],
        "hillclimb-20k": ["--algo", "hillclimb", "--steps", "20000"],
    },
}


def _versus(a: dict, b: dict) -> str:
    diff, se, verdict = compare(EvalResult(**a), EvalResult(**b))
    return f"{diff:+.2f} ± {se:.2f} {verdict}"


def row(name: str, summary: dict, wall: float | None) -> str:
    ev = {r["policy"]: r for r in summary["eval"]}
    trained = next(r for r in summary["eval"] if r["policy"].endswith("(greedy)"))
    best = max((r for r in summary["eval"] if r["policy"].startswith("always-")), key=lambda r: r["mean_return"])
    steps = int(summary["learner"].get("learner/env_steps", 0))
    took = f"{wall:.0f} s" if wall else f"{summary['train_seconds']:.0f} s"
    return (f"| {name} | {trained['mean_return']:.2f} ± {trained['stderr_return']:.2f} | "
            f"{_versus(trained, best)} | {_versus(trained, ev['expert'])} | {trained['crash_rate']:.2f} | "
            f"{trained['mean_speed']:.2f} | {trained['lane_changes']:.1f} | {steps} | {took} |")


def references(summary: dict) -> str:
    rows = ["| reference | return ± s.e. | crash rate | speed m/s | lane changes |", "|---|---|---|---|---|"]
    for r in summary["eval"]:
        if not r["policy"].endswith("(greedy)"):
            rows.append(f"| {r['policy']} | {r['mean_return']:.2f} ± {r['stderr_return']:.2f} | "
                        f"{r['crash_rate']:.2f} | {r['mean_speed']:.2f} | {r['lane_changes']:.1f} |")
    return "\n".join(rows)


HEADER = ("| run | greedy return ± s.e. | vs best constant | vs expert | crash rate | speed m/s | lane changes | "
          "env steps | training time |\n|---|---|---|---|---|---|---|---|---|")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", default="default", choices=list(EXPERIMENTS), help="which experiment set")
    parser.add_argument("--only", nargs="+", help="run only these experiments of the set")
    parser.add_argument("--out", default="runs/figures", help="folder for the run folders")
    parser.add_argument("--collect", action="store_true", help="run nothing: tabulate the newest run folder "
                                                               "of each experiment under --out")
    parser.add_argument("--png", type=Path, help="also draw the learning curves into this PNG")
    parser.add_argument("extra", nargs="*", help="more `lanebus train` flags, after --")
    args = parser.parse_args()
    experiments = {k: v for k, v in EXPERIMENTS[args.budget].items() if not args.only or k in args.only}
    rows, run_dirs = [HEADER], []
    for name, flags in experiments.items():
        wall = None
        if not args.collect:
            start = time.monotonic()
            res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "train", *flags, "--run", name,
                                  "--out", args.out, "--quiet", *args.extra], capture_output=True, text=True)
            wall = time.monotonic() - start
            if res.returncode != 0:
                print(f"{name} failed:\n{res.stderr[-3000:]}", file=sys.stderr)
                rows.append(f"| {name} | failed | | | | | | | {wall:.0f} s |")
                continue
        found = sorted(p for p in Path(args.out).glob(f"{name}-*/summary.json")
                       if re.fullmatch(rf"{re.escape(name)}-\d{{8}}-\d{{6}}", p.parent.name))
        if not found:
            print(f"{name}: no finished run under {args.out}", file=sys.stderr)
            continue
        run_dirs.append(found[-1].parent)
        rows.append(row(name, json.loads(found[-1].read_text()), wall))
        print(rows[-1], flush=True)
    print("\n".join(rows))
    if run_dirs:
        print("\nreferences on the same seeds:\n" + references(json.loads((run_dirs[-1] / "summary.json").read_text())))
    if args.png and run_dirs:
        # what `lanebus plot RUN... --metric charts/mean_return --x steps --title ... -o PNG` draws
        plot_archives(run_dirs, args.png, metrics=["charts/mean_return"], x="steps", title=CURVES_TITLE)
        print(f"curves: {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
