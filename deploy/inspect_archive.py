"""``lanebus inspect``: what an MCAP archive holds, readable at a glance.

    print(inspect_archive("runs/local-.../archive.mcap"))
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from common.archive import finished_cleanly, read_metadata, summarize

__all__ = ["inspect_archive"]


def inspect_archive(path: str | Path, as_json: bool = False) -> str:
    if not Path(path).is_file():
        raise FileNotFoundError(f"archive {str(path)!r} does not exist")
    finished = finished_cleanly(path)
    s = summarize(path)
    if as_json:
        return json.dumps({"path": s.path, "finished": finished, "messages": s.messages, "bytes": s.bytes, "start_ns": s.start_ns,
                           "end_ns": s.end_ns, "duration_s": s.duration_s, "channels": s.channels,
                           "metadata": read_metadata(path)}, indent=2)
    when = "-" if s.start_ns is None else time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(s.start_ns / 1e9))
    lines = [f"archive:   {s.path}",
             "finished:  " + ("yes" if finished else f"NO: the writer never finished it; every complete chunk is read "
                                                      f"below, and `lanebus recover {s.path}` writes a finished copy"),
             f"messages:  {s.messages} ({s.bytes / 1e6:.2f} MB of payload)",
             f"time span: {s.duration_s:.1f} s from {when}", f"metadata:  {', '.join(s.metadata) or '-'}",
             "", f"{'channel':<44} {'schema':<18} {'messages':>9} {'MB':>8}"]
    for topic in sorted(s.channels):
        ch = s.channels[topic]
        lines.append(f"{topic:<44} {ch['schema']:<18} {ch['messages']:>9} {ch['bytes'] / 1e6:>8.2f}")
    return "\n".join(lines)
