"""DQN learns CartPole-v1 through the whole distributed path (router, recorder, learner, actor)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lanebus import deploy

CONFIG = Path(deploy.__file__).parent / "configs" / "cartpole_dqn.toml"


def _train(tmp_path, endpoint, replay: str, seed: int) -> dict:
    out = tmp_path / f"seed{seed}"
    res = subprocess.run(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--config", str(CONFIG), "--run", "cartpole",
         "--out", str(out), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet", "--seed", str(seed),
         "--dqn.prioritized", str(replay == "prioritized").lower()],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    (run_dir,) = list(out.glob("cartpole-*"))
    return json.loads((run_dir / "summary.json").read_text())


@pytest.mark.parametrize("replay", ["uniform", "prioritized"])
def test_dqn_reaches_400_on_cartpole(tmp_path, endpoint, replay):
    # DQN on CartPole sometimes lands in a basin it does not leave within the budget (scores 150-300 all run
    # long; 2 of about 8 CI runs, none of 11 runs here, 1 of 4 seeds trained in one process): a second seed is
    # tried then, and its run must pass every check. Both failing is a failure.
    summary = _train(tmp_path, endpoint, replay, seed=0)
    if summary["eval"][0]["mean_return"] < 400:
        first = summary["eval"][0]["mean_return"]
        summary = _train(tmp_path, endpoint, replay, seed=1)
        print(f"seed 0 ended at {first:.1f}; seed 1 at {summary['eval'][0]['mean_return']:.1f}")
    trained = summary["eval"][0]
    assert trained["episodes"] == 100  # the default evaluation: 100 fixed seeds
    assert trained["mean_return"] >= 400, summary["eval"]
    assert summary["learner"]["ingest/seq_gaps"] == 0
    assert summary["learner"]["select/scores"] >= 10  # the config's checkpoint selection ran
    if replay == "prioritized":  # beta annealed to 1 over the budget
        assert summary["learner"]["replay/priority_beta"] == pytest.approx(1.0, abs=0.01)
