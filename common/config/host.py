"""Where a run's processes go on one host: cores, the roles started here, how many actors the machine holds."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

from lanebus.common.config.options import ConfigError, check_ranges, option

if TYPE_CHECKING:
    from lanebus.common.config.run import RunConfig

__all__ = ["LOCAL_ROLES", "HostConfig", "parse_cores", "format_cores", "auto_actor_count", "check_actor_count", "machine_actor_limit", "ACTOR_MEMORY_MB"]

LOCAL_ROLES = ("learner", "recorder", "actors")  # what `train --roles` may start on its own host


def format_cores(cores) -> str:
    """(0, 1, 2, 5) -> '0-2,5'."""
    out, run = [], []
    for c in sorted(set(cores)):
        if run and c == run[-1] + 1:
            run.append(c)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
        run = [c]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(out)


def parse_cores(text: str) -> tuple[int, ...]:
    """'0-3,6' -> (0, 1, 2, 3, 6), in the order given, each once; ConfigError naming --cores for anything
    else, or for a core this process may not run on (``os.sched_getaffinity``)."""
    cores: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        lo, dash, hi = part.partition("-")
        if not (lo.isdigit() and (not dash or hi.isdigit())) or (dash and int(hi) < int(lo)):
            raise ConfigError(f"--cores {text!r}: {part!r} is not a core or a range; write cores as 0-7 or "
                              "0,2,4-6")
        cores += [c for c in range(int(lo), int(hi if dash else lo) + 1) if c not in cores]
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set(range(os.cpu_count() or 1))
    missing = [c for c in cores if c not in allowed]
    if missing:
        raise ConfigError(f"--cores {text!r}: core(s) {format_cores(missing)} are not available to this process; "
                          f"it may run on {format_cores(allowed)}")
    return tuple(cores)


@dataclass(frozen=True)
class HostConfig:
    """Where this process (and the roles `train` starts) runs: it belongs to a host, not to the run, so it
    is never written to config.json nor served to other hosts."""

    cores: str = option("", "pin to these CPU cores, e.g. 0-7 or 0,2,4-6 (checked against the cores this "
                            "process may use). `train`: each local actor gets a core of its own among all but the "
                            "list's last core, and the learner and recorder share that last core; with as "
                            "many actors as cores or more, an actor on each core round-robin and the learner and "
                            "recorder on all of them (a one-core list: all share it; no local actors: learner and "
                            "recorder get the whole list); with --actors 0, one actor per core but the last. actor, learner, record: "
                            "this process runs on the list. Empty: no pinning")
    roles: str = option(",".join(LOCAL_ROLES), "`train`: the roles started on this host, comma-separated, from "
                                               f"{', '.join(LOCAL_ROLES)} (learner is required: the coordinator "
                                               "evaluates its checkpoint); the others are started by hand on any "
                                               "host (`lanebus actor|record --bus.connect ... --run NAME`)")
    wait_s: float = option(120.0, "actor, learner, record without --config: how long to wait for the run's "
                                  "coordinator (`lanebus train --run NAME`) to answer with the config (and an "
                                  "actor id), trying again every 2 s; `train` without recorder in --roles: how "
                                  "long to wait for a recorder started elsewhere", above=0)

    def __post_init__(self):
        check_ranges(self)
        self.core_list  # noqa: B018 -- a bad list is named now, before anything starts
        self.role_set  # noqa: B018

    @property
    def core_list(self) -> tuple[int, ...]:
        return parse_cores(self.cores) if self.cores else ()

    @property
    def role_set(self) -> frozenset[str]:
        given = [r.strip() for r in self.roles.split(",") if r.strip()]
        unknown = [r for r in given if r not in LOCAL_ROLES]
        if unknown or not given:
            raise ConfigError(f"--roles {self.roles!r}: {unknown[0] if unknown else 'nothing'} is not a role; "
                              f"choose from {list(LOCAL_ROLES)}, comma-separated")
        if "learner" not in given:
            raise ConfigError(f"--roles {self.roles!r} must include learner: the coordinator runs the learner "
                              f"and evaluates its checkpoint (choose from {list(LOCAL_ROLES)})")
        return frozenset(given)


ACTOR_MEMORY_MB = 400  # one actor process with torch and highway-env holds about 275 MB


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def machine_actor_limit() -> int:
    """How many actor processes this machine holds: 4 per core, and ACTOR_MEMORY_MB of available memory each."""
    limit = 4 * _cores()
    try:
        with open("/proc/meminfo") as f:
            available_kb = next(int(line.split()[1]) for line in f if line.startswith("MemAvailable:"))
        limit = min(limit, max(1, available_kb // 1024 // ACTOR_MEMORY_MB))
    except (OSError, StopIteration, ValueError):
        pass
    return limit


def check_actor_count(cfg: "RunConfig") -> None:
    """ConfigError if ``cfg.actors`` is more than this machine holds, unless ``cfg.force_actors``."""
    limit = machine_actor_limit()
    if cfg.actors > limit and not cfg.force_actors:
        raise ConfigError(f"--actors {cfg.actors} is more than this machine holds: at most {limit} here "
                          f"({_cores()} cores, {ACTOR_MEMORY_MB} MB of available memory per actor); "
                          "pass --force-actors true to start them anyway")


def auto_actor_count(requested: int = 0) -> int:
    """Actors for ``requested``; 0 means one per core this process may run on (at least one).

    It depends on the machine, not on how busy it is at start, and `train` writes the resolved number
    into the run's config.json, so ``--config runs/<run>/config.json`` repeats a run exactly. The
    learner gets no core of its own: for DQN on lane switching it needs about a tenth of one.
    """
    if requested > 0:
        return requested
    return max(1, _cores())
