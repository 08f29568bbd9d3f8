"""The references' results that ship with lanebus: the default task's, on its evaluation seeds.

Every evaluation plays the trained policy beside the references (random, the constant policies, the expert) on
the same seeds; their results do not depend on training, so they are kept
(actors/evaluation/reference_store.py). This script plays them for the default task (``lanebus train`` with no
flag: its env, its ``--eval.seed`` and ``--eval.episodes``) and writes them into
``actors/evaluation/shipped_references/``, so that a first run of the default task, on a fresh clone, plays
only its own policy. A shipped result is found only while its key holds: the same env config, seeds, code
the references drive with and highway-env and gymnasium versions. Change any of them (tests/actors/evaluation
says so) and run this again; files of keys that no longer hold are removed. ``bench/report.py`` runs it
with the results page.

    python bench/references.py            # play them if the shipped ones are stale (100 episodes each)
    python bench/references.py --check    # exit 1 if they are stale, playing nothing
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict

from lanebus.actors.evaluation import reference_store
from lanebus.actors.evaluation.evaluate import evaluate_run, references_key
from lanebus.common.config import RunConfig


def shipped_tasks() -> list[RunConfig]:
    """The run configs whose references ship: the default task."""
    return [RunConfig()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--check", action="store_true",
                    help="play nothing: exit 0 if every shipped task's references are current, else 1")
    ap.add_argument("--force", action="store_true", help="play them again even if the shipped ones are current")
    ap.add_argument("--processes", type=int, default=0,
                    help="worker processes (0: one per core, at most 8; default 0)")
    args = ap.parse_args(argv)
    if args.processes < 0:
        ap.error(f"--processes must be at least 0, got {args.processes}")
    folder = reference_store.SHIPPED
    wanted = {}
    for cfg in shipped_tasks():
        key = references_key(cfg)
        wanted[key] = cfg
        current = (folder / f"{key}.json").is_file()
        print(f"{cfg.env.id} ({cfg.env.variant}), seeds {cfg.eval.seed}..{cfg.eval.seed + cfg.eval.episodes - 1}: "
              f"{'current' if current else 'stale'} ({key})")
        if args.check or (current and not args.force):
            continue
        results = evaluate_run(cfg, None, progress=True, processes=args.processes, cache=False)
        about = {"task": "the default task (lanebus train with no flag)", "env": asdict(cfg.env),
                 "seeds": [cfg.eval.seed, cfg.eval.episodes], "written_by": "python bench/references.py"}
        path = reference_store.save(key, [r.as_dict() for r in results], folder, about)
        print(f"wrote {path}")
    stale = [k for k in wanted if not (folder / f"{k}.json").is_file()]
    if not args.check:
        for old in folder.glob("*.json"):
            if old.stem not in wanted:
                old.unlink()
                print(f"removed {old.name} (a key that no longer holds)")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
