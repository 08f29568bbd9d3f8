"""`lanebus train --cores`: the actor on one core, the learner and the recorder on the other; with two actors on two
cores an actor on each and the learner and recorder on both. Every thread of each process is checked (what
`os.sched_getaffinity` reports for each of its threads while the run trains)."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lanebus.common.config import format_cores
from tests.cartpole_run import role_pid


def _thread_cores(pid: int) -> set[frozenset[int]]:
    """The core sets of every thread of ``pid`` (one set if the whole process is pinned alike)."""
    out = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out.add(frozenset(os.sched_getaffinity(int(tid))))
        except OSError:  # the thread ended meanwhile
            pass
    return out


def _pinned_run(tmp_path, endpoint, actors: int, cores: tuple[int, int]) -> tuple[dict, str]:
    """A CartPole run with ``--actors actors --cores a,b``: the core sets of each role's threads while it
    trains (by role; actors as "actor i"), and the launcher's output. The run must finish with a checkpoint."""
    a, b = cores
    run = subprocess.Popen(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "8000", "--actors",
         str(actors), "--dqn.hidden", "16", "--eval.episodes", "2", "--eval.select-every", "0", "--run", "pinned",
         "--out", str(tmp_path), "--bus.listen", endpoint, "--cores", f"{a},{b}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pids = {**{f"actor {i}": role_pid(tmp_path, "actor", i) for i in range(actors)},
                **{role: role_pid(tmp_path, role) for role in ("learner", "record")}}
        assert all(pids.values()), pids
        time.sleep(3)  # every role is up with its Zenoh and torch threads
        seen = {role: _thread_cores(pid) for role, pid in pids.items()}
        out, err = run.communicate(timeout=300)
        assert run.returncode == 0, err[-3000:]
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    (run_dir,) = Path(tmp_path).glob("pinned-*")
    assert (run_dir / "checkpoint.safetensors").is_file()
    return seen, out


TWO_CORES = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores this process may use")


@TWO_CORES
def test_the_actor_gets_a_core_and_the_learner_and_recorder_the_other(tmp_path, endpoint):
    a, b = sorted(os.sched_getaffinity(0))[:2]
    seen, out = _pinned_run(tmp_path, endpoint, 1, (a, b))
    assert seen == {"actor 0": {frozenset({a})}, "learner": {frozenset({b})}, "record": {frozenset({b})}}, seen
    assert f"lanebus: cores {a},{b}: actors on cores {a}; learner and recorder on core {b}" in out


@TWO_CORES
def test_two_actors_on_two_cores_get_one_each_and_the_learner_and_recorder_both(tmp_path, endpoint):
    a, b = sorted(os.sched_getaffinity(0))[:2]
    seen, out = _pinned_run(tmp_path, endpoint, 2, (a, b))
    both = frozenset({a, b})
    assert seen == {"actor 0": {frozenset({a})}, "actor 1": {frozenset({b})}, "learner": {both},
                    "record": {both}}, seen
    note = f"an actor on each of cores {format_cores((a, b))}; the learner and recorder on all of them"
    assert f"lanebus: cores {a},{b}: {note}" in out, out[-2000:]
