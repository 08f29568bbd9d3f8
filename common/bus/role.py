"""The lifecycle every process of a run shares, written once (DESIGN.md, "Role lifecycle").

A role fills in the steps; :meth:`Role.run` calls them in this order:

    setup()      # env, networks, state: no bus yet
    open the Bus (a Zenoh client of the run's router) and the role's metrics publisher
    declare()    # its publishers, queryables and subscriptions
    watch the stop conditions: the Control commands in ``stop_on``, and the roles in
                 ``stop_when_gone`` leaving the bus (their liveliness token goes)
    announce     # the liveliness token: whoever sees it finds everything declared
    loop()       # until ``self.stop`` is set
    finish()     # final metrics, files; returns the summary (the bus is still open)
    before_close()  # also after a failure or a SIGTERM: what must not wait on Zenoh's close
    close the Bus, then teardown()

    summary = Recorder(cfg, path).run()
"""

from __future__ import annotations

import logging
import threading
import time

from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.common.threads import set_single_thread

__all__ = ["Role"]

log = logging.getLogger("lanebus.role")


class Role:
    role: str = ""
    stop_on: tuple[int, ...] = (wire.Control.STOP,)
    stop_when_gone: frozenset[str] = frozenset({"launcher"})
    metrics_period: float = 0.5

    def __init__(self, cfg, ident: int = 0):
        self.cfg, self.ident = cfg, ident
        self.stop = threading.Event()
        self.stopped_because = ""
        self.bus: Bus | None = None
        self.started = time.monotonic()
        self._metrics_pub = None
        self._metrics_at = 0.0

    # -- the steps a role fills in ---------------------------------------------------------
    def setup(self) -> None:
        """Build what needs no bus (env, networks)."""

    def declare(self) -> None:
        """Declare publishers, queryables and subscriptions on ``self.bus``."""

    def loop(self) -> None:
        raise NotImplementedError

    def finish(self) -> dict:
        """The role's summary; the default publishes the final metrics."""
        return self.publish_metrics(final=True)

    def metrics(self) -> dict[str, float]:
        """The role's current metric values (published every ``metrics_period`` by :meth:`tick`)."""
        return {}

    def before_close(self) -> None:
        """Just before the bus closes, also after a failure or a SIGTERM in loop(): finish what must be on
        disk even if the close never returns or the process dies in it (the recorder's archive)."""

    def teardown(self) -> None:
        """After the bus closed, also after a failure: release what setup() made."""

    # -- the scaffolding -------------------------------------------------------------------
    def run(self) -> dict:
        set_single_thread()
        try:
            self.setup()
            with Bus(self.cfg.bus, self.cfg.run, self.role, self.ident, token=False) as bus:
                self.bus = bus
                self._metrics_pub = bus.publisher(keys.metrics(self.cfg.run, self.role, self.ident))
                self.declare()
                bus.subscribe(keys.control(self.cfg.run), "Control", self._on_control)
                if self.stop_when_gone:
                    bus.when_gone(set(self.stop_when_gone),
                                  lambda role, ident: self.request_stop(f"the {role} left the bus"))
                bus.announce()
                self.started = time.monotonic()
                try:
                    self.loop()
                    return self.finish()
                finally:
                    self.before_close()
        finally:
            self.teardown()

    def request_stop(self, why: str) -> None:
        """Stop the loop; the first reason is logged and kept."""
        if not self.stop.is_set():
            self.stopped_because = why
            log.warning("%s %d: %s; stopping", self.role, self.ident, why)
        self.stop.set()

    def _on_control(self, _key: str, msg) -> None:
        if msg.role and msg.role != self.role:
            return
        if msg.command in self.stop_on:
            self.stopped_because = self.stopped_because or wire.Control.Command.Name(msg.command)
            self.stop.set()

    @property
    def elapsed(self) -> float:
        return max(time.monotonic() - self.started, 1e-9)

    def publish_metrics(self, extra: dict | None = None, final: bool = False) -> dict[str, float]:
        """Publish :meth:`metrics` (plus ``extra`` and the bus's drop counts); returns what was sent."""
        values = {**self.metrics(), **(extra or {})}
        drops = self.bus.drops
        values["bus/dropped"] = float(drops.total)
        values.update({f"bus/dropped/{k}": float(v) for k, v in drops.counts.items()})
        if final:
            values[f"{self.role}/final"] = 1.0
        self._metrics_pub.put(wire.encode(wire.Metrics(role=self.role, id=self.ident, wall_time=time.time(),
                                                       values=values)))
        return values

    def tick(self) -> None:
        """Publish metrics if ``metrics_period`` has passed since the last time."""
        if time.monotonic() - self._metrics_at > self.metrics_period:
            self._metrics_at = time.monotonic()
            self.publish_metrics()
