"""Weight broadcast latency: the learner's publish until the new version acts in every actor, p50 and p99 ms.

For each number of actors (``--actors-list``, default 2 and 8) it runs ``lanebus train --env
CartPole-v1 --algo dqn --actors N --force-actors true`` (the whole distributed path: router, recorder,
learner, actors as processes; CartPole actors so that 8 of them fit on 2 cores, and a policy step of
microseconds, so a piece starts about every millisecond). The learner stamps each Weights message
(``Weights.wall_time``) as it builds it; each actor publishes, when it loads a new version at its
next piece start, ``weights/received_ms`` (arrival on its subscription − stamp) and
``weights/applied_ms`` (acting − stamp) in its metrics, and the run's archive holds them. The
actors' first load (an answer to their query at start) is left out. Per N: p50 / p99 over every
(actor, version) pair, and "in every actor" = per version the slowest actor's applied time, over
the versions every actor applied (an actor that was busy with a piece may skip a version).

Unix clocks on one host; across hosts the figure would include their clock offset.

    python bench/broadcast_latency.py                    # N = 2, 8; about 2 minutes
    python bench/broadcast_latency.py --actors-list 2 --steps 5000
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]


def run(n: int, steps: int, out: Path, seed: int) -> dict:
    from lanebus.deploy.observe.plot import load_run

    name = f"bcast-{n}"
    before = set(out.glob(f"{name}-*"))
    cmd = [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--algo", "dqn", "--actors", str(n),
           "--force-actors", "true", "--steps", str(steps), "--quiet", "--eval.episodes", "1",
           "--eval.select-every", "0", "--seed", str(seed), "--run", name, "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if res.returncode != 0:
        raise SystemExit(f"lanebus train failed ({' '.join(cmd)}):\n{res.stderr[-3000:]}")
    run_dir = max(set(out.glob(f"{name}-*")) - before)
    curves = load_run(run_dir)
    received, applied, by_version = [], [], {}
    for who, msgs in curves.by_publisher.items():
        if not who.startswith("actor/"):
            continue
        loads = [v for _, v in msgs if "weights/applied_ms" in v][1:]  # the first came from a query at start
        for v in loads:
            received.append(v["weights/received_ms"])
            applied.append(v["weights/applied_ms"])
            by_version.setdefault(int(v["weights/version"]), {})[who] = v["weights/applied_ms"]
    every = [max(d.values()) for d in by_version.values() if len(d) == n]
    learner = curves.learner[-1][1] if curves.learner else {}
    return {"run_dir": str(run_dir), "received": received, "applied": applied, "every": every,
            "broadcasts": int(learner.get("learner/weights_published", 0))}


def _p(xs: list[float]) -> str:
    return f"{np.percentile(xs, 50):.1f} / {np.percentile(xs, 99):.1f}" if xs else "n/a"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--actors-list", type=int, nargs="+", default=[2, 8],
                        help="numbers of actors to measure (default: 2 8)")
    parser.add_argument("--steps", type=int, default=20000, help="env steps of each run (default: 20000)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default: 0)")
    parser.add_argument("--out", type=Path, default=Path("/tmp/lanebus-bench/broadcast"),
                        help="folder for the run folders (default: /tmp/lanebus-bench/broadcast)")
    args = parser.parse_args()
    if min(args.actors_list) < 1 or args.steps < 1000:
        parser.error("every --actors-list N must be >= 1 and --steps >= 1000")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for n in tqdm(args.actors_list, desc="runs", unit="run", dynamic_ncols=True):
        rows[n] = run(n, args.steps, args.out, args.seed)
    print(f"\nweights broadcast, CartPole-v1 DQN actors on {os.cpu_count()} cores, {args.steps} env steps per run; "
          f"load average at the end {os.getloadavg()[0]:.2f}\n")
    print("| actors | broadcasts | loads measured | received p50 / p99 ms | applied p50 / p99 ms | "
          "in every actor p50 / p99 ms (versions) |")
    print("|---|---|---|---|---|---|")
    for n, r in rows.items():
        print(f"| {n} | {r['broadcasts']} | {len(r['applied'])} | {_p(r['received'])} | {_p(r['applied'])} | "
              f"{_p(r['every'])} ({len(r['every'])}) |")
    print("\nreceived: publish stamp to arrival at the actor; applied: to acting with it (next piece start); "
          "goal p50 < 10 ms")
    (args.out / "broadcast_latency.json").write_text(json.dumps({str(n): r for n, r in rows.items()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
