"""The run folder's layout, in one place: what `lanebus train` writes and every role and tool reads.

    runs/<run>-<YYYYmmdd-HHMMSS>/
        archive.mcap            every message of the run (the recorder); its first piece if it was split
        archive_0001.mcap, ...  the next pieces (--record.split-mb, --record.split-s, a restarted recorder)
        archive-index.json      the archive's pieces in order (common/archive/pieces.py)
        checkpoint.safetensors  the learner's acting network (safetensors, never pickle)
        resume.safetensors      the learner's whole state, saved every --resume-every s (a restart starts there)
        config.json             the resolved config every role read
        learner_summary.json    the learner's counters (the learner)
        recorder_summary.json   what the archive holds per key, rejected payloads, sequence gaps (the recorder)
        summary.json            the learner's counters and the evaluation (the launcher)
        logs/<role>.log         each process's output

    >>> folder = RunFolder("runs/local-20261214-120000")
    >>> folder.checkpoint.name, folder.log("actor-0").as_posix()
    ('checkpoint.safetensors', 'runs/local-20261214-120000/logs/actor-0.log')
"""

from __future__ import annotations

import time
from pathlib import Path

__all__ = ["RunFolder", "RunFolderError", "ARCHIVE_NAME", "ARCHIVE_INDEX_NAME", "CHECKPOINT_NAME", "CONFIG_NAME", "LEARNER_SUMMARY_NAME", "RESUME_NAME", "RECORDER_SUMMARY_NAME",
           "SUMMARY_NAME"]

ARCHIVE_NAME = "archive.mcap"
ARCHIVE_INDEX_NAME = "archive-index.json"  # common/archive/pieces.py names it from ARCHIVE_NAME
CHECKPOINT_NAME = "checkpoint.safetensors"
RESUME_NAME = "resume.safetensors"
CONFIG_NAME = "config.json"
LEARNER_SUMMARY_NAME = "learner_summary.json"
SUMMARY_NAME = "summary.json"
RECORDER_SUMMARY_NAME = "recorder_summary.json"


class RunFolderError(ValueError):
    """A run folder that cannot be made where ``--out`` says; the message names the path and why."""


class RunFolder:
    """Paths inside one run folder."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @classmethod
    def create(cls, out: str | Path, run: str) -> "RunFolder":
        """``<out>/<run>-<timestamp>`` with its logs/ folder: a fresh folder per run, never an earlier one."""
        base = Path(out) / f"{run}-{time.strftime('%Y%m%d-%H%M%S')}"
        path, n = base, 1
        while path.exists():
            n += 1
            path = Path(f"{base}-{n}")
        try:
            (path / "logs").mkdir(parents=True)
        except OSError as exc:
            raise RunFolderError(f"--out {str(out)!r}: cannot make the run folder {str(path)!r} there "
                                 f"({exc.strerror or exc})") from None
        return cls(path)

    archive = property(lambda self: self.root / ARCHIVE_NAME)
    archive_index = property(lambda self: self.root / ARCHIVE_INDEX_NAME)
    checkpoint = property(lambda self: self.root / CHECKPOINT_NAME)
    resume = property(lambda self: self.root / RESUME_NAME)
    config = property(lambda self: self.root / CONFIG_NAME)
    learner_summary = property(lambda self: self.root / LEARNER_SUMMARY_NAME)
    recorder_summary = property(lambda self: self.root / RECORDER_SUMMARY_NAME)
    summary = property(lambda self: self.root / SUMMARY_NAME)

    def log(self, role: str) -> Path:
        return self.root / "logs" / f"{role}.log"
