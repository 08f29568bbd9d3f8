"""A command whose reader stops reading (`lanebus inspect RUN | head`) ends quietly, as a shell's tools do."""

import os
import subprocess
import sys
import time

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.bus import keys, wire


def test_a_closed_stdout_ends_inspect_without_a_traceback(tmp_path):
    archive = tmp_path / "archive.mcap"
    with ArchiveWriter(archive) as w:
        for i in range(300):  # one line per channel: more than a pipe's first write
            now = time.time_ns()
            w.add(keys.metrics(f"r{i}", "learner", 0), wire.encode(wire.Metrics(role="learner", id=0, wall_time=now / 1e9,
                                                                             values={"x": 1.0})), now)
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line is written: every write fails with EPIPE
    res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "inspect", str(archive)], stdout=write,
                         stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(write)
    assert "Traceback" not in res.stderr and "BrokenPipe" not in res.stderr, res.stderr
    assert res.returncode == 141  # 128 + SIGPIPE, what `yes | head` leaves behind
    ok = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "inspect", str(archive)], capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0 and "r299" in ok.stdout, ok.stderr  # read to the end, it prints every channel
