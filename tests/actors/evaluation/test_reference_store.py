"""The references' results are kept and read back: the user's cache first, then those shipped with lanebus for
the default task, which must be current (its key) and true (its episodes replay to the same returns)."""

import json
import math
import subprocess
import sys

import pytest

from lanebus.actors.evaluation import reference_store
from lanebus.actors.evaluation.evaluate import (
    evaluate_run,
    play_episode,
    policy_by_name,
    reference_specs,
    references_key,
)
from lanebus.common.config import RunConfig
from lanebus.common.config.options import from_dict
from lanebus.common.envs.factory import make_env
from tests.helpers import ROOT


def _default_key() -> tuple[RunConfig, str]:
    return RunConfig(), references_key(RunConfig())


def test_the_default_tasks_references_ship_for_todays_code():
    _, key = _default_key()
    shipped = sorted(p.name for p in reference_store.SHIPPED.glob("*.json"))
    assert f"{key}.json" in shipped, (
        f"the default task's references in {reference_store.SHIPPED} are stale for today's code ({shipped}, "
        f"today's key {key}): run python bench/references.py and commit what it writes")
    res = subprocess.run([sys.executable, "bench/references.py", "--check"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "current" in res.stdout, res.stdout + res.stderr


@pytest.mark.parametrize("index", [0, 57, 99])
def test_the_shipped_references_replay_to_the_same_returns(index):
    """Episode ``index`` of each shipped reference, played again now, scores what the file says."""
    cfg, key = _default_key()
    path = reference_store.SHIPPED / f"{key}.json"
    if not path.is_file():
        pytest.fail(f"no shipped references for today's code: run python bench/references.py ({key})")
    shipped = {r["policy"]: r for r in json.loads(path.read_text())["results"]}
    env = make_env(cfg.env)
    specs = reference_specs(env)
    assert sorted(shipped) == sorted(n for n, _ in specs)
    for name, _ in specs:
        seed = cfg.eval.seed + index
        ep = play_episode(env, policy_by_name(name, env, cfg, seed=seed), seed)
        assert shipped[name]["episodes"] == cfg.eval.episodes
        assert math.isclose(ep.ret, shipped[name]["returns"][index], abs_tol=1e-9), (name, ep, shipped[name])
    env.close()


def test_the_users_cache_comes_before_the_shipped_results_and_a_changed_key_finds_neither(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CACHE_DIR", str(tmp_path / "cache"))
    shipped = tmp_path / "shipped"
    monkeypatch.setattr(reference_store, "SHIPPED", shipped)
    reference_store.save("k1", [{"policy": "from shipped"}], shipped)
    assert reference_store.load("k1") == [{"policy": "from shipped"}]
    reference_store.save("k1", [{"policy": "from the cache"}])
    assert (tmp_path / "cache" / "references" / "k1.json").is_file()
    assert reference_store.load("k1") == [{"policy": "from the cache"}]
    assert reference_store.load("k2") is None
    assert not list((tmp_path / "cache" / "references").glob("*.tmp"))  # written whole, then renamed


def test_an_evaluation_plays_the_references_once_then_reads_them_back(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CACHE_DIR", str(tmp_path / "cache"))
    cfg = from_dict(RunConfig, {"env": {"id": "CartPole-v1"}, "out": str(tmp_path), "eval": {"episodes": 3}})
    first = evaluate_run(cfg, None, processes=1)
    (kept,) = (tmp_path / "cache" / "references").glob("*.json")
    on_file = json.loads(kept.read_text())["results"]
    assert [r["policy"] for r in on_file] == [r.policy for r in first] == ["random", "always-0", "always-1"]
    on_file[1]["mean_return"] = -1.0  # what is read back is the file, not a replay
    reference_store.save(kept.stem, on_file)
    again = evaluate_run(cfg, None, processes=1)
    assert again[1].mean_return == -1.0 and list(again[0].returns) == list(first[0].returns)


def test_on_the_default_tasks_100_seeds_the_expert_and_the_rules_beat_every_constant_policy():
    """Read from the shipped results (current for today's code and true, by the two tests above), so on all
    100 evaluation seeds with the guard on, as by default."""
    cfg, key = _default_key()
    results = {r["policy"]: r for r in reference_store.load(key)}
    constants = [r for name, r in results.items() if name.startswith("always-")]
    assert len(constants) == 3 and results["random"]["episodes"] == 100
    for name in ("expert", "farthest-gap", "guard-decides"):
        rule = results[name]
        for constant in constants:
            assert rule["mean_return"] > constant["mean_return"] + 1.5, (rule, constant)
            assert rule["mean_speed"] > constant["mean_speed"] + 1.5, (rule, constant)
        assert rule["crash_rate"] == 0.0 and rule["lane_changes"] >= 1.0, rule
