"""The default `lanebus train` (DQN, 16000 env steps, lane switching with the lane-change guard) beats always-stay
beyond two paired standard errors, through the distributed path.

By default the checkpoint keeps the best greedy-scoring weights (scored every 1000 updates on seeds 20000+,
never the evaluation's), and the evaluation plays the default 100 fixed seeds. The test asks for the
verdict "beats" (a lead beyond two paired standard errors), and for a lead of more than one return point, at
most 2 crashes in 100 and an ego faster than always-stay's by 1 m/s, which a policy that learned nothing
(always-stay itself, the other constant policies, random) never meets; docs/results.md has the default run's
current figures. It is one of the longest tests: training, then the references on 100 seeds.
"""

import json
import subprocess
import sys

from lanebus.actors.evaluation.evaluate import EvalResult, compare


def test_default_dqn_run_beats_always_stay_on_lane_switching(tmp_path, endpoint):
    res = subprocess.run(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--actors", "2", "--run", "lanes", "--out", str(tmp_path),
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
    assert verdict == "beats" and diff > 1.0, (diff, se, verdict, shown)
    assert trained.crash_rate <= 0.02 and trained.mean_speed > stay.mean_speed + 1.0, shown
    assert summary["learner"]["learner/env_steps"] >= 16000 and summary["learner"]["ingest/seq_gaps"] == 0
