"""REINFORCE and PPO learn CartPole-v1 through the whole distributed path."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lanebus import deploy

CONFIGS = Path(deploy.__file__).parent / "configs"


@pytest.mark.parametrize("algo, threshold", [("reinforce", 400), ("ppo", 450)])
def test_policy_gradient_learns_cartpole(tmp_path, endpoint, algo, threshold):
    res = subprocess.run(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--config", str(CONFIGS / f"cartpole_{algo}.toml"),
         "--run", algo, "--out", str(tmp_path), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    (run_dir,) = list(tmp_path.glob(f"{algo}-*"))
    summary = json.loads((run_dir / "summary.json").read_text())
    learner = summary["learner"]
    assert summary["eval"][0]["mean_return"] >= threshold, summary["eval"]
    assert learner["policy/version"] == learner["learner/updates"] > 0  # every update bumps the version
    assert learner["ingest/seq_gaps"] == 0
    assert "onpolicy/dropped_fraction" in learner and "policy/lag_mean" in learner
