"""What `lanebus train --algo X` reaches on lane switching with its default budget, per algorithm.

Runs each algorithm's default training run one after another (each uses every free
core) and prints a markdown table: greedy evaluation over the fixed seeds beside
always-stay, crash rates, and wall time.

    python bench/lane_switch_figures.py                 # all five, about 20 minutes on 2 cores
    python bench/lane_switch_figures.py --algos dqn ppo --out /tmp/figures
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from common.config import ALGOS


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS, help="algorithms to run")
    parser.add_argument("--out", default="runs/figures", help="folder for the run folders")
    parser.add_argument("extra", nargs="*", help="more `lanebus train` flags, after --")
    args = parser.parse_args()
    rows = ["| algo | eval mean return | always-stay | crash rate (trained / stay) | env steps | wall time |",
            "|---|---|---|---|---|---|"]
    for algo in args.algos:
        out = Path(args.out) / algo
        start = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "deploy.cli", "train", "--algo", algo, "--run", algo,
                              "--out", str(out), "--quiet", *args.extra], capture_output=True, text=True)
        wall = time.monotonic() - start
        if res.returncode != 0:
            print(f"{algo} failed:\n{res.stderr[-3000:]}", file=sys.stderr)
            rows.append(f"| {algo} | failed | | | | {wall:.0f} s |")
            continue
        summary = json.loads(sorted(out.glob(f"{algo}-*/summary.json"))[-1].read_text())
        trained, stay = summary["eval"]
        rows.append(f"| {algo} | {trained['mean_return']:.2f} ± {trained['std_return']:.2f} | "
                    f"{stay['mean_return']:.2f} ± {stay['std_return']:.2f} | "
                    f"{trained['crash_rate']:.2f} / {stay['crash_rate']:.2f} | "
                    f"{int(summary['learner']['learner/env_steps'])} | {wall:.0f} s |")
        print(rows[-1], flush=True)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
