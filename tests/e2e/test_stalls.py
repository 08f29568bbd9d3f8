"""A learner or a recorder frozen for 15 s (SIGSTOP) costs the run nothing: no role gives up on it, no
rollout is lost from the learner or the archive, and the run finishes."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from common.archive import read_messages


def _pid_of(role: str, run_root) -> int | None:
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmd = open(f"/proc/{entry}/cmdline", "rb").read().split(b"\0")
            except OSError:
                continue
            if b"deploy.cli" in cmd and role.encode() in cmd and any(str(run_root).encode() in c for c in cmd):
                return int(entry)
    return None


@pytest.mark.slow
@pytest.mark.parametrize("role", ["learner", "record"])
def test_a_15_second_stall_loses_nothing(tmp_path, endpoint, role):
    launcher = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "train", "--env", "CartPole-v1", "--steps", "20000", "--actors", "2",
         "--dqn.hidden", "32", "32", "--eval.episodes", "2", "--eval.select-every", "0", "--run", "stall",
         "--out", str(tmp_path), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    pid = None
    while pid is None and time.monotonic() < deadline:
        pid = _pid_of(role, tmp_path)
        time.sleep(0.2)
    assert pid is not None, f"no {role} process"
    time.sleep(4.0)  # training under way
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(15.0)
        assert launcher.poll() is None, "the run ended while the role was stopped"
    finally:
        os.kill(pid, signal.SIGCONT)
    out, err = launcher.communicate(timeout=600)
    assert launcher.returncode == 0, err[-3000:]
    (run_dir,) = tmp_path.glob("stall-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    learner = summary["learner"]
    assert learner["learner/finished"] == 1 and learner["ingest/seq_gaps"] == 0 and learner["bus/dropped"] == 0
    assert summary["archive_check"]["complete"] and summary["archive_check"]["seq_gaps"] == {}
    archived = {}
    for m in read_messages(run_dir / "archive.mcap"):
        if m.type_name == "Rollout":
            archived[m.topic] = archived.get(m.topic, 0) + 1
    for a in (0, 1):
        assert archived[f"lanebus/stall/rollout/{a}"] == learner[f"ingest/rollouts/{a}"]
