"""How much room a lane-switching task leaves: the lookahead planner against the best hand-written rule.

The planner (actors/evaluation/planner.py) plays copies of the true simulator before every decision, so it is
the ceiling of what a policy could score; the rules (the expert, farthest-gap, guard-decides) are what a
learned policy must beat to have shown anything. Where the planner is not well above the best rule, the task
leaves learning nothing to find. Every policy plays the same seeds, ``--seed`` + k for k < ``--seeds``
(the development set by default, 20000+, which checkpoint selection also plays: a default is chosen there,
never on the test set the evaluation reports; common/config/seeds.py), and the room is the paired
difference, planner minus the best rule, with its standard error. The planner here is played with this
script's ``--horizon`` and ``--base``; the references' own planner (the evaluation table's) is left out.

The task is the one the `lanebus train` flags after ``--`` make (the default task without any), so a
candidate is judged exactly as it would be trained:

    python bench/planner_room.py                                # the default task, 30 seeds (slow)
    python bench/planner_room.py --seeds 6 -- --env.guard-gap-m 0
    python bench/planner_room.py --horizon 20 --out room.json -- --env.density 1.2 --env.cars 45
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
from dataclasses import asdict

from tqdm import tqdm

from lanebus.actors.evaluation.evaluate import (
    PLANNER,
    compare,
    play_episode,
    policy_by_name,
    reference_specs,
    summarize,
)
from lanebus.actors.evaluation.planner import LookaheadPlanner
from lanebus.actors.evaluation.rules import RULES
from lanebus.common.config import LANE_SWITCH_ID, RunConfig
from lanebus.common.config.options import from_dict, to_dict
from lanebus.common.config.seeds import DEV_SEED
from lanebus.common.envs.factory import make_env
from lanebus.common.threads import set_single_thread

RULE_NAMES = ("expert", *RULES)


def play_seed(job: tuple[str, int, int, str]) -> dict:
    """Every reference and the planner on one seed (rebuilt from plain data in a worker)."""
    set_single_thread()
    cfg_json, seed, horizon, base = job
    cfg = from_dict(RunConfig, json.loads(cfg_json))
    env = make_env(cfg.env)
    out = {name: asdict(play_episode(env, policy_by_name(name, env, cfg, seed=seed), seed))
           for name, _ in reference_specs(env) if name != PLANNER}
    planner = LookaheadPlanner(env, horizon, base)
    out["planner"] = asdict(play_episode(env, planner, seed))
    out["planner"]["copies"] = planner.copies
    env.close()
    return out


def room(per_seed: list[dict]) -> dict:
    """Per policy its summary; the best rule; the planner against it, paired."""
    from lanebus.actors.evaluation.evaluate import Episode

    names = list(per_seed[0])
    results = {n: summarize(n, [Episode(**{k: v for k, v in s[n].items() if k != "copies"}) for s in per_seed])
               for n in names}
    best = max(RULE_NAMES, key=lambda n: results[n].mean_return)
    diff, se, verdict = compare(results["planner"], results[best])
    return {"results": {n: r.as_dict() for n, r in results.items()}, "best_rule": best,
            "room": {"difference": diff, "stderr": se, "verdict": verdict}}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    flags = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=30, help="seeds every policy plays (default: 30)")
    ap.add_argument("--seed", type=int, default=DEV_SEED,
                    help=f"the first seed; seed k is this + k (default: {DEV_SEED}, the development set)")
    ap.add_argument("--horizon", type=int, default=12,
                    help="steps the planner's base rule drives each copy after its first action (default: 12)")
    ap.add_argument("--base", default="guard-decides", choices=list(RULES),
                    help="the rule that drives the planner's copies (default: guard-decides)")
    ap.add_argument("--processes", type=int, default=0, help="worker processes (0: one per core; default: 0)")
    ap.add_argument("--out", help="also write the per-policy results and the room as JSON here")
    args = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    for name in ("seeds", "horizon"):
        if getattr(args, name) < (1 if name == "seeds" else 0):
            ap.error(f"--{name} must be at least {1 if name == 'seeds' else 0}, got {getattr(args, name)}")
    from lanebus.deploy.cli.commands import build_parser, resolve_config

    cfg = resolve_config(build_parser().parse_args(["train", *flags]))
    if cfg.env.id != LANE_SWITCH_ID:
        ap.error(f"the planner plays lane switching ({LANE_SWITCH_ID}), not {cfg.env.id}")
    jobs = [(json.dumps(to_dict(cfg)), args.seed + k, args.horizon, args.base) for k in range(args.seeds)]
    workers = args.processes or min(len(jobs), len(os.sched_getaffinity(0)))
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        per_seed = list(tqdm(pool.imap(play_seed, jobs), total=len(jobs), unit="seed", desc="planner and rules"))
    found = room(per_seed)
    print(f"task: `lanebus train {' '.join(flags)}`; seeds {args.seed}..{args.seed + args.seeds - 1}; "
          f"planner: horizon {args.horizon}, base {args.base}")
    print(f"{'policy':<15} {'mean return':>11} {'± s.e.':>7} {'crash rate':>10} {'lane chg':>8}")
    for name, r in found["results"].items():
        mark = " ^" if name == found["best_rule"] else ""
        print(f"{name + mark:<15} {r['mean_return']:>11.2f} {r['stderr_return']:>7.2f} {r['crash_rate']:>10.2f} "
              f"{r['lane_changes']:>8.1f}")
    rm = found["room"]
    print(f"room: planner - {found['best_rule']} (the best rule) = {rm['difference']:+.2f} ± {rm['stderr']:.2f} "
          f"(paired s.e.) -> {rm['verdict']}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"task": flags, "seeds": [args.seed, args.seeds], "horizon": args.horizon, "base": args.base,
                       **found}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
