"""What bounds the recorder's archive: how much refused traffic it stores, and the free disk it leaves.

A flood of bad messages must not fill the disk: each ``#rejected`` channel stores at most
``--record.rejected-per-min`` payloads and ``--record.rejected-mb-per-min`` MB per minute; the rest are
counted (``rejected_skipped``), never stored. And the recorder stops, its archive finished, once the
archive's filesystem has less than ``--record.min-free-mb`` free.

    budget = RejectedBudget(per_min=1000, mb_per_min=16.0)
    if budget.take("lanebus/r/rollout#rejected", len(data)): archive it
    guard = DiskGuard(archive_path, min_free_mb=256.0)
    why = guard.low()   # '' while there is room (or until it is time to look again)
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

__all__ = ["RejectedBudget", "DiskGuard"]


class RejectedBudget:
    """Per channel, at most ``per_min`` payloads and ``mb_per_min`` MB stored in each ``window_s`` window (a fixed
    window from the channel's first payload in it)."""

    def __init__(self, per_min: int, mb_per_min: float, window_s: float = 60.0, clock=time.monotonic):
        self.per_min, self.max_bytes, self.window_s, self.clock = per_min, mb_per_min * 1e6, window_s, clock
        self._windows: dict[str, list] = {}  # channel -> [window start, payloads, bytes]

    def take(self, channel: str, n_bytes: int) -> bool:
        """True if a payload of ``n_bytes`` on ``channel`` fits this window's budget (and is counted in it)."""
        now = self.clock()
        w = self._windows.get(channel)
        if w is None or now - w[0] >= self.window_s:
            w = self._windows[channel] = [now, 0, 0]
        if w[1] + 1 > self.per_min or w[2] + n_bytes > self.max_bytes:
            return False
        w[1] += 1
        w[2] += n_bytes
        return True


class DiskGuard:
    """Looks at the free space of the archive's filesystem at most every ``every_s`` seconds."""

    def __init__(self, path: str | Path, min_free_mb: float, every_s: float = 1.0, clock=time.monotonic):
        self.folder, self.min_free_mb, self.every_s, self.clock = Path(path).parent, min_free_mb, every_s, clock
        self._checked = -float("inf")

    def low(self, force: bool = False) -> str:
        """Why the recorder must stop ('' while there is room, or when it is not time to look again)."""
        if self.min_free_mb <= 0 or (not force and self.clock() - self._checked < self.every_s):
            return ""
        self._checked = self.clock()
        free_mb = shutil.disk_usage(self.folder).free / 1e6
        if free_mb >= self.min_free_mb:
            return ""
        return (f"the archive's filesystem ({self.folder}) has {free_mb:.0f} MB free, less than --record.min-free-mb "
                f"{self.min_free_mb:g}")
