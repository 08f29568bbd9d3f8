"""The references' episodes that ship with lanebus: the default task's, on its test seeds.

Every evaluation plays the trained policy beside the references (random, the constant policies, the expert,
the rules, the planner) on the same seeds; their episodes do not depend on training, so they are kept seed by
seed (actors/evaluation/reference_store.py). This script plays them for the default task (``lanebus train``
with no flag: its env, its ``--eval.seed`` and ``--eval.episodes``, the test set) and writes them into
``actors/evaluation/shipped_references/``, so that a first run of the default task, on a fresh clone, plays
only its own policy. Shipped episodes are found only while their key holds: the same env config, code the
references drive with and highway-env and gymnasium versions. Change any of them (tests/actors/evaluation
says so) and run this again; files of keys that no longer hold are removed, and a current file missing some
episodes (a reference added) gets only those. The planner is most of the cost (about 40 rule episodes'
worth of simulator steps per episode). ``bench/report.py`` runs it with the results page.

    python bench/references.py            # play what the shipped file lacks (all of it if its key is stale)
    python bench/references.py --check    # exit 1 if anything is missing, playing nothing
    python bench/references.py --force    # play every episode again
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict

from lanebus.actors.evaluation import reference_store
from lanebus.actors.evaluation.evaluate import evaluated_references, play_policies, references_key
from lanebus.common.config import RunConfig


def shipped_tasks() -> list[RunConfig]:
    """The run configs whose references ship: the default task."""
    return [RunConfig()]


def _missing(cfg: RunConfig, kept: dict) -> list[tuple[str, tuple, list[int]]]:
    seeds = [cfg.eval.seed + k for k in range(cfg.eval.episodes)]
    return [(name, spec, [s for s in seeds if s not in kept.get(name, {})]) for name, spec in evaluated_references(cfg)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--check", action="store_true",
                    help="play nothing: exit 0 if every shipped task's references are current and whole, else 1")
    ap.add_argument("--force", action="store_true", help="play every episode again even if the shipped ones are current")
    ap.add_argument("--processes", type=int, default=0,
                    help="worker processes (0: one per core, at most 8; default 0)")
    args = ap.parse_args(argv)
    if args.processes < 0:
        ap.error(f"--processes must be at least 0, got {args.processes}")
    folder, wanted, stale = reference_store.SHIPPED, set(), []
    for cfg in shipped_tasks():
        key = references_key(cfg)
        wanted.add(key)
        kept = {} if args.force else reference_store.read(folder / f"{key}.json")
        todo = [t for t in _missing(cfg, kept) if t[2]]
        print(f"{cfg.env.id} ({cfg.env.variant}), seeds {cfg.eval.seed}..{cfg.eval.seed + cfg.eval.episodes - 1}: "
              + ("current" if not todo else f"stale: {sum(len(t[2]) for t in todo)} episodes to play") + f" ({key})")
        if args.check or not todo:
            stale += [key] if todo else []
            continue
        played = play_policies(cfg, todo, args.processes, progress=True)
        about = {"task": "the default task (lanebus train with no flag)", "env": asdict(cfg.env),
                 "seeds": [cfg.eval.seed, cfg.eval.episodes], "written_by": "python bench/references.py"}
        if args.force:
            (folder / f"{key}.json").unlink(missing_ok=True)
        print(f"wrote {reference_store.save(key, played, folder, about)}")
    if not args.check:
        for old in folder.glob("*.json"):
            if old.stem not in wanted:
                old.unlink()
                print(f"removed {old.name} (a key that no longer holds)")
        for lock in folder.glob(".*.lock"):
            lock.unlink()
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
