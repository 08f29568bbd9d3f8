"""A learner or a recorder frozen for 15 s (SIGSTOP) costs the run nothing: no role gives up on it, no
rollout is lost from the learner or the archive, and the run finishes."""

import json
import os
import signal
import time

import pytest

from lanebus.common.archive.mcap_file import read_messages
from lanebus.common.config import DQNConfig
from tests.cartpole_run import STEPS, role_pid, start_run, wait_until_training


@pytest.mark.parametrize("role", ["learner", "record"])
def test_a_15_second_stall_loses_nothing(tmp_path, endpoint, role):
    launcher = start_run(tmp_path, endpoint, "stall")
    pid = role_pid(tmp_path, role)
    assert pid is not None, f"no {role} process"
    wait_until_training(tmp_path, "stall")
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
    for a in (0, 1):  # both actors took part (neither stuck asking for weights), and all of it is archived
        assert learner.get(f"ingest/rollouts/{a}", 0) > 0, f"actor {a} sent nothing: {summary['roles']}"
        assert archived[f"lanebus/stall/rollout/{a}"] == learner[f"ingest/rollouts/{a}"]
    # the stalled learner was not flooded: the actors kept to its credit
    dqn = DQNConfig()
    assert learner["learner/env_steps"] <= STEPS + dqn.credit_slack + 2 * dqn.unroll, summary["roles"]
