"""Policies of one evaluation play the same seeds, so they are compared seed by seed (paired)."""

import math

import numpy as np

from lanebus.actors.evaluation.evaluate import (
    Episode,
    EvalResult,
    compare,
    evaluate_run,
    paired,
    summarize,
)
from lanebus.actors.evaluation.table import format_eval
from lanebus.common.config import RunConfig
from lanebus.common.config.options import from_dict


def _episodes(returns) -> list[Episode]:
    return [Episode(float(r), 40, False, 20.0, 0) for r in returns]


def test_a_small_lead_on_every_seed_is_found_paired_and_missed_unpaired():
    rng = np.random.default_rng(0)
    traffic = rng.normal(28.0, 4.0, size=200)  # what a seed's traffic does to every policy alike
    lead = 0.3 + rng.normal(0.0, 0.5, size=200)  # a's own edge, small beside the traffic
    a, b = summarize("a", _episodes(traffic + lead)), summarize("b", _episodes(traffic))
    assert paired(a, b)
    diff, se, verdict = compare(a, b)
    d = (traffic + lead) - traffic
    assert math.isclose(diff, d.mean(), abs_tol=1e-9)
    assert math.isclose(se, d.std() / math.sqrt(199), rel_tol=1e-9)  # by hand: the s.e. of the per-seed differences
    assert verdict == "beats"
    # without the per-episode returns (an older summary.json) it falls back to the unpaired s.e. and ties
    a0, b0 = (EvalResult(**{**r.as_dict(), "returns": ()}) for r in (a, b))
    diff0, se0, verdict0 = compare(a0, b0)
    assert diff0 == diff and math.isclose(se0, math.hypot(a.stderr_return, b.stderr_return)) and se0 > 5 * se
    assert verdict0 == "ties"


def test_results_of_different_lengths_are_not_paired():
    a = summarize("a", _episodes(range(30)))
    b = summarize("b", _episodes(range(20)))
    assert not paired(a, b)
    assert compare(a, b)[1] == math.hypot(a.stderr_return, b.stderr_return)


def test_a_real_evaluation_carries_each_policys_returns_in_seed_order_and_says_it_pairs(tmp_path):
    cfg = from_dict(RunConfig, {"env": {"id": "CartPole-v1"}, "out": str(tmp_path), "eval": {"episodes": 6}})
    results = evaluate_run(cfg, None, processes=1)
    assert [r.policy for r in results] == ["random", "always-0", "always-1"]
    for r in results:
        assert len(r.returns) == 6 and math.isclose(np.mean(r.returns), r.mean_return)
    # the cached references come back with their returns, so a later run's comparison pairs too
    again = evaluate_run(cfg, None, processes=1)
    assert [list(r.returns) for r in again] == [list(r.returns) for r in results]
    trained = EvalResult(**{**results[0].as_dict(), "policy": "dqn (greedy)"})
    text = format_eval([trained.as_dict(), *(r.as_dict() for r in results)])
    assert "dqn (greedy) vs always-1" in text and "paired s.e., seed by seed" in text  # always-1: the best constant


def test_an_evaluation_in_a_script_read_from_stdin_plays_in_its_worker_processes(tmp_path):
    """``python -`` (a notebook cell piped in, the docs' Python blocks): its workers start and finish."""
    import subprocess
    import sys

    script = ("from lanebus.actors.evaluation.evaluate import evaluate_run\n"
              "from lanebus.common.config import RunConfig\n"
              "from lanebus.common.config.options import from_dict\n"
              "cfg = from_dict(RunConfig, {'env': {'id': 'CartPole-v1'}, 'eval': {'episodes': 4}})\n"
              "print(len(evaluate_run(cfg, None, processes=2, cache=False)))\n")
    res = subprocess.run([sys.executable, "-"], input=script, capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.strip() == "3", res.stderr[-2000:]
