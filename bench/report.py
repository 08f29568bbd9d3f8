"""The project's current figures in one page: runs the learning references and the benchmarks, rewrites docs/results.md.

One command measures every figure the documentation reports, each beside its goal, and writes them into one
generated page (``--out``, default docs/results.md) with the pictures beside it (docs/figures/results_*.png):

- **Learning**: the default ``lanebus train`` (DQN on lanebus/LaneSwitch-v0 at its default budget), its
  greedy policy beside always-stay, the expert and random on the default evaluation seeds (mean ± s.e., the
  paired differences, crashes, speed), its learning curve (``lanebus plot``) and frames of its greedy policy
  driving (``lanebus eval --video``); a CartPole DQN run (deploy/configs/cartpole_dqn.toml) as the fast sanity line.
- **Speed**: bench/env_speed.py (fast simulator ÷ stock), bench/learner_throughput.py (DQN updates/s ÷
  stable-baselines3's when it is installed; transitions/s taken in), bench/actor_efficiency.py,
  bench/broadcast_latency.py and bench/sb3_side_by_side.py (when stable-baselines3 is installed).
- **What a default run prints**: the default run's own output, verbatim.
- **Test suite**: the time of ``python -m pytest -m "not slow"`` and ``python -m pytest``, only with ``--suite``.

Every figure is parsed from the tool's own output (summary.json of a run folder, a bench's JSON, a bench's
printed summary), never typed in. A stage that fails leaves its rows saying "failed" with its command, the
report goes on, and the exit code is 1 at the end. Each command runs in a network namespace of its own
(``unshare -rn``, loopback only) where the machine allows it, so another run on this machine's port 7450
cannot collide with the report's; the commands shown are what measures each figure alone. Run folders and
logs go to ``--work`` (default runs/report/<UTC time>/).

    python bench/report.py                  # full size: each bench's defaults, the default run's budget (~30-40 min)
    python bench/report.py --quick          # every budget shrunk: about 10 minutes on 2 cores
    python bench/report.py --suite          # and the test suite's two timings (25-45 minutes more)
    python bench/report.py --quick --only learning --out /tmp/results.md   # some stages; the rest say "not measured"
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import os
import shlex
import sys
import time
from pathlib import Path

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:  # loaded by its path (tests/bench/test_report.py) rather than run as a script
    sys.path.insert(0, HERE)

# the report's parts, one role each: report_core (rows, stages, results), report_stages (what runs at each size),
# report_parse (figures out of each tool's output), report_run (running a stage), report_page (the page),
# report_machine (the header's machine and commit); this module is the command line and main
from report_core import ROOT, SIZES, Stage, duration
from report_machine import git_state, machine
from report_page import render
from report_run import netns_prefix, run_stage
from report_stages import BUDGETS, SECTIONS, build_stages, select

__all__ = ["BUDGETS", "main"]  # BUDGETS: what tests/bench/test_report.py changes to make a stage fail


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="every budget shrunk: about 10 minutes on 2 cores")
    parser.add_argument("--size", choices=SIZES, default=None,
                        help="full (default), quick (= --quick) or tiny (the report's own test: seconds-long runs)")
    parser.add_argument("--suite", action="store_true",
                        help='also time `python -m pytest -m "not slow"` and `python -m pytest` (many minutes)')
    parser.add_argument("--only", nargs="+", metavar="NAME",
                        help=f"run only these sections ({', '.join(SECTIONS)}) or stages; the others' rows say "
                             "not measured")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md",
                        help="the page to write (default: docs/results.md); its pictures go to figures/ beside it")
    parser.add_argument("--work", type=Path, default=None,
                        help="folder for run folders and logs (default: runs/report/<UTC time>)")
    return parser


def progress(text: str) -> None:
    print(f"report: {text}", file=sys.stderr, flush=True)


def _environment(work: Path) -> dict:
    """The commands' environment: their own credentials folder under ``work``, the checkout on PYTHONPATH."""
    creds = work / "credentials"
    creds.mkdir(mode=0o700, exist_ok=True)
    return {**os.environ, "LANEBUS_CREDENTIALS_DIR": str(creds), "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}


def _run_all(stages: list[Stage], ctx: dict, env: dict, netns: list[str]) -> None:
    """The skipped stages' rows first, then every other stage in order, each with its progress lines."""
    todo = [s for s in stages if not s.skip]
    for s in stages:
        if s.skip:
            run_stage(s, ctx, env, netns, progress)
    for i, s in enumerate(todo, 1):
        progress(f"[{i}/{len(todo)}] {s.title}: {s.shown}")
        run_stage(s, ctx, env, netns, progress)
        took = duration(s.result.seconds) if s.result else "0 s"
        progress(f"[{i}/{len(todo)}] {'FAILED' if s.error else 'done'} in {took}"
                 + (f": {s.error}" if s.error else (f": {s.rows[-1].what}: {s.rows[-1].figure}" if s.rows else "")))


def _write(page: str, out: Path) -> None:
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page)
    tmp.replace(out)


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.quick and args.size not in (None, "quick"):
        parser.error("--quick and --size are one choice: give one of them")
    size = "quick" if args.quick else (args.size or "full")
    start_utc = dt.datetime.now(dt.timezone.utc)
    work = (args.work or ROOT / "runs" / "report" / start_utc.strftime("%Y%m%d-%H%M%S")).resolve()
    out = args.out.resolve()
    figures = out.parent / "figures"
    work.mkdir(parents=True, exist_ok=True)
    figures.mkdir(parents=True, exist_ok=True)
    sb3 = importlib.util.find_spec("stable_baselines3") is not None
    stages, ctx = build_stages(size, work, figures, args.suite, sb3)
    select(stages, args.only)
    env = _environment(work)
    netns = netns_prefix()
    # as typed: the interpreter's own argv (python, the script, the flags); called in-process, the flags given
    command = shlex.join(sys.orig_argv if argv is None else ["python", "bench/report.py", *argv])
    load_before = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    commit = git_state()
    progress(f"{size} size, work folder {work}; load average {load_before}"
             + ("" if netns else "; no network namespace here, the runs share this machine's ports"))
    t0 = time.monotonic()
    _run_all(stages, ctx, env, netns)
    head = {"command": command, "commit": commit, "date": start_utc.strftime("%Y-%m-%d %H:%M"),
            "machine": machine(), "load_before": load_before,
            "load_after": ", ".join(f"{x:.2f}" for x in os.getloadavg()), "size": size,
            "seconds": time.monotonic() - t0, "netns": bool(netns), "work": work}
    _write(render(stages, ctx, head, out), out)
    failed = [s for s in stages if s.error]
    progress(f"wrote {out} in {duration(head['seconds'])}"
             + (f"; {len(failed)} stage(s) failed: {', '.join(s.key for s in failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
