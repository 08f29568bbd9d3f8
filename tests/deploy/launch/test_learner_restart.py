"""kill -9 of the learner mid-run: the launcher restarts it from its resume state, it catches up from the
archive (what the dead process had goes back into replay; what it never took in is taken now), versions
keep rising, and the run finishes with its checkpoint and every archived rollout counted exactly once."""

import json
import os
import signal
import time
from collections import defaultdict

from lanebus.common.archive.mcap_file import read_messages
from lanebus.common.bus import keys, wire
from tests.cartpole_run import role_pid, start_run, wait_until_training


def test_a_killed_learner_comes_back_from_its_resume_state(tmp_path, endpoint):
    launcher = start_run(tmp_path, endpoint, "lrn", extra=("--resume-every", "1"))
    pid = role_pid(tmp_path, "learner")
    assert pid is not None
    (run_dir,) = tmp_path.glob("lrn-*")
    assert role_pid(tmp_path, "actor", 1) is not None
    wait_until_training(tmp_path, "lrn")
    time.sleep(3.0)  # several resume states written
    os.kill(pid, signal.SIGKILL)
    out, err = launcher.communicate(timeout=600)
    assert launcher.returncode == 0, err[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert [r["exit_code"] for r in summary["restarts"]["learner"]] == [-signal.SIGKILL]
    learner = summary["learner"]
    assert learner["learner/finished"] == 1 and (run_dir / "checkpoint.safetensors").is_file()
    assert learner["learner/restarts"] == 1
    assert learner["catch_up/refilled_steps"] > 0  # replay came back from the archive
    assert learner["learner/env_steps"] >= 20000
    seqs = defaultdict(list)  # (actor, process) -> sequence numbers in the archive
    versions = []
    for m in read_messages(run_dir / "archive.mcap"):
        if m.type_name == "Rollout":
            r = wire.decode("Rollout", m.data)
            seqs[(r.actor_id, r.actor_epoch)].append(r.seq)
        elif m.type_name == "Weights" and m.topic == keys.weights("lrn"):
            versions.append(wire.decode("Weights", m.data).version)
    for key, got in seqs.items():
        assert got == list(range(len(got))), f"{key}: a hole in the sequence"
    for actor in (0, 1):  # every archived rollout counted once, by the two learner processes together
        assert learner[f"ingest/rollouts/{actor}"] == sum(len(v) for k, v in seqs.items() if k[0] == actor)
    assert learner["ingest/seq_gaps"] == 0
    # versions never go back: the restarted learner publishes above everything the archive held (the one
    # repeat allowed is the final weights, broadcast again at the budget)
    assert all(b >= a for a, b in zip(versions, versions[1:])), versions
    assert sum(b == a for a, b in zip(versions, versions[1:])) <= 1, versions
