"""The references' episodes are kept seed by seed and read back: the user's cache over those shipped with lanebus
for the default task, which must be current (its key), whole (every reference on every test seed) and true (its
episodes replay to the same returns)."""

import json
import math
import subprocess
import sys

import pytest

from lanebus.actors.evaluation import reference_store
from lanebus.actors.evaluation.evaluate import (
    PLANNER,
    Episode,
    evaluate_run,
    evaluated_references,
    play_episode,
    policy_by_name,
    references_key,
    summarize,
)
from lanebus.common.config import RunConfig
from lanebus.common.config.options import from_dict
from lanebus.common.envs.factory import make_env
from tests.helpers import ROOT

TEST_SEEDS = [RunConfig().eval.seed + k for k in range(RunConfig().eval.episodes)]


def _shipped() -> dict:
    key = references_key(RunConfig())
    path = reference_store.SHIPPED / f"{key}.json"
    if not path.is_file():
        pytest.fail(f"no shipped references for today's code: run python bench/references.py ({key})")
    return reference_store.read(path)


def test_the_default_tasks_references_ship_whole_for_todays_code():
    key = references_key(RunConfig())
    shipped = sorted(p.name for p in reference_store.SHIPPED.glob("*.json"))
    assert shipped == [f"{key}.json"], (
        f"the default task's references in {reference_store.SHIPPED} are stale for today's code ({shipped}, "
        f"today's key {key}): run python bench/references.py and commit what it writes")
    kept = _shipped()
    assert sorted(kept) == sorted(n for n, _ in evaluated_references(RunConfig())) and PLANNER in kept
    assert all(sorted(kept[name]) == TEST_SEEDS for name in kept)
    res = subprocess.run([sys.executable, "bench/references.py", "--check"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "current" in res.stdout, res.stdout + res.stderr


def _replays(names: list[str], index: int) -> None:
    cfg, kept = RunConfig(), _shipped()
    env, seed = make_env(cfg.env), TEST_SEEDS[index]
    for name in names:
        ep = play_episode(env, policy_by_name(name, env, cfg, seed=seed), seed)
        assert math.isclose(ep.ret, kept[name][seed]["ret"], abs_tol=1e-9), (name, ep, kept[name][seed])
        assert Episode(**kept[name][seed]).lane_changes == ep.lane_changes
    env.close()


@pytest.mark.parametrize("index", [0, 57, 99])
def test_the_shipped_references_replay_to_the_same_returns(index):
    """Episode ``index`` of each shipped reference but the planner, played again now, scores what the file says."""
    _replays([n for n, _ in evaluated_references(RunConfig()) if n != PLANNER], index)


def test_the_shipped_planner_replays_to_the_same_return():
    _replays([PLANNER], 57)  # a planner's episode costs about 40 of a rule's: one, in the slow tier


def test_the_users_cache_overlays_the_shipped_episodes_and_a_changed_key_finds_neither(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CACHE_DIR", str(tmp_path / "cache"))
    shipped = tmp_path / "shipped"
    monkeypatch.setattr(reference_store, "SHIPPED", shipped)
    reference_store.save("k1", {"expert": {1: {"ret": 1.0}, 2: {"ret": 2.0}}}, shipped)
    assert reference_store.load("k1") == {"expert": {1: {"ret": 1.0}, 2: {"ret": 2.0}}}
    reference_store.save("k1", {"expert": {2: {"ret": 20.0}, 3: {"ret": 3.0}}, "random": {1: {"ret": 0.0}}})
    assert (tmp_path / "cache" / "references" / "k1.json").is_file()
    assert reference_store.load("k1") == {"expert": {1: {"ret": 1.0}, 2: {"ret": 20.0}, 3: {"ret": 3.0}},
                                          "random": {1: {"ret": 0.0}}}
    reference_store.save("k1", {"random": {5: {"ret": 5.0}}})  # merged into the file, not over it
    assert sorted(reference_store.load("k1")["random"]) == [1, 5]
    assert reference_store.load("k2") == {}
    assert not list((tmp_path / "cache" / "references").glob("*.tmp"))  # written whole, then renamed


def test_an_evaluation_plays_each_reference_seed_once_then_reads_it_back(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CACHE_DIR", str(tmp_path / "cache"))
    cfg = from_dict(RunConfig, {"env": {"id": "CartPole-v1"}, "out": str(tmp_path), "eval": {"episodes": 3}})
    first = evaluate_run(cfg, None, processes=1)
    (kept,) = (tmp_path / "cache" / "references").glob("*.json")
    on_file = reference_store.read(kept)
    assert [r.policy for r in first] == ["random", "always-0", "always-1"] and sorted(on_file) == sorted(
        ["random", "always-0", "always-1"])
    assert sorted(on_file["always-0"]) == [10000, 10001, 10002]
    on_file["always-0"][10001]["ret"] = -1.0  # what is read back is the file, not a replay
    reference_store.save(kept.stem, on_file)
    more = from_dict(RunConfig, {"env": {"id": "CartPole-v1"}, "out": str(tmp_path), "eval": {"episodes": 5}})
    again = evaluate_run(more, None, processes=1)
    assert again[1].returns[1] == -1.0 and list(again[0].returns[:3]) == list(first[0].returns)
    assert sorted(reference_store.read(kept)["always-0"]) == [10000 + k for k in range(5)]  # only 2 were played
    json.loads(kept.read_text())  # still one JSON document


def test_on_the_default_tasks_test_seeds_the_rules_beat_every_constant_policy_and_the_planner_every_rule():
    """Read from the shipped episodes (current for today's code and true, by the tests above): all 100 test
    seeds, the guard on, as by default."""
    kept = _shipped()
    results = {name: summarize(name, [Episode(**by_seed[s]) for s in TEST_SEEDS]) for name, by_seed in kept.items()}
    constants = [r for name, r in results.items() if name.startswith("always-")]
    assert len(constants) == 3 and results["random"].episodes == 100
    for name in ("expert", "farthest-gap", "guard-decides"):
        rule = results[name]
        for constant in constants:
            assert rule.mean_return > constant.mean_return + 1.5, (rule, constant)
            assert rule.mean_speed > constant.mean_speed + 1.5, (rule, constant)
        assert rule.crash_rate == 0.0 and rule.lane_changes >= 1.0, rule
        assert results[PLANNER].mean_return > rule.mean_return and results[PLANNER].crash_rate == 0.0
