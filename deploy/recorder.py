"""The recorder role: every message on ``lanebus/<run>/**`` into one MCAP archive.

The bytes are stored as they crossed the bus, on a channel named by their key,
with the protobuf schema of their type registered; the run's resolved config
is the archive's ``config`` metadata. It stops on a STOP control message (which
it archives too) or when the launcher leaves, then finishes the file.

    counts = run_recorder(cfg, "runs/local/archive.mcap")
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from common import keys
from common.archive import ArchiveWriter
from common.config import RunConfig
from common.options import dumps_json
from common.role import Role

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

    def setup(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        metadata = {"config": {"json": dumps_json(self.cfg)},
                    "run": {"name": self.cfg.run, "started": str(time.time())}}
        self.archive = ArchiveWriter(self.path, metadata=metadata, compression=self.compression).__enter__()

    def declare(self) -> None:
        self.bus.subscribe_raw(keys.everything(self.cfg.run), self._on_sample)

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            self.archive.add(key, sample.payload.to_bytes())
        except ValueError as exc:  # not a lanebus data key: no schema to store it under
            self.bus.drops.drop("unknown_key", key, str(exc))

    def metrics(self) -> dict[str, float]:
        return {"recorder/messages": float(sum(self.archive.counts.values())),
                "recorder/channels": float(len(self.archive.counts))}

    def loop(self) -> None:
        if self.ready is not None:
            self.ready.set()
        while not self.stop.wait(0.2):
            self.tick()
        time.sleep(self.grace_s)  # messages already in flight from other roles

    def finish(self) -> dict:
        self.publish_metrics(final=True)
        time.sleep(0.05)  # our own last metrics message, archived too
        return dict(self.archive.counts)

    def teardown(self) -> None:
        if self.archive is not None:
            self.archive.__exit__(None, None, None)
            log.info("recorder wrote %d messages to %s", sum(self.archive.counts.values()), self.path)


def run_recorder(cfg: RunConfig, path: str | Path, compression: str = "zstd", grace_s: float = 0.5,
                 ready: threading.Event | None = None) -> dict[str, int]:
    """Record until STOP (or the launcher leaves); returns message counts per channel."""
    return Recorder(cfg, path, compression, grace_s, ready).run()
