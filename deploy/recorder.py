"""The recorder role: every message on ``lanebus/<run>/**`` into one MCAP archive.

The bytes are stored as they crossed the bus, on a channel named by their key,
with the protobuf schema of their type registered; the run's resolved config
is the archive's ``config`` metadata. It stops on a STOP control message (which
it archives too), then finishes the file.

    counts = run_recorder(cfg, "runs/local/archive.mcap")
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from common import keys, wire
from common.archive import ArchiveWriter
from common.bus import Bus, stop_because
from common.config import RunConfig
from common.options import dumps_json

__all__ = ["run_recorder"]

log = logging.getLogger("lanebus.recorder")


def run_recorder(cfg: RunConfig, path: str | Path, compression: str = "zstd", grace_s: float = 0.5,
                 ready: threading.Event | None = None) -> dict[str, int]:
    """Record until STOP; returns message counts per channel."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stop = threading.Event()
    metadata = {"config": {"json": dumps_json(cfg)}, "run": {"name": cfg.run, "started": str(time.time())}}
    with ArchiveWriter(path, metadata=metadata, compression=compression) as archive, \
            Bus(cfg.bus, cfg.run, "recorder", 0, token=False) as bus:

        def on_sample(sample) -> None:
            key = str(sample.key_expr)
            data = sample.payload.to_bytes()
            try:
                archive.add(key, data)
            except ValueError as exc:  # not a lanebus data key: no schema to store it under
                bus.drops.drop("unknown_key", key, str(exc))
                return
            if key == keys.control(cfg.run):
                try:
                    if wire.decode("Control", data).command == wire.Control.STOP:
                        stop.set()
                except wire.WireError as exc:
                    bus.drops.drop(exc.kind, key, str(exc))

        bus.subscribe_raw(keys.everything(cfg.run), on_sample)
        # a launcher that died without STOP still leaves a finished archive
        bus.when_gone({"launcher"}, lambda role, _ident: stop_because(stop, f"the {role} left the bus; finishing"))
        bus.announce()  # after the subscription: whoever sees the token knows recording has begun
        if ready is not None:
            ready.set()
        while not stop.wait(0.2):
            pass
        time.sleep(grace_s)  # messages already in flight from other roles
        counts = dict(archive.counts)
    log.info("recorder wrote %d messages to %s", sum(counts.values()), path)
    return counts
