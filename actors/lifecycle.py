"""When an actor stops: on STOP or FINISHED, or when the learner it has seen leaves the bus.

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
    stop, learner_seen = threading.Event(), threading.Event()

    def on_control(_key, msg):
        if msg.command in (wire.Control.STOP, wire.Control.FINISHED):
            stop.set()

    def on_alive(key, alive):
        role, _ = keys.alive_role(key)
        if role == "learner":
            if alive:
                learner_seen.set()
            elif learner_seen.is_set():
                log.warning("actor %d: the learner left the bus; stopping", actor_id)
                stop.set()

    bus.subscribe(keys.control(run), "Control", on_control)
    bus.watch_alive(keys.all_alive(run), on_alive)
    return stop
