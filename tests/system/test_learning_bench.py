"""bench/learning.py: runs over training seeds that a budget stops and the same command resumes, and the report's
intervals and paired comparison.

The slow test trains tiny CartPole runs for real: one seed, then both seeds with a budget that stops the second
run (the first skipped), then both again, which continues the second with `lanebus train --resume` and reports.
The quick tests write run folders by hand (lane-switching evaluations with every reference and the planner) and
check the report on them with ``--report-only``, and the refusal of other train arguments.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from lanebus.actors.evaluation.evaluate import EvalResult, compare
from tests.helpers import ROOT, free_port, load_bench


def _bench(monkeypatch):
    return load_bench("learning", monkeypatch)


def _state(out):
    return json.loads((out / "learning-state.json").read_text())


def test_a_budget_stops_a_seed_and_the_same_command_resumes_it_then_reports(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    train = ["--", "--env", "CartPole-v1", "--steps", "10000", "--eval.episodes", "3", "--eval.select-every", "0",
             "--actors", "1", "--bus.listen", endpoint, "--bus.connect", endpoint]
    out = tmp_path / "learning"

    def bench(*args, flags=train):
        return subprocess.run([sys.executable, "bench/learning.py", "--out", str(out), "--name", "cp", *args, *flags],
                              cwd=ROOT, capture_output=True, text=True, timeout=240)

    first = bench("--seeds", "0")
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    seed0 = _state(out)["seeds"]["0"]
    assert seed0["finished"] and "seed 0: dqn (greedy)" in first.stdout

    second = bench("--seeds", "0-1", "--budget-s", "7")  # seed 0 skipped; seed 1 stopped while it trains
    assert second.returncode == 3, second.stdout[-3000:] + second.stderr[-3000:]
    assert "seed 0: finished before" in second.stdout and "Continue with the same command" in second.stdout
    stopped = _state(out)["seeds"]["1"]
    assert not stopped["finished"] and _state(out)["seeds"]["0"] == seed0

    refused = bench("--seeds", "0-1", flags=train[:-2])  # other train arguments: refused before anything runs
    assert refused.returncode == 2 and "train arguments after --" in refused.stderr

    third = bench("--seeds", "0-1")
    assert third.returncode == 0, third.stdout[-3000:] + third.stderr[-3000:]
    state = _state(out)
    assert state["seeds"]["0"] == seed0 and state["seeds"]["1"]["finished"]
    resumable = stopped["run_dir"] and (ROOT / stopped["run_dir"] / "resume.safetensors").is_file()
    if resumable:  # stopped while training (the usual case): continued in its own folder, the learner resumed
        assert f"resuming {stopped['run_dir']}" in third.stdout and state["seeds"]["1"]["run_dir"] == stopped["run_dir"]
        summary = json.loads((ROOT / stopped["run_dir"] / "summary.json").read_text())
        assert summary["learner"]["learner/restarts"] >= 1 and summary["learner"]["learner/env_steps"] >= 10000
    else:  # stopped before its resume state was written: trained afresh
        assert "seed 1: training" in third.stdout

    report = json.loads((out / "learning.json").read_text())
    assert report["seeds"] == [0, 1] and (out / "learning.md").is_file()
    trained = report["policies"][0]
    assert trained["policy"] == "dqn (greedy)" and trained["runs"] == 2
    means = trained["per_seed_means"]
    lo, hi = trained["ci"]
    assert trained["mean_return"] == pytest.approx(np.mean(means))
    assert min(means) <= lo <= trained["mean_return"] <= hi <= max(means)
    assert trained["iqm_ci"][0] <= trained["iqm"] <= trained["iqm_ci"][1]
    assert [r["reference"] for r in report["policies"][1:]] == [True] * 3  # random, always-0, always-1: once
    assert report["against_best_rule"] is None  # CartPole has no rule


REFERENCES = {"random": -5.0, "always-left": 1.0, "always-stay": 2.0, "always-right": 0.0, "expert": 6.0,
              "farthest-gap": 5.0, "guard-decides": 7.0, "planner": 12.0}  # offsets from each seed's traffic
OFFSETS = {0: 9.0, 1: 7.0, 2: 3.0}  # the trained policy per training seed: above, at and below guard-decides


def _row(policy: str, returns: np.ndarray) -> dict:
    r = EvalResult(policy, len(returns), float(returns.mean()), float(returns.std()),
                   float(returns.std() / np.sqrt(len(returns) - 1)), 0.1, 20.0, 1.0, 40.0, tuple(returns.tolist()))
    return {**r.as_dict(), "returns": list(r.returns)}


def _runs_by_hand(out, flags: list[str]) -> dict:
    """Three finished runs in ``out`` and their state file; every run's references play the same 12 seeds."""
    rng = np.random.default_rng(0)
    traffic = rng.normal(20.0, 5.0, size=12)  # what a seed's traffic gives every policy alike
    refs = [_row(name, traffic + offset + rng.normal(0.0, 0.3, size=12)) for name, offset in REFERENCES.items()]
    seeds = {}
    for seed, offset in OFFSETS.items():
        run_dir = out / f"lane-s{seed}-20261222-120000"
        run_dir.mkdir(parents=True)
        trained = _row("dqn (greedy)", traffic + offset + rng.normal(0.0, 0.3, size=12))
        (run_dir / "summary.json").write_text(json.dumps({"run_dir": str(run_dir), "train_seconds": 1.0,
                                                          "eval": [trained, *refs]}))
        seeds[str(seed)] = {"run_dir": str(run_dir), "finished": True}
    state = {"name": "lane", "train_args": flags, "seeds": seeds}
    (out / "learning-state.json").write_text(json.dumps(state))
    return state


def test_the_report_pairs_each_seed_with_the_best_rule_and_shares_the_room_to_the_planner(tmp_path, monkeypatch):
    learning = _bench(monkeypatch)
    _runs_by_hand(tmp_path, ["--steps", "100"])
    assert learning.main(["--report-only", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "learning.json").read_text())
    best = report["against_best_rule"]
    assert best["best_rule"] == "guard-decides" and report["seeds"] == [0, 1, 2]
    for p in best["per_seed"]:  # bench/learning.py's paired difference is compare's, run by run
        summary = json.loads((tmp_path / f"lane-s{p['seed']}-20261222-120000" / "summary.json").read_text())
        rows = {r["policy"]: EvalResult(**{**r, "returns": tuple(r["returns"])}) for r in summary["eval"]}
        assert (p["difference"], p["stderr"], p["verdict"]) == compare(rows["dqn (greedy)"], rows["guard-decides"])
    assert [p["verdict"] for p in best["per_seed"]] == ["beats", "ties", "below"] and best["beats"] == 1
    rows = {r["policy"]: r for r in report["policies"]}
    assert rows["planner"]["share"] == pytest.approx(1.0) and rows["always-stay"]["share"] == pytest.approx(0.0)
    assert 0.0 < rows["dqn (greedy)"]["share"] < 1.0 and rows["dqn (greedy)"]["runs"] == 3
    assert rows["expert"]["ci"] is None and rows["expert"]["runs"] == 1  # a reference: once, no interval
    page = (tmp_path / "learning.md").read_text()
    assert "| share |" in page and "1 of 3 seeds beat guard-decides" in page


def test_other_train_arguments_or_name_are_refused_and_nothing_finished_is_no_report(tmp_path, monkeypatch, capsys):
    learning = _bench(monkeypatch)
    _runs_by_hand(tmp_path, ["--steps", "100"])
    for argv in (["--out", str(tmp_path), "--", "--steps", "200"], ["--out", str(tmp_path), "--name", "other", "--", "--steps", "100"],
                 ["--out", str(tmp_path)], ["--seeds", "0-2", "--", "--seed", "3"], ["--seeds", "2-x"]):
        with pytest.raises(SystemExit) as exc:
            learning.main(argv)
        assert exc.value.code == 2, argv
    err = capsys.readouterr().err
    assert "train arguments after --" in err and "--name other" in err and "--seed 3" not in err
    assert learning.parse_seeds("0-2,5") == [0, 1, 2, 5]
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "learning-state.json").write_text(json.dumps({"name": "x", "train_args": [], "seeds": {}}))
    assert learning.main(["--report-only", "--out", str(empty)]) == 1
