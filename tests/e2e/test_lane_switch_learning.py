"""The default `lanebus train` (DQN, 16000 env steps, lane switching) beats always-stay through the distributed path.

By default the checkpoint keeps the best greedy-scoring weights (scored every 1000 updates on seeds 20000+,
never the evaluation's), and the evaluation plays the default 100 fixed seeds. A crash costs about 25 return
points on its seed, so the test is set by how often the default policy crashes. At the default 16000 steps
eight runs (seeds 1-8) crashed in 0-7% of 200 evaluation episodes and led always-stay by 1.23-2.72 there; on
the default 100 seeds by 0.93-2.59, seven of the eight beyond two paired standard errors (the eighth, 7%
crashes, +0.93 +- 0.79). At 8000 steps, the default before, five runs led by 1.47-2.37 on 200 seeds and by
0.98-2.07 on 100. So the test asks for what held in every run on 100 seeds: a lead of more than half a return
point, at most 10 crashes in 100 and an ego faster than always-stay's by 1 m/s, which a policy that learned
nothing (always-stay itself: 0, always-right: -0.8, random: -9) never meets. It takes about 6 minutes here
(344-367 s in fresh-clone CI runs): training, then the references on 100 seeds.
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
        capture_output=True, text=True, timeout=1800)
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
    assert summary["learner"]["learner/env_steps"] >= 16000 and summary["learner"]["ingest/seq_gaps"] == 0
