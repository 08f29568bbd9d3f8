"""Roles on cores: which CPU cores each process of a run gets (``--cores``).

`lanebus train --cores 0-7` pins each local actor to one core, round-robin over every core of the list
but the last, and the learner and recorder to that last core, so no actor competes with them; a
one-core list is shared by all (and says so). Per-role commands (``lanebus actor --cores 3``) pin
themselves with :func:`pin`.

    plan = plan_cores((0, 1, 2, 3), actors=5)
    plan.actors   # ((0,), (1,), (2,), (0,), (1,))
    plan.learner  # (3,)
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from common.config import format_cores

__all__ = ["CorePlan", "plan_cores", "default_actor_count", "pin"]


@dataclass(frozen=True)
class CorePlan:
    """The cores of each local process; ``note`` says in a line what was done."""

    actors: tuple[tuple[int, ...], ...]
    learner: tuple[int, ...]
    recorder: tuple[int, ...]
    note: str


def default_actor_count(cores: tuple[int, ...]) -> int:
    """`train --cores LIST --actors 0`: one actor per core the learner and recorder leave free (at least one)."""
    return max(len(cores) - 1, 1)


def plan_cores(cores: tuple[int, ...], actors: int) -> CorePlan:
    """Actor i on ``cores[i % (n-1)]``, learner and recorder on ``cores[-1]`` (n >= 2 cores and some actors)."""
    if not cores:
        raise ValueError("plan_cores needs at least one core")
    if actors == 0:
        return CorePlan((), cores, cores, f"learner and recorder on cores {format_cores(cores)} (no local actors)")
    if len(cores) == 1:
        return CorePlan(tuple(cores for _ in range(actors)), cores, cores,
                        f"one core: {actors} actor(s), the learner and the recorder share core {cores[0]}")
    service, free = cores[-1:], cores[:-1]
    placed = tuple((free[i % len(free)],) for i in range(actors))
    shared = f", {actors} actors round-robin on {len(free)} cores" if actors > len(free) else ""
    return CorePlan(placed, service, service,
                    f"actors on cores {format_cores(free[:actors])}{shared}; learner and recorder on core "
                    f"{service[0]}")


def pin(cores: tuple[int, ...]) -> None:
    """Run this process on ``cores`` only: every thread it has (imports start some: numpy's BLAS pool) and, by
    inheritance, every thread it starts from now on."""
    os.sched_setaffinity(0, cores)
    try:
        threads = os.listdir("/proc/self/task")
    except OSError:  # no /proc: the calling thread (and its future threads) only
        return
    for tid in threads:
        try:
            os.sched_setaffinity(int(tid), cores)
        except OSError:  # the thread ended meanwhile
            pass
