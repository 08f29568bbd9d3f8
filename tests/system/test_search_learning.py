"""Hill-climbing and ES learn CartPole-v1 through the whole distributed path (router, recorder, learner, actors)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lanebus import deploy

CONFIGS = Path(deploy.__file__).parent / "configs"


@pytest.mark.parametrize("algo", ["es", "hillclimb"])
def test_search_reaches_300_on_cartpole(tmp_path, endpoint, algo):
    res = subprocess.run(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--config", str(CONFIGS / f"cartpole_{algo}.toml"),
         "--algo", algo, "--run", algo, "--out", str(tmp_path), "--bus.listen", endpoint,
         "--bus.connect", endpoint, "--quiet"],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    (run_dir,) = list(tmp_path.glob(f"{algo}-*"))
    summary = json.loads((run_dir / "summary.json").read_text())
    trained, learner = summary["eval"][0], summary["learner"]
    assert trained["episodes"] == 100  # the default evaluation: 100 fixed seeds
    assert trained["mean_return"] >= 300, summary["eval"]
    # every score reached the learner and was used: no gaps, no stale or short generations
    assert learner["learner/finished"] == 1.0 and learner["learner/env_steps"] >= 100_000
    assert (learner["search/seq_gaps"], learner["search/missing_fitness"], learner["bus/dropped"]) == (0, 0, 0)
