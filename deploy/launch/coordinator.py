"""The run's coordinator on the bus: its config and its actor ids, for roles started by hand on any host.

`lanebus train` is the coordinator of its run. It declares two queryables (common/bus/keys.py):
``lanebus/<run>/config`` answers with the run's config.json, byte for byte, and
``lanebus/<run>/join`` hands out a free actor id (``{"actor_id": K}``, or ``{"refused": "why"}``
when every id the run accepts is taken). `lanebus actor|learner|record --bus.connect ENDPOINT
--run NAME` with no ``--config`` ask both through :func:`join_run`, trying again every 2 s until the
coordinator answers or ``--wait-s`` passes, so N identical actor commands on N hosts need no shared
file and no id of their own.

    coordinator = Coordinator(bus, "night1", folder.config.read_bytes())   # in the launcher
    coordinator.open_join(ActorIds(first=2, limit=8))                     # once the learner is up
    config, actor_id = join_run(BusConfig(connect="tcp/10.0.0.5:7447"), "night1", wait_s=120, actor=True)
"""

from __future__ import annotations

import json
import sys
import threading
import time

from lanebus.common.bus import keys
from lanebus.common.bus.session import Bus, BusError
from lanebus.common.config import BusConfig

__all__ = ["ActorIds", "Coordinator", "join_run", "NoCoordinator", "JoinRefused"]

RETRY_S = 2.0  # how often a role asks again while no coordinator answers
LEASE_S = 60.0  # an id handed out but never seen alive is given out again after this long


class NoCoordinator(TimeoutError):
    """Nobody answered for the run within the wait; the message says what to start."""


class JoinRefused(RuntimeError):
    """The coordinator answered, but has no actor id left; the message is its reason."""


class ActorIds:
    """The actor ids a coordinator hands out: ``first``..``limit``-1 (the ids below ``first`` are its own local
    actors'). An id is free unless an actor holds its liveliness token, or it was handed out less than
    ``lease_s`` ago and its actor has not come up yet (one that crashed before announcing frees it then). An
    actor that leaves frees its id for the next one to join. Thread-safe: queries and liveliness come on
    Zenoh's threads."""

    def __init__(self, first: int, limit: int, lease_s: float = LEASE_S, clock=time.monotonic):
        self.first, self.limit, self.lease_s, self.clock = first, limit, lease_s, clock
        self._alive: set[int] = set()
        self._handed: dict[int, float] = {}
        self._lock = threading.Lock()
        self.handed_out = 0

    def on_alive(self, ident: int, alive: bool) -> None:
        with self._lock:
            if alive:
                self._alive.add(ident)
                self._handed.pop(ident, None)
            else:
                self._alive.discard(ident)

    def take(self) -> int | None:
        """The lowest free id, now marked handed out; None if none is free."""
        now = self.clock()
        with self._lock:
            for ident in range(self.first, self.limit):
                if ident in self._alive or now - self._handed.get(ident, -1e18) < self.lease_s:
                    continue
                self._handed[ident] = now
                self.handed_out += 1
                return ident
        return None

    def refusal(self, run: str) -> str:
        if self.first >= self.limit:
            return (f"run {run!r} takes no actor from elsewhere: its actor ids 0..{self.limit - 1} are all its "
                    f"coordinator's own actors; start `lanebus train` with --actor-ids above {self.limit}")
        return (f"run {run!r} has no free actor id: ids {self.first}..{self.limit - 1} are all taken "
                f"(the coordinator's --actor-ids is {self.limit})")


class Coordinator:
    """The coordinator's queryables on the launcher's bus: the config from the start (a remote recorder needs
    it before anything is published), actor ids once the learner is up (:meth:`open_join`)."""

    def __init__(self, bus: Bus, run: str, config_json: bytes):
        self.bus, self.run = bus, run
        self.config_json = config_json
        self.ids: ActorIds | None = None
        bus.serve(keys.run_config(run), lambda: self.config_json)

    def open_join(self, ids: ActorIds) -> None:
        self.ids = ids

        def on_alive(key: str, alive: bool) -> None:
            role, ident = keys.alive_role(key)
            if role == "actor":
                ids.on_alive(ident, alive)

        self.bus.watch_alive(keys.all_alive(self.run), on_alive)
        self.bus.serve(keys.join(self.run), self._join_reply)

    def _join_reply(self) -> bytes:
        ident = self.ids.take()
        answer = {"actor_id": ident} if ident is not None else {"refused": self.ids.refusal(self.run)}
        return json.dumps(answer).encode()


def _ask(bus: Bus, key: str, deadline: float) -> bytes | None:
    while True:
        answer = bus.query_bytes(key, timeout=RETRY_S)
        if answer is not None or time.monotonic() >= deadline:
            return answer
        time.sleep(min(RETRY_S, max(deadline - time.monotonic(), 0.0)))


def join_run(bus_cfg: BusConfig, run: str, wait_s: float, actor: bool = False,
             who: str = "lanebus") -> tuple[dict, int | None]:
    """The run's config (as a dict) from its coordinator, and with ``actor`` a free actor id; waits up to
    ``wait_s`` for the router and the coordinator, saying once on stderr that it waits. NoCoordinator if none
    answered, JoinRefused if no id is left, ValueError if the config is not JSON."""
    deadline = time.monotonic() + wait_s
    hint = f"is `lanebus train --run {run}` running with --bus.connect {bus_cfg.connect}?"
    told = False
    while True:
        try:
            bus = Bus(bus_cfg, run, "joiner", 0, token=False)
            break
        except BusError as exc:
            if time.monotonic() >= deadline:
                raise NoCoordinator(f"no coordinator for run {run} at {bus_cfg.connect}: {exc}") from None
            if not told:
                print(f"{who}: waiting up to {wait_s:.0f} s for the router at {bus_cfg.connect}", file=sys.stderr,
                      flush=True)
                told = True
            time.sleep(RETRY_S)
    with bus:
        config = bus.query_bytes(keys.run_config(run), timeout=RETRY_S)
        if config is None:
            print(f"{who}: waiting up to {wait_s:.0f} s for the coordinator of run {run} at {bus_cfg.connect}",
                  file=sys.stderr, flush=True)
            config = _ask(bus, keys.run_config(run), deadline)
        if config is None:
            raise NoCoordinator(f"no coordinator for run {run} at {bus_cfg.connect} within {wait_s:.0f} s: {hint}")
        try:
            data = json.loads(config)
        except ValueError:
            raise ValueError(f"the coordinator of run {run} sent a config that is not JSON") from None
        if not actor:
            return data, None
        # the coordinator hands out ids once its learner is up: ask until then
        answer = _ask(bus, keys.join(run), max(deadline, time.monotonic() + RETRY_S))
        if answer is None:
            raise NoCoordinator(f"the coordinator of run {run} at {bus_cfg.connect} sent its config but no actor "
                                f"id within {wait_s:.0f} s (is its learner starting?)")
        reply = json.loads(answer)
        if "actor_id" not in reply:
            raise JoinRefused(reply.get("refused", f"the coordinator of run {run} refused to hand out an id"))
        return data, int(reply["actor_id"])
