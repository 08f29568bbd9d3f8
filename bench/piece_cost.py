"""What one Rollout piece costs the learner before training: µs per stage, in this process.

Every piece an actor publishes goes through these on the learner's Zenoh delivery thread, under the
GIL its training thread also needs: ``wire.decode`` (protobuf), ``wire.check_rollout`` (the four
arrays as numpy views, their shapes), ``validation.check_rollout_contents`` (actor id, lengths,
actions in range, float32, finite, log-probabilities, flags), then, on the training thread,
``ReplayBuffer.add_rollout``. The piece is a lane-switch one (5x5 kinematics observations, 3
actions) of ``--unroll`` transitions. Each stage runs ``--calls`` times per repeat; the figure is
the best of ``--repeats`` (the least disturbed by other work on the machine).

To compare with other code, run it from that code's checkout beside this one, alternating:

    git worktree add /tmp/old <commit>
    PYTHONPATH=/tmp/old python /tmp/old/bench/piece_cost.py   # (or this file, if the old checkout lacks it)
    python bench/piece_cost.py
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _best_us(fn, calls: int, repeats: int) -> float:
    for _ in range(min(calls, 200)):
        fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--unroll", type=int, default=40,
                        help="transitions per piece, 1..40 (a lane-switch episode is 40; default: 40)")
    parser.add_argument("--calls", type=int, default=20000, help="calls of each stage per repeat (default: 20000)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats; the best is reported (default: 3)")
    args = parser.parse_args()
    if not 1 <= args.unroll <= 40:
        parser.error(f"--unroll {args.unroll} is out of range: it must be in 1..40")
    for name in ("calls", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} {getattr(args, name)} is out of range: it must be >= 1")

    from lanebus.common.bus import wire
    from lanebus.common.bus.validation import RolloutLimits, check_rollout_contents
    from lanebus.learner.dqn.replay_buffer import ReplayBuffer

    rng, t = np.random.default_rng(0), args.unroll
    payload = wire.Rollout(
        actor_id=0, actor_epoch=1, truncated=True,
        observations=wire.from_numpy(rng.standard_normal((t + 1, 5, 5)).astype(np.float32)),
        actions=wire.from_numpy(rng.integers(3, size=t).astype(np.int64)),
        rewards=wire.from_numpy(rng.random(t).astype(np.float32)),
        log_probs=wire.from_numpy(np.full(t, -1.0986, np.float32))).SerializeToString()
    limits = RolloutLimits(obs_shape=(5, 5), n_actions=3, actors=2, piece_steps=40, episode_steps=40, masks=False)
    replay = ReplayBuffer(15000, (5, 5), n_step=1, gamma=0.8)
    msg = wire.decode("Rollout", payload)
    arrays = wire.check_rollout(msg, (5, 5))
    stages = [
        ("wire.decode", lambda: wire.decode("Rollout", payload)),
        ("wire.check_rollout", lambda: wire.check_rollout(msg, (5, 5))),
        ("check_rollout_contents", lambda: check_rollout_contents(msg, arrays, limits)),
        ("ReplayBuffer.add_rollout", lambda: replay.add_rollout(arrays["observations"], arrays["actions"],
                                                                arrays["rewards"], False)),
    ]
    print(f"one piece of {t} lane-switch transitions, best of {args.repeats} x {args.calls} calls")
    total = 0.0
    for name, fn in stages:
        us = _best_us(fn, args.calls, args.repeats)
        total += us
        print(f"  {name:26s} {us:7.1f} µs")
    print(f"  {'all four':26s} {total:7.1f} µs  ({1e6 / total:,.0f} pieces/s, {t * 1e6 / total:,.0f} transitions/s "
          f"on one core if nothing else ran)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
