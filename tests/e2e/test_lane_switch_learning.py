"""The default `lanebus train` (DQN, 8000 env steps, lane switching) beats always-stay through the distributed path.

By default the checkpoint keeps the best greedy-scoring weights (scored every 1000 updates on seeds 20000+,
never the evaluation's). Five default runs led always-stay by 3.32, 3.08, 2.29, 2.95 (± 0.8: beyond two
standard errors) and, in one fresh-clone CI run, 1.75 ± 1.20 (one crash in 30 episodes: a tie at 2 s.e.).
Three more on seeds 0-2, compared seed by seed (paired), led by 2.29 +- 0.68, 3.17 +- 0.56 and 2.07 +- 0.64.
So the test asks for what held in every run, a lead of more than one return point (0.75 m/s) with at most
3 crashes in 30: a crash costs about 20 return points on its seed, and one in 30 episodes can bring the lead
within two standard errors.
"""

import json
import subprocess
import sys

import pytest

from actors.evaluate import EvalResult, compare


@pytest.mark.slow
def test_default_dqn_run_beats_always_stay_on_lane_switching(tmp_path, endpoint):
    res = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "train", "--actors", "2", "--run", "lanes", "--out", str(tmp_path),
         "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    (run_dir,) = list(tmp_path.glob("lanes-*"))
    summary = json.loads((run_dir / "summary.json").read_text())
    results = {r["policy"]: EvalResult(**r) for r in summary["eval"]}
    trained, stay = results["dqn (greedy)"], results["always-stay"]
    assert trained.episodes == stay.episodes == 30
    diff, se, verdict = compare(trained, stay)
    assert diff > 1.0, (diff, se, verdict, summary["eval"])
    assert trained.crash_rate <= 0.1 and trained.mean_speed > stay.mean_speed + 1.0
    assert summary["learner"]["learner/env_steps"] >= 8000 and summary["learner"]["ingest/seq_gaps"] == 0
