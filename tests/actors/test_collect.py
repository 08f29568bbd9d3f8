"""`lanebus collect`: actors drive a fixed policy only to record data; the archive holds every rollout the
learner counted, the budget is kept, and `lanebus learn` can use what was recorded."""

import json
import subprocess
import sys

import numpy as np

from lanebus.common.archive.mcap_file import read_messages
from lanebus.common.bus import wire


def _collect(tmp_path, endpoint, policy, *flags):
    return subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "collect", policy, *flags, "--run", "col",
                           "--out", str(tmp_path), "--bus.listen", endpoint, "--quiet"],
                          capture_output=True, text=True, timeout=600)


def test_the_expert_records_lane_switching_data(tmp_path, endpoint):
    res = _collect(tmp_path, endpoint, "expert", "--steps", "400", "--actors", "2")
    assert res.returncode == 0, res.stderr[-3000:]
    (run_dir,) = tmp_path.glob("col-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    c = summary["collected"]
    assert c["policy"] == "expert" and 400 <= c["env_steps"] < 400 + 2 * 8  # the credit holds the budget
    assert summary["archive_check"]["complete"] and summary["checkpoint"] is None and summary["eval"] == []
    rollouts = [wire.decode("Rollout", m.data) for m in read_messages(run_dir / "archive.mcap") if m.type_name == "Rollout"]
    assert sum(len(wire.to_numpy(r.actions)) for r in rollouts) == c["env_steps"]
    actions = np.concatenate([wire.to_numpy(r.actions) for r in rollouts])
    assert len(set(actions.tolist())) >= 2  # the expert changes lanes
    assert not any(r.crashed for r in rollouts)


def test_random_cartpole_data_with_epsilon_and_a_bad_policy_name(tmp_path, endpoint):
    res = _collect(tmp_path, endpoint, "always-0", "--env", "CartPole-v1", "--steps", "2000", "--actors", "1",
                   "--collect.epsilon", "0.5")
    assert res.returncode == 0, res.stderr[-3000:]
    (run_dir,) = tmp_path.glob("col-*")
    rollouts = [wire.decode("Rollout", m.data) for m in read_messages(run_dir / "archive.mcap") if m.type_name == "Rollout"]
    actions = np.concatenate([wire.to_numpy(r.actions) for r in rollouts])
    assert 0.15 < actions.mean() < 0.35  # always-0 with half the actions uniform: a quarter are 1
    bad = _collect(tmp_path, endpoint, "sometimes", "--env", "CartPole-v1")
    assert bad.returncode == 2 and "choose one of" in bad.stderr and "Traceback" not in bad.stderr
