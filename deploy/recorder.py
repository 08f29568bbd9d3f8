"""The recorder role: every message on ``lanebus/<run>/**`` into one MCAP archive.

The bytes are stored as they crossed the bus, on a channel named by their key,
with the protobuf schema of their type registered, so every message under a
schema decodes: a payload that does not decode as its key's type (or a Rollout
whose arrays do not hold together) goes, bytes unchanged, to the schema-less
channel of its family (``lanebus/<run>/rollout#rejected``; so is a rollout or
fitness key of an actor id the run does not accept) instead, and is counted. Nothing is dropped. The
run's resolved config is the archive's ``config`` metadata; at close the
recorder adds ``counts`` (messages per channel), ``rejected`` (per rejected
channel and reason) and ``seq_gaps`` (per rollout and fitness key) and writes the same
into ``recorder_summary.json``. It stops on STOP (which it archives too) or when
the launcher leaves, then finishes the file.

    summary = run_recorder(cfg, "runs/local/archive.mcap")
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from collections import Counter
from pathlib import Path

from common import keys, wire
from common.archive import ArchiveWriter
from common.config import RunConfig
from common.options import dumps_json
from common.role import Role
from common.run_folder import RunFolder
from common.validation import MAX_SEQ_JUMP, accepted_actor_ids

__all__ = ["Recorder", "run_recorder"]

log = logging.getLogger("lanebus.recorder")


class Recorder(Role):
    role = "recorder"
    metrics_period = 2.0

    def __init__(self, cfg: RunConfig, path: str | Path, compression: str = "zstd", grace_s: float = 0.5,
                 ready: threading.Event | None = None):
        super().__init__(cfg, 0)
        self.path, self.compression, self.grace_s, self.ready = Path(path), compression, grace_s, ready
        self.archive: ArchiveWriter | None = None
        self._lock = threading.Lock()
        self.rejected: Counter[tuple[str, str]] = Counter()  # (archive channel, reason)
        self.next_seq: dict[str, int] = {}
        self.seq_gaps: Counter[str] = Counter()

    def setup(self) -> None:
        self.actor_ids = accepted_actor_ids(self.cfg)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        metadata = {"config": {"json": dumps_json(self.cfg)},
                    "run": {"name": self.cfg.run, "started": str(time.time())}}
        self.archive = ArchiveWriter(self.path, metadata=metadata, compression=self.compression)
        self.archive.start_flush_timer()  # a killed recorder loses at most flush_seconds (1 s)

    def declare(self) -> None:
        self.bus.subscribe_raw(keys.everything(self.cfg.run), self._on_sample)

    def _check(self, key: str, data: bytes) -> str:
        """'' if ``data`` decodes as ``key``'s type (and a Rollout holds together, from an actor id the
        run accepts), else the reason."""
        actor = keys.key_actor_id(key)
        if actor is not None and actor >= self.actor_ids:
            return "unknown_actor"
        try:
            msg = wire.decode(keys.message_type(key), data)
            if isinstance(msg, wire.Rollout):
                wire.rollout_arrays(msg)
        except wire.WireError as exc:
            return exc.kind
        if isinstance(msg, (wire.Rollout, wire.Fitness)):
            with self._lock:  # a number far ahead is forged or garbage (archived, but no gap of the run)
                expected = self.next_seq.get(key, 0)
                if int(msg.seq) <= expected + MAX_SEQ_JUMP:
                    self.seq_gaps[key] += max(int(msg.seq) - expected, 0)
                    self.next_seq[key] = max(expected, int(msg.seq) + 1)
        return ""

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        try:
            keys.message_type(key)
        except ValueError as exc:  # not a lanebus data key: no schema to store it under
            self.bus.drops.drop("unknown_key", key, str(exc))
            with self._lock:
                self.rejected[(keys.rejected_channel(key), "unknown_key")] += 1
            self.archive.add(keys.rejected_channel(key), data, raw=True)
            return
        reason = self._check(key, data)
        if reason:
            with self._lock:
                self.rejected[(keys.rejected_channel(key), reason)] += 1
            self.archive.add(keys.rejected_channel(key), data, raw=True)
        else:
            self.archive.add(key, data)

    def metrics(self) -> dict[str, float]:
        with self._lock:
            rejected = float(sum(self.rejected.values()))
        return {"recorder/messages": float(self.archive.total), "recorder/channels": float(len(self.archive.counts)),
                "recorder/rejected": rejected}

    def loop(self) -> None:
        if self.ready is not None:
            self.ready.set()
        while not self.stop.wait(0.2):
            self.tick()
        time.sleep(self.grace_s)  # messages already in flight from other roles

    def summary(self) -> dict:
        with self._lock:
            rejected: dict[str, dict[str, int]] = {}
            for (key, reason), n in sorted(self.rejected.items()):
                rejected.setdefault(key, {})[reason] = n
            return {"counts": dict(sorted(self.archive.counts.items())), "rejected": rejected,
                    "seq_gaps": {k: v for k, v in sorted(self.seq_gaps.items()) if v}}

    def finish(self) -> dict:
        self.publish_metrics(final=True)
        time.sleep(0.05)  # our own last metrics message, archived too
        return self.summary()

    def teardown(self) -> None:
        if self.archive is None:
            return
        # a SIGTERM (the launcher died) raised as KeyboardInterrupt mid-write would leave a torn file: hold it
        # until the archive is finished, then let it through
        blocked = hasattr(signal, "pthread_sigmask")
        if blocked:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
        try:
            self._finish_archive()
        finally:
            if blocked:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM, signal.SIGINT})

    def _finish_archive(self) -> None:
        summary = self.summary()
        self.archive.add_metadata("counts", {k: str(v) for k, v in summary["counts"].items()})
        self.archive.add_metadata("rejected", {k: json.dumps(v) for k, v in summary["rejected"].items()})
        self.archive.add_metadata("seq_gaps", {k: str(v) for k, v in summary["seq_gaps"].items()})
        self.archive.finish()
        RunFolder(self.path.parent).recorder_summary.write_text(json.dumps(summary, indent=2))
        log.info("recorder wrote %d messages to %s", self.archive.total, self.path)


def run_recorder(cfg: RunConfig, path: str | Path, compression: str = "zstd", grace_s: float = 0.5,
                 ready: threading.Event | None = None) -> dict:
    """Record until STOP (or the launcher leaves); returns the archive's summary (counts per channel,
    rejected payloads, sequence gaps)."""
    return Recorder(cfg, path, compression, grace_s, ready).run()
