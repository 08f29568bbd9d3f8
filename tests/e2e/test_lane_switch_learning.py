"""The default `lanebus train` (DQN, 8000 env steps, lane switching) beats always-stay through the distributed path.

By default the checkpoint keeps the best greedy-scoring weights (scored every 1000 updates on seeds 20000+,
never the evaluation's), and the evaluation plays the default 100 fixed seeds. The default DQN crashes in
0-4.5% of episodes (200 seeds, five runs), and a crash costs about 25 return points on its seed. On 30 seeds,
as the evaluation used to play, 15 default runs led always-stay by 0.94-2.76 (7 tied at two paired standard
errors, mostly on one crash; the 0.94 was a fresh-clone CI run). The same five checkpoints on 200 seeds led
by 1.47-2.37 (+- 0.28-0.35, all beyond two standard errors), and on the default 100 by 0.98-2.07 (four of the
five beyond two standard errors). So the test asks for what held in every run on 100 seeds: a lead of more
than half a return point, at most 10 crashes in 100 and an ego faster than always-stay's by 1 m/s, which a
policy that learned nothing (always-stay itself: 0, always-right: -0.8, random: -9) never meets.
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
    assert trained.episodes == stay.episodes == 100
    diff, se, verdict = compare(trained, stay)
    shown = [{k: r[k] for k in ("policy", "mean_return", "stderr_return", "crash_rate")} for r in summary["eval"]]
    assert diff > 0.5, (diff, se, verdict, shown)
    assert trained.crash_rate <= 0.1 and trained.mean_speed > stay.mean_speed + 1.0, shown
    assert summary["learner"]["learner/env_steps"] >= 8000 and summary["learner"]["ingest/seq_gaps"] == 0
