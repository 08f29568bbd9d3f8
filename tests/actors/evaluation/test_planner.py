"""The lookahead planner plays copies of the true simulator: it finds the move a scene calls for, leaves the
real episode untouched, and bench/planner_room.py reports the room it finds over the best rule."""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from lanebus.actors.evaluation.planner import LookaheadPlanner
from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import make_env
from tests.helpers import ROOT, middle_lane_scene


def _scene():
    """The ego in the middle lane, a car 20 m ahead of it 12 m/s slower, the left lane empty, a car beside it
    in the right lane."""
    env = make_env(EnvConfig(cars=1), seed=0)
    env.reset(seed=1)
    place = middle_lane_scene(env)
    place(1, 20.0, dv=-12.0)
    place(2, 0.0)
    return env


def test_behind_a_slow_car_the_planner_moves_to_the_free_lane_and_the_real_episode_is_untouched():
    env = _scene()
    u = env.unwrapped
    before = (copy.deepcopy([v.position for v in u.road.vehicles]), u.time, u.steps, u.np_random.bit_generator.state)
    planner = LookaheadPlanner(env, horizon=6)
    values = {a: planner.value(a) for a in planner.actions}
    action, _ = planner.select_action()
    indexes = u.action_type.actions_indexes
    assert action == indexes["LANE_LEFT"] == max(values, key=values.get), values
    assert values[indexes["LANE_LEFT"]] > values[indexes["IDLE"]] + 1.0  # staying means braking behind it
    after = ([v.position for v in u.road.vehicles], u.time, u.steps, u.np_random.bit_generator.state)
    assert all(np.array_equal(a, b) for a, b in zip(before[0], after[0])) and before[1:] == after[1:]
    assert planner.copies == 2 * len(planner.actions)  # one copy per action per call, nothing else


def test_bad_planner_settings_name_themselves():
    env = make_env(EnvConfig(cars=1), seed=0)
    with pytest.raises(ValueError, match="horizon must be at least 0, got -1"):
        LookaheadPlanner(env, horizon=-1)
    with pytest.raises(ValueError, match=r"base='nothing' is not valid; choose one of \['farthest-gap', 'guard-decides'\]"):
        LookaheadPlanner(env, base="nothing")


def test_planner_room_reports_every_policy_and_the_paired_room_over_the_best_rule(tmp_path):
    out = tmp_path / "room.json"
    res = subprocess.run([sys.executable, "bench/planner_room.py", "--seeds", "2", "--horizon", "1", "--processes", "1",
                          "--out", str(out), "--", "--env.duration", "3"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads(out.read_text())
    names = set(data["results"])
    assert {"planner", "expert", "farthest-gap", "guard-decides", "always-stay", "random"} <= names
    assert data["best_rule"] in ("expert", "farthest-gap", "guard-decides")
    assert all(r["episodes"] == 2 and r["mean_length"] == 3 for r in data["results"].values())
    best = data["results"][data["best_rule"]]
    assert data["room"]["difference"] == pytest.approx(data["results"]["planner"]["mean_return"] - best["mean_return"])
    assert "room: planner - " in res.stdout and data["task"] == ["--env.duration", "3"]
