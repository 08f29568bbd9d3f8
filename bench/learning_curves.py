"""Learning curves from run folders: the behaviour policy's mean return against env steps.

Reads each run's archive (the learner's `charts/mean_return`, the mean of its
last 20 episodes, against `learner/env_steps`) and draws the references of the
run's final evaluation (always-stay, the best constant policy, the expert) as
horizontal lines, so a curve can be read against what it must beat.

    python bench/learning_curves.py runs/figures/dqn-20k-* runs/figures/ppo-30k-* -o docs/curves.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common import keys, wire
from common.archive_index import read_archive

__all__ = ["learner_curve", "plot_runs"]


def learner_curve(run_dir: Path) -> tuple[list[float], list[float], str]:
    """(env steps, mean return) from the learner's metrics in ``run_dir``'s archive, and the run's name."""
    summary = json.loads((run_dir / "summary.json").read_text())
    run = Path(summary["run_dir"]).name.rsplit("-", 2)[0]
    topic = keys.metrics(run, "learner", 0)
    steps, returns = [], []
    for m in read_archive(run_dir, {topic}):  # every piece of the archive, in log-time order
        values = dict(wire.decode("Metrics", m.data).values)
        if "charts/mean_return" in values:
            steps.append(values["learner/env_steps"])
            returns.append(values["charts/mean_return"])
    return steps, returns, run


def plot_runs(run_dirs: list[Path], out: Path, title: str = "lane switching: mean return of the last 20 episodes"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    refs: dict[str, float] = {}
    for run_dir in run_dirs:
        steps, returns, run = learner_curve(run_dir)
        ax.plot(steps, returns, label=run, linewidth=1.4)
        for r in json.loads((run_dir / "summary.json").read_text())["eval"]:
            if r["policy"] == "expert" or r["policy"].startswith("always-"):
                refs.setdefault(r["policy"], r["mean_return"])
    best_constant = max((k for k in refs if k.startswith("always-")), key=refs.get, default=None)
    lines = [("expert", "expert", "--")]
    if best_constant:
        lines.append((best_constant, f"{best_constant}, the best constant", ":"))
    if "always-stay" in refs and best_constant != "always-stay":
        lines.append(("always-stay", "always-stay", "-."))
    for name, label, style in lines:
        if name in refs:
            ax.axhline(refs[name], color="k", linestyle=style, linewidth=1, label=f"{label} (eval {refs[name]:.2f})")
    ax.set_xlabel("env steps (all actors)")
    ax.set_ylabel("episode return (behaviour policy)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (each with summary.json and archive.mcap)")
    parser.add_argument("-o", "--out", type=Path, required=True, help="PNG file to write")
    parser.add_argument("--title", default="lane switching: mean return of the last 20 episodes", help="plot title")
    args = parser.parse_args()
    plot_runs(args.runs, args.out, args.title)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
