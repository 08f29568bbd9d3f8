"""The learner's inbox of Fitness messages: each one checked against the open generation.

    inbox.open(gen)
    bus.subscribe(keys.all_fitness(run), "Fitness", inbox.on_message)
    scores = inbox.scores()          # (perturbation, sign) -> Fitness; (0, 0) is the centre
"""

from __future__ import annotations

import math
import threading

from lanebus.common import perturbation
from lanebus.common.bus import wire

__all__ = ["FitnessInbox"]


class FitnessInbox:
    """Checks every Fitness against the open generation and keeps the first score of each candidate.

    Zenoh calls :meth:`on_message` on its own thread (via Bus.subscribe, which counts the
    WireErrors it raises); the learner loop reads :meth:`scores` and waits on :meth:`wait`.

        inbox.open(gen)
        bus.subscribe(keys.all_fitness(run), "Fitness", inbox.on_message)
    """

    def __init__(self, actors: int = 2**31, max_steps: int = 2**31):
        self.actors, self.max_steps = actors, max_steps  # ids 0..actors-1; env steps one score may cost
        self._cond = threading.Condition()
        self.gen = None
        self._scores: dict[tuple[int, int], wire.Fitness] = {}
        self._next_seq: dict[int, int] = {}
        self.counts = {"stale": 0, "duplicate": 0, "seq_gaps": 0, "out_of_order": 0, "received": 0,
                       "env_steps": 0}

    def open(self, gen) -> None:
        """Accept scores for ``gen`` from now on (None: accept none, e.g. after the budget)."""
        with self._cond:
            self.gen, self._scores = gen, {}

    def on_message(self, key: str, msg) -> None:
        if key.rsplit("/", 1)[-1] != str(msg.actor_id):
            raise wire.WireError("actor_mismatch", f"actor_id {msg.actor_id} published on {key}")
        if msg.actor_id >= self.actors:
            raise wire.WireError("unknown_actor", f"actor_id {msg.actor_id}; this run's actors are 0..{self.actors - 1}")
        if msg.sign not in (-1, 0, 1) or not math.isfinite(msg.episode_return):
            raise wire.WireError("bad_fitness", f"sign {msg.sign}, return {msg.episode_return}")
        if not 0 < msg.env_steps <= self.max_steps:
            raise wire.WireError("bad_fitness", f"{msg.env_steps} env steps for one score; at most {self.max_steps}")
        with self._cond:
            expected = self._next_seq.get(msg.actor_id, 0)
            if msg.seq > expected:
                self.counts["seq_gaps"] += msg.seq - expected
            elif msg.seq < expected:
                self.counts["out_of_order"] += 1
            self._next_seq[msg.actor_id] = max(expected, msg.seq + 1)
            self.counts["received"] += 1
            self.counts["env_steps"] += msg.env_steps  # spent, even when the score comes too late to use
            gen = self.gen
            if gen is None or msg.generation != gen.generation:
                self.counts["stale"] += 1
                return
            item = (0, 0) if msg.sign == 0 else (int(msg.perturbation), int(msg.sign))
            if item not in perturbation.items(gen):
                raise wire.WireError("bad_fitness", f"candidate {item} is not in generation {gen.generation}")
            if perturbation.owner(gen, *item) != msg.actor_id:
                raise wire.WireError("fitness_mismatch", f"actor {msg.actor_id} scored candidate {item} of "
                                                         f"actor {perturbation.owner(gen, *item)}")
            if item in self._scores:
                self.counts["duplicate"] += 1
                return
            self._scores[item] = msg
            self._cond.notify_all()

    def restarted(self, actor_id: int) -> None:
        """A new process took the actor's id: its sequence numbers start again from 0."""
        with self._cond:
            self._next_seq.pop(actor_id, None)

    def scores(self) -> dict[tuple[int, int], wire.Fitness]:
        with self._cond:
            return dict(self._scores)

    def wait(self, timeout: float) -> None:
        with self._cond:
            self._cond.wait(timeout)

    def stats(self) -> dict[str, int]:
        with self._cond:
            return dict(self.counts)
