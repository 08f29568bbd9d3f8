"""DQN learns CartPole-v1 through the whole distributed path (router, recorder, learner, actor)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

import deploy

CONFIG = Path(deploy.__file__).parent / "configs" / "cartpole_dqn.toml"


@pytest.mark.slow
@pytest.mark.parametrize("replay", ["uniform", "prioritized"])
def test_dqn_reaches_400_on_cartpole(tmp_path, endpoint, replay):
    res = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "train", "--config", str(CONFIG), "--run", "cartpole",
         "--out", str(tmp_path), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet",
         "--dqn.prioritized", str(replay == "prioritized").lower()],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    (run_dir,) = list(tmp_path.glob("cartpole-*"))
    summary = json.loads((run_dir / "summary.json").read_text())
    trained = summary["eval"][0]
    assert trained["episodes"] == 30  # the default evaluation: 30 fixed seeds
    assert trained["mean_return"] >= 400, summary["eval"]
    assert summary["learner"]["ingest/seq_gaps"] == 0
    assert summary["learner"]["select/scores"] >= 10  # the config's checkpoint selection ran
    if replay == "prioritized":  # beta annealed to 1 over the budget
        assert summary["learner"]["replay/priority_beta"] == pytest.approx(1.0, abs=0.01)
