"""A launcher killed with SIGKILL takes no role with it into orphanhood, and the archive is finished."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mcap.reader import make_reader


def _roles_of(run_root: Path) -> list[int]:
    """Pids of processes whose command line names a file under ``run_root`` (the roles of that run)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if "deploy.cli" in cmdline and str(run_root) in cmdline:
                pids.append(int(entry.name))
    return pids


def test_roles_stop_and_the_archive_is_finished_when_the_launcher_dies(tmp_path, endpoint):
    launcher = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "train", "--env", "CartPole-v1", "--steps", "10000000", "--actors", "1",
         "--out", str(tmp_path), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(_roles_of(tmp_path)) < 3 and time.monotonic() < deadline:  # recorder, learner, actor
            time.sleep(0.5)
        roles = _roles_of(tmp_path)
        assert len(roles) == 3, roles
        while time.monotonic() < deadline:  # training is under way: the recorder has flushed chunks
            archives = list(tmp_path.glob("*/archive.mcap"))
            if archives and archives[0].stat().st_size > 100_000:
                break
            time.sleep(0.5)
    finally:
        os.kill(launcher.pid, signal.SIGKILL)
        launcher.wait()
    deadline = time.monotonic() + 30
    while _roles_of(tmp_path) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _roles_of(tmp_path) == [], "roles outlived their launcher"
    (archive,) = tmp_path.glob("*/archive.mcap")
    with open(archive, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # finish() ran: footer and summary are there
        assert sum(1 for _ in reader.iter_messages()) > 0
