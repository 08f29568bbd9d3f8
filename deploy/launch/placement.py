"""Roles on cores: which CPU cores each process of a run gets (``--cores``).

`lanebus train --cores 0-7` pins each local actor to a core of its own among every core of the list but
the last, and the learner and recorder to that last core, so no actor competes with them. With as
many actors as cores or more, every core has its actors and the learner and recorder run on all of
them, where the scheduler gives them what they use (``--cores 0-1 --actors 2``: an actor on each core;
giving them a core of their own would put both actors on the other). A one-core list is shared by all
(and says so). Per-role commands (``lanebus actor --cores 3``) pin themselves with :func:`pin`.

    plan = plan_cores((0, 1, 2, 3), actors=3)
    plan.actors   # ((0,), (1,), (2,))
    plan.learner  # (3,)
    plan_cores((0, 1), actors=2).actors   # ((0,), (1,)), the learner and recorder on (0, 1)
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from lanebus.common.config import format_cores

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
    """Actor i on ``cores[i]``, learner and recorder on ``cores[-1]`` (n >= 2 cores, fewer actors than cores);
    with n or more actors, actor i on ``cores[i % n]`` and the learner and recorder on all n."""
    if not cores:
        raise ValueError("plan_cores needs at least one core")
    if actors == 0:
        return CorePlan((), cores, cores, f"learner and recorder on cores {format_cores(cores)} (no local actors)")
    if len(cores) == 1:
        return CorePlan(tuple(cores for _ in range(actors)), cores, cores,
                        f"one core: {actors} actor(s), the learner and the recorder share core {cores[0]}")
    if actors >= len(cores):
        placed = tuple((cores[i % len(cores)],) for i in range(actors))
        shared = f" round-robin ({actors} actors)" if actors > len(cores) else ""
        return CorePlan(placed, cores, cores, f"an actor on each of cores {format_cores(cores)}{shared}; the "
                        f"learner and recorder on all of them")
    service, free = cores[-1:], cores[:-1]
    return CorePlan(tuple((core,) for core in free[:actors]), service, service,
                    f"actors on cores {format_cores(free[:actors])}; learner and recorder on core {service[0]}")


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
