"""Rollout ingest: checks every Rollout, tracks per-actor sequence numbers, and queues it.

A rollout is used only if it decodes, holds together, fits the run
(common/bus/validation.py: actions in range, finite floats, known actor id, piece
length, a policy version the learner has published) and carries the next or a
later sequence number of its actor: a repeated or late one is counted and
dropped, so no step enters the replay buffer twice. Every rejection raises a
WireError, which the Bus counts by reason.

Zenoh calls :meth:`RolloutIngest.on_message` on its own delivery thread, so the
learner's training loop never stops the bus from draining. The queue is
bounded: when it is full, ``put`` waits, and Zenoh's reliable, blocking
publishers slow the actors down rather than lose anything (the learner's
credits keep it from getting there).

    ingest = RolloutIngest(limits, current_version=lambda: trainer.version)
    bus.subscribe(keys.rollouts(run), "Rollout", ingest.on_message)
    for msg, arrays in ingest.drain(timeout=0.01): ...
"""

from __future__ import annotations

import queue
import threading
from collections import Counter
from typing import Callable

from lanebus.common.bus.validation import MAX_SEQ_JUMP, RolloutLimits, check_rollout_contents
from lanebus.common.bus.wire import WireError, check_rollout

__all__ = ["RolloutIngest"]


class RolloutIngest:
    def __init__(self, limits: RolloutLimits, current_version: Callable[[], int] = lambda: 2**63,
                 capacity: int = 20_000):
        self.limits, self.current_version = limits, current_version
        self.queue: queue.Queue = queue.Queue(maxsize=capacity)
        self._lock = threading.Lock()
        self.expected: dict[int, int] = {}   # actor -> next sequence number
        self.received: Counter[int] = Counter()
        self.gaps = 0          # sequence numbers that never arrived
        self.out_of_order = 0  # repeated or late sequence numbers
        self.epochs: dict[int, int] = {}  # actor -> start time of the process whose pieces we take
        self.restarts: Counter[int] = Counter()

    def on_message(self, key: str, msg) -> None:
        """Check and queue one Rollout; WireError (counted by the Bus) if it is malformed."""
        key_actor = key.rsplit("/", 1)[-1]
        if key_actor != str(msg.actor_id):
            raise WireError("actor_mismatch", f"actor_id {msg.actor_id} published on {key}")
        arrays = check_rollout(msg, self.limits.obs_shape)
        check_rollout_contents(msg, arrays, self.limits)
        if msg.policy_version > self.current_version():
            raise WireError("bad_version", f"policy_version {msg.policy_version} is newer than the learner's "
                                           f"{self.current_version()}")
        with self._lock:
            epoch = self.epochs.get(msg.actor_id)
            if epoch is not None and msg.actor_epoch < epoch:  # a late piece of a process that was replaced
                raise WireError("old_process", f"actor {msg.actor_id}: a piece of a process replaced since")
            if epoch is not None and msg.actor_epoch > epoch:  # a restarted actor: its numbers start again
                self.expected.pop(msg.actor_id, None)
                self.restarts[msg.actor_id] += 1
            self.epochs[msg.actor_id] = int(msg.actor_epoch)
            expected = self.expected.get(msg.actor_id, 0)
            if msg.seq < expected:
                self.out_of_order += 1
                raise WireError("repeated_seq", f"actor {msg.actor_id} seq {msg.seq}, expected {expected} or later")
            if msg.seq > expected + MAX_SEQ_JUMP:  # a forged number must not make the real pieces look repeated
                raise WireError("seq_jump", f"actor {msg.actor_id} seq {msg.seq}, expected {expected} "
                                            f"(at most {MAX_SEQ_JUMP} ahead)")
            self.gaps += msg.seq - expected
            self.expected[msg.actor_id] = msg.seq + 1
            self.received[msg.actor_id] += 1
        self.queue.put((msg, arrays))

    def state(self) -> dict:
        """Where every actor's numbering stands, as JSON (a resumed learner goes on from it)."""
        with self._lock:
            return {"expected": {str(a): n for a, n in self.expected.items()},
                    "epochs": {str(a): e for a, e in self.epochs.items()},
                    "received": {str(a): n for a, n in self.received.items()},
                    "restarts": {str(a): n for a, n in self.restarts.items()},
                    "gaps": self.gaps, "out_of_order": self.out_of_order}

    def load_state(self, state: dict) -> None:
        with self._lock:
            self.expected = {int(a): int(n) for a, n in state["expected"].items()}
            self.epochs = {int(a): int(e) for a, e in state["epochs"].items()}
            self.received = Counter({int(a): int(n) for a, n in state["received"].items()})
            self.restarts = Counter({int(a): int(n) for a, n in state["restarts"].items()})
            self.gaps, self.out_of_order = int(state["gaps"]), int(state["out_of_order"])

    def already_taken(self, msg) -> bool:
        """True if this actor process's piece is older than the next one expected (seen before)."""
        with self._lock:
            epoch = self.epochs.get(msg.actor_id)
            return epoch is not None and (msg.actor_epoch < epoch or
                                          (msg.actor_epoch == epoch and msg.seq < self.expected.get(msg.actor_id, 0)))

    def drain(self, timeout: float = 0.0, limit: int = 10_000) -> list:
        """Everything queued (up to ``limit``), waiting up to ``timeout`` for the first item."""
        items = []
        try:
            items.append(self.queue.get(timeout=timeout) if timeout > 0 else self.queue.get_nowait())
            while len(items) < limit:
                items.append(self.queue.get_nowait())
        except queue.Empty:
            pass
        return items

    def stats(self) -> dict[str, float]:
        with self._lock:
            return {"ingest/rollouts": float(sum(self.received.values())), "ingest/seq_gaps": float(self.gaps),
                    "ingest/actor_restarts": float(sum(self.restarts.values())),
                    "ingest/out_of_order": float(self.out_of_order), "ingest/queued": float(self.queue.qsize()),
                    **{f"ingest/rollouts/{a}": float(n) for a, n in sorted(self.received.items())}}
