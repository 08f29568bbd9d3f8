"""When an actor stops: on STOP or FINISHED, or when the learner or launcher it has seen leaves the bus.

    stop = stop_signal(bus, cfg.run, actor_id)
    while not stop.is_set(): ...
"""

from __future__ import annotations

import logging
import threading

from common import keys, wire
from common.bus import Bus

__all__ = ["stop_signal"]

log = logging.getLogger("lanebus.actor")


def stop_signal(bus: Bus, run: str, actor_id: int) -> threading.Event:
    """Set on STOP or FINISHED, or when the learner or the launcher (the run's router) leaves."""
    stop = threading.Event()

    def on_control(_key, msg):
        if msg.command in (wire.Control.STOP, wire.Control.FINISHED):
            stop.set()

    def on_gone(role: str, _ident: int) -> None:
        log.warning("actor %d: the %s left the bus; stopping", actor_id, role)
        stop.set()

    bus.subscribe(keys.control(run), "Control", on_control)
    bus.when_gone({"learner", "launcher"}, on_gone)
    return stop
