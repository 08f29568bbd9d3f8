"""Which lane-switching task leaves learning the most room: the planner against the best rule, task by task.

For each candidate task (the `lanebus train` flags that make it) the planner (actors/evaluation/planner.py, on
copies of the true simulator) and every reference play the same seeds of the development set, as
``bench/planner_room.py`` plays one task; a row per task gives the best rule, the planner and the room between
them (paired over the seeds, with its standard error), and the crash rates. A default task is chosen on these
rows, never on the test set. The built-in candidates are the levers the seed describes: the lane-change guard
off (safety must be learned), a cost per lane change (comfort), the seed's seven lane-change primitives, wider
speed bands (traffic with more different ideas about the optimal speed) and denser traffic; ``--task
NAME=FLAGS`` adds one (repeatable; with it, only the named tasks are measured unless ``--with-builtin``).

    python bench/task_room.py --out rooms.json                   # every built-in candidate, 30 seeds each
    python bench/task_room.py --only default guard-off --seeds 10
    python bench/task_room.py --task cost-0.2="--env.lane-change-cost 0.2 --env.guard-gap-m 0" --seeds 30
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shlex
import sys
import time

from planner_room import play_seed, room  # bench/planner_room.py, beside this script
from tqdm import tqdm

from lanebus.actors.evaluation.rules import RULES
from lanebus.common.config import LANE_SWITCH_ID
from lanebus.common.config.options import to_dict
from lanebus.common.config.seeds import DEV_SEED

CANDIDATES = {
    "default": [],
    "guard-off": ["--env.guard-gap-m", "0"],
    "cost-0.1": ["--env.lane-change-cost", "0.1"],
    "guard-off+cost-0.1": ["--env.guard-gap-m", "0", "--env.lane-change-cost", "0.1"],
    "primitives": ["--env.actions", "primitives"],
    "primitives+guard-off": ["--env.actions", "primitives", "--env.guard-gap-m", "0"],
    "wide-speeds": ["--env.traffic-speeds", "0.4,10,14,0.4,19,24,0.2,28,34"],
    "denser": ["--env.density", "0.9", "--env.cars", "40"],
}


def _tasks(args, ap) -> dict[str, list[str]]:
    tasks = dict(CANDIDATES) if (args.with_builtin or not args.task) else {}
    for spec in args.task:
        name, sep, flags = spec.partition("=")
        if not sep or not name:
            ap.error(f"--task {spec!r}: give NAME=FLAGS, e.g. cost-0.2='--env.lane-change-cost 0.2'")
        tasks[name] = shlex.split(flags)
    if args.only:
        unknown = [n for n in args.only if n not in tasks]
        if unknown:
            ap.error(f"--only {' '.join(unknown)}: not a task here; choose from {list(tasks)}")
        tasks = {n: tasks[n] for n in args.only}
    return tasks


def measure(name: str, flags: list[str], args) -> dict:
    from lanebus.deploy.cli.commands import build_parser, resolve_config

    cfg = resolve_config(build_parser().parse_args(["train", *flags]))
    if cfg.env.id != LANE_SWITCH_ID:
        raise SystemExit(f"task {name}: the planner plays lane switching ({LANE_SWITCH_ID}), not {cfg.env.id}")
    jobs = [(json.dumps(to_dict(cfg)), args.seed + k, args.horizon, args.base) for k in range(args.seeds)]
    started = time.monotonic()
    with multiprocessing.get_context("spawn").Pool(args.processes or min(len(jobs), len(os.sched_getaffinity(0)))) as pool:
        per_seed = list(tqdm(pool.imap(play_seed, jobs), total=len(jobs), unit="seed", desc=name))
    return {"task": name, "flags": flags, "seconds": time.monotonic() - started, **room(per_seed)}


def row(found: dict) -> str:
    res, best, rm = found["results"], found["best_rule"], found["room"]
    crashes = " ".join(f"{n} {res[n]['crash_rate']:.2f}" for n in ("expert", *RULES, "planner"))
    return (f"| {found['task']} | `{' '.join(found['flags']) or '(no flag)'}` | {best} {res[best]['mean_return']:.2f} | "
            f"{res['planner']['mean_return']:.2f} | {rm['difference']:+.2f} ± {rm['stderr']:.2f} | {crashes} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", action="append", default=[], metavar="NAME=FLAGS",
                    help="a candidate task: its name and the `lanebus train` flags that make it (repeatable)")
    ap.add_argument("--with-builtin", action="store_true", help="with --task: the built-in candidates too")
    ap.add_argument("--only", nargs="+", metavar="NAME", help=f"measure only these tasks (built in: {list(CANDIDATES)})")
    ap.add_argument("--seeds", type=int, default=30, help="seeds every policy plays per task (default: 30)")
    ap.add_argument("--seed", type=int, default=DEV_SEED,
                    help=f"the first seed; seed k is this + k (default: {DEV_SEED}, the development set)")
    ap.add_argument("--horizon", type=int, default=12, help="the planner's horizon, steps after its first action (default: 12)")
    ap.add_argument("--base", default="guard-decides", choices=list(RULES), help="the planner's base rule (default: guard-decides)")
    ap.add_argument("--processes", type=int, default=0, help="worker processes (0: one per core; default: 0)")
    ap.add_argument("--out", help="also write every task's results as JSON here (rewritten after each task)")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.horizon < 0 or args.processes < 0:
        ap.error("--seeds must be at least 1, --horizon and --processes at least 0")
    tasks, found = _tasks(args, ap), []
    print(f"seeds {args.seed}..{args.seed + args.seeds - 1}; planner: horizon {args.horizon}, base {args.base}")
    print("| task | flags | best rule | planner | room (paired) | crash rates |\n|---|---|---|---|---|---|")
    for name, flags in tasks.items():
        found.append(measure(name, flags, args))
        print(row(found[-1]), flush=True)
        if args.out:
            with open(args.out, "w") as f:
                json.dump({"seeds": [args.seed, args.seeds], "horizon": args.horizon, "base": args.base,
                           "tasks": found}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
