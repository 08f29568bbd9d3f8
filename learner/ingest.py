"""Rollout ingest: checks every Rollout, tracks per-actor sequence numbers, and queues it.

Zenoh calls :meth:`RolloutIngest.on_message` on its own delivery thread, so the
learner's training loop never stops the bus from draining. The queue is
bounded: when it is full, ``put`` waits, and Zenoh's reliable, blocking
publishers slow the actors down rather than lose anything (the learner's
credits keep it from getting there).

    ingest = RolloutIngest(obs_shape=(5, 5))
    bus.subscribe(keys.rollouts(run), "Rollout", ingest.on_message)
    for msg, arrays in ingest.drain(timeout=0.01): ...
"""

from __future__ import annotations

import queue
import threading
from collections import Counter

from common.wire import WireError, check_rollout

__all__ = ["RolloutIngest"]


class RolloutIngest:
    def __init__(self, obs_shape: tuple[int, ...] | None, capacity: int = 20_000):
        self.obs_shape = obs_shape
        self.queue: queue.Queue = queue.Queue(maxsize=capacity)
        self._lock = threading.Lock()
        self.expected: dict[int, int] = {}   # actor -> next sequence number
        self.received: Counter[int] = Counter()
        self.gaps = 0          # sequence numbers that never arrived
        self.out_of_order = 0  # repeated or late sequence numbers

    def on_message(self, key: str, msg) -> None:
        """Check and queue one Rollout; WireError (counted by the Bus) if it is malformed."""
        key_actor = key.rsplit("/", 1)[-1]
        if key_actor != str(msg.actor_id):
            raise WireError("actor_mismatch", f"actor_id {msg.actor_id} published on {key}")
        arrays = check_rollout(msg, self.obs_shape)
        with self._lock:
            expected = self.expected.get(msg.actor_id, 0)
            if msg.seq > expected:
                self.gaps += msg.seq - expected
            elif msg.seq < expected:
                self.out_of_order += 1
            self.expected[msg.actor_id] = max(expected, msg.seq + 1)
            self.received[msg.actor_id] += 1
        self.queue.put((msg, arrays))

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
                    "ingest/out_of_order": float(self.out_of_order), "ingest/queued": float(self.queue.qsize()),
                    **{f"ingest/rollouts/{a}": float(n) for a, n in sorted(self.received.items())}}
