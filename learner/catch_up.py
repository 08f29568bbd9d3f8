"""A resumed learner reads what it missed from the run's archive.

The previous learner process saved its resume state at some point and then died; the
recorder kept archiving. The new process subscribes to rollouts first and *holds* what
arrives live, waits until the recorder has flushed (it does every second), then reads the
archive in log-time order:

- a rollout the previous process had already taken in (its actor's sequence number is
  below the one the resume state expects) goes back into replay only (DQN; on-policy
  learners have nothing to refill) and is not counted again;
- a rollout it had not taken in goes through the normal ingest, so it is checked, counted
  and trained on exactly as if it had arrived live;
- the newest weights version in the archive is noted: the new process publishes above it.

Then the held live rollouts go through ingest, minus those the archive already gave
(counted as ``catch_up/duplicates``), and live delivery resumes. Nothing published while
no learner was alive is lost: it is in the archive, or counted as a sequence gap.

    catch_up = CatchUp(ingest, trainer, run_dir)
    bus.subscribe(keys.rollouts(run), "Rollout", lambda k, m: catch_up.hold(k, m) or ingest.on_message(k, m))
    newest = catch_up.read(stop)
    ...; catch_up.release()
"""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path

from lanebus.common.archive.pieces import read_archive
from lanebus.common.bus import keys, wire
from lanebus.common.bus.validation import check_rollout_contents
from lanebus.common.bus.wire import WireError, check_rollout

__all__ = ["CatchUp"]


class CatchUp:
    flush_wait_s = 2.0  # the recorder's flush interval (1 s) and some margin

    def __init__(self, ingest, trainer, archive: str | Path):
        self.ingest, self.trainer, self.archive = ingest, trainer, archive  # a run folder or an .mcap file
        self._lock = threading.Lock()
        self._holding = True
        self._held: list[tuple[str, object]] = []
        self.counts: Counter[str] = Counter()

    def hold(self, key: str, msg) -> bool:
        """While catching up, keep a live rollout for later (True); afterwards, False: ingest it now."""
        with self._lock:
            if self._holding:
                self._held.append((key, msg))
                return True
        return False

    def _take(self, key: str, msg, where: str) -> None:
        try:
            self.ingest.on_message(key, msg)
            self.counts[f"{where}_taken"] += 1
        except WireError as exc:
            self.counts[f"{where}_refused/{exc.kind}"] += 1

    def read(self, stop: threading.Event | None = None) -> int:
        """Go through the archive; returns the newest policy version it holds (-1: none)."""
        rollouts, newest = [], -1
        for m in read_archive(self.archive):  # every piece, in log-time order
            if stop is not None and stop.is_set():
                return newest
            if m.topic.endswith(keys.REJECTED_SUFFIX) or m.type_name not in ("Rollout", "Weights"):
                continue
            try:
                msg = wire.decode(m.type_name, m.data)
            except WireError:
                self.counts["archive_undecodable"] += 1
                continue
            if m.type_name == "Weights":
                newest = max(newest, int(msg.version))
            else:
                rollouts.append((m.topic, msg))
        # rollouts can carry versions published after the resume state: ingest accepts up to the newest
        self.trainer.version = max(self.trainer.version, newest)
        for topic, msg in rollouts:
            if self.ingest.already_taken(msg):
                self._refill(msg)
            else:
                self._take(topic, msg, "archive")
        return newest

    def _refill(self, msg) -> None:
        if msg.score_episode:  # a selection episode was never trained on
            return
        try:
            arrays = check_rollout(msg, self.ingest.limits.obs_shape)
            check_rollout_contents(msg, arrays, self.ingest.limits)
        except WireError:
            self.counts["refill_refused"] += 1
            return
        self.trainer.refill(msg, arrays)
        self.counts["refilled_steps"] += len(arrays["actions"])

    def release(self) -> None:
        """The held live rollouts through ingest (those the archive gave already are counted, not re-taken);
        live ones that arrive meanwhile wait on the lock, so the order holds."""
        with self._lock:
            for key, msg in self._held:
                if self.ingest.already_taken(msg):
                    self.counts["duplicates"] += 1
                else:
                    self._take(key, msg, "held")
            self._held = []
            self._holding = False

    def stats(self) -> dict[str, float]:
        return {f"catch_up/{k}": float(v) for k, v in sorted(self.counts.items())}
