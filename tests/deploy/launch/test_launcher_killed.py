"""A launcher killed with SIGKILL takes no role with it into orphanhood, the archive is finished, and the run's
leftover credentials are never presented to a later router on its port."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mcap.reader import make_reader

from lanebus.common.bus import keys
from lanebus.common.bus.credentials import RunCredentials
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
from tests.cartpole_run import wait_until_training


def _roles_of(run_root: Path) -> list[int]:
    """Pids of processes whose command line names a file under ``run_root`` (the roles of that run)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if "lanebus.deploy.cli" in cmdline and str(run_root) in cmdline:
                pids.append(int(entry.name))
    return pids


def test_roles_stop_and_the_archive_is_finished_when_the_launcher_dies(tmp_path, endpoint):
    launcher = subprocess.Popen(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "10000000", "--actors", "1",
         "--out", str(tmp_path), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(_roles_of(tmp_path)) < 4 and time.monotonic() < deadline:  # launcher, recorder, learner, actor
            time.sleep(0.5)
        roles = _roles_of(tmp_path)
        assert len(roles) == 4, roles
        wait_until_training(tmp_path, "local", actors=(0,))  # the actor's rollouts are in the archive
        assert RunCredentials.find(endpoint) is not None  # the run's monitor user, while it runs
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
        assert reader.get_summary() is not None  # finished: footer and summary are there
        rollouts = sum(1 for _ in reader.iter_messages(topics=[keys.rollout("local", 0)]))
    assert rollouts > 0
    (piece,) = json.loads((archive.parent / "archive-index.json").read_text())["pieces"]
    assert piece["state"] == "finished", piece
    recorded = json.loads((archive.parent / "recorder_summary.json").read_text())
    assert recorded["counts"][keys.rollout("local", 0)] == rollouts
    # it could not remove its credentials; they name a dead launcher now, so the next router there gets none
    assert RunCredentials.find(endpoint) is None
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    with Bus(cfg, "next", "router", 0, mode="router", listen=endpoint, token=False):
        with Bus(cfg, "next", "monitor", 0, token=False) as joined:
            assert joined.session.info.routers_zid()
