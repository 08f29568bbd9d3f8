"""A Recorder role on a thread of the test's process, for the recorder tests."""

from __future__ import annotations

import threading
from pathlib import Path

from lanebus.common.config import RunConfig
from lanebus.deploy.archive.recorder import Recorder


class RecorderThread:
    """A Recorder on a thread; ready once its subscriptions are; ``join()`` returns its summary."""

    def __init__(self, cfg: RunConfig, path: Path, grace_s: float = 0.5):
        self.ready, self.error, self.recorder = threading.Event(), [], Recorder(cfg, path, grace_s=grace_s)
        self.recorder.ready = self.ready
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.ready.wait(30), self.error

    def _run(self) -> None:
        try:
            self.recorder.run()
        except BaseException as exc:  # noqa: BLE001 -- shown by the test
            self.error.append(exc)
            self.ready.set()

    def join(self, timeout: float = 30) -> dict:
        self.thread.join(timeout)
        assert not self.thread.is_alive() and not self.error, self.error
        return self.recorder.final_summary
