"""`lanebus train --cores`: the actor on one core, the learner and the recorder on the other, every thread of
each process included (what `os.sched_getaffinity` reports for each of its threads while the run trains)."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.e2e.cartpole_run import role_pid


def _thread_cores(pid: int) -> set[frozenset[int]]:
    """The core sets of every thread of ``pid`` (one set if the whole process is pinned alike)."""
    out = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out.add(frozenset(os.sched_getaffinity(int(tid))))
        except OSError:  # the thread ended meanwhile
            pass
    return out


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores this process may use")
def test_the_actor_gets_a_core_and_the_learner_and_recorder_the_other(tmp_path, endpoint):
    a, b = sorted(os.sched_getaffinity(0))[:2]
    run = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "train", "--env", "CartPole-v1", "--steps", "8000", "--actors", "1",
         "--dqn.hidden", "16", "--eval.episodes", "2", "--eval.select-every", "0", "--run", "pinned",
         "--out", str(tmp_path), "--bus.listen", endpoint, "--cores", f"{a},{b}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pids = {role: role_pid(tmp_path, role) for role in ("actor", "learner", "record")}
        assert all(pids.values()), pids
        time.sleep(3)  # every role is up with its Zenoh and torch threads
        seen = {role: _thread_cores(pid) for role, pid in pids.items()}
        out, err = run.communicate(timeout=300)
        assert run.returncode == 0, err[-3000:]
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert seen == {"actor": {frozenset({a})}, "learner": {frozenset({b})}, "record": {frozenset({b})}}, seen
    assert f"lanebus: cores {a},{b}: actors on cores {a}; learner and recorder on core {b}" in out
    (run_dir,) = Path(tmp_path).glob("pinned-*")
    assert (run_dir / "checkpoint.safetensors").is_file()
