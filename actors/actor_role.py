"""What every actor role shares: when it stops, its env, and the one way it asks for weights.

:class:`ActorRole` stops on STOP, or when the learner or the launcher leaves the bus,
and closes its env at teardown. FINISHED does not stop it: after the budget the
learner's credits (rollout actors) or the absence of new generations (search
actors) hold it idle until the launcher's STOP, so a FINISHED sent by anyone
else cannot end a run. :func:`fetch_weights` asks the
learner's queryable with a bounded wait and backoff.

A query returns at once when no queryable is declared yet (the learner is still
starting) and after ``per_query`` seconds when one does not answer; between tries
the wait doubles from ``first_pause`` up to ``max_pause``, so an actor that starts
before its learner neither spins nor floods the router.

    msg = fetch_weights(bus, keys.weights(run), stop, within=60.0)   # TimeoutError if none
    msg = fetch_weights(bus, keys.weights(run), stop, within=1.0, required=False)  # None if none
"""

from __future__ import annotations

import threading
import time

from lanebus.common.bus import wire
from lanebus.common.bus.role import Role
from lanebus.common.bus.session import Bus
from lanebus.common.bus.wire import WireError

__all__ = ["ActorRole", "fetch_weights"]


class ActorRole(Role):
    role = "actor"
    stop_on = (wire.Control.STOP,)
    stop_when_gone = frozenset({"learner", "launcher"})

    def __init__(self, cfg, actor_id: int, weights_timeout: float = 60.0):
        super().__init__(cfg, actor_id)
        self.weights_timeout = weights_timeout
        self.env = None

    def teardown(self) -> None:
        if self.env is not None:
            self.env.close()


def fetch_weights(bus: Bus, key: str, stop: threading.Event, within: float, required: bool = True,
                  check=None, arrived=None, per_query: float = 1.0, first_pause: float = 0.05,
                  max_pause: float = 2.0):
    """The learner's current Weights message; None if ``stop`` is set, or none came and not ``required``.

    ``check(msg)`` may raise WireError (or any ValueError): that answer is counted in ``bus.drops`` and not
    returned, and the wait goes on.
    ``arrived()``: a Weights message that came another way meanwhile (a broadcast the caller subscribed
    to and checked), or None; it ends the wait too, so a learner too busy to answer queries cannot hold
    an actor that already has its weights.
    """
    deadline = time.monotonic() + within
    pause = first_pause
    while not stop.is_set():
        if arrived is not None and (msg := arrived()) is not None:
            return msg
        answer = bus.query(key, "Weights", timeout=min(per_query, max(deadline - time.monotonic(), 0.05)))
        if answer is not None:
            try:
                if check is not None:
                    check(answer)
                return answer
            except WireError as exc:
                bus.drops.drop(exc.kind, key, str(exc))
            except ValueError as exc:  # a bad answer must never end a late joiner
                bus.drops.drop("bad_value", key, str(exc))
        left = deadline - time.monotonic()
        if left <= 0:
            if required:
                raise TimeoutError(f"{bus.role} {bus.ident}: no weights from the learner on {key} within "
                                   f"{within:.0f} s; is the learner running on this bus?")
            return None
        stop.wait(min(pause, left))
        pause = min(2 * pause, max_pause)
    return None
