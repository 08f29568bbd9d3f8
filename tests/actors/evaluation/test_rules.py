"""The hand-written lane-switching rules do what their names say, on road scenes set up by hand."""

import pytest

from lanebus.actors.evaluation.expert import LaneSwitchExpert
from lanebus.actors.evaluation.rules import FarthestGap, GuardDecides
from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import make_env
from tests.helpers import middle_lane_scene


@pytest.fixture
def scene():
    """The ego in the middle lane, alone, and a function placing cars around it (tests/helpers.py)."""
    env = make_env(EnvConfig(cars=1), seed=0)
    env.reset(seed=1)
    yield env, middle_lane_scene(env)
    env.close()


def test_farthest_gap_moves_to_the_adjacent_lane_whose_car_ahead_is_farthest(scene):
    env, place = scene
    rule = FarthestGap(env)
    place(1, 30.0)
    place(0, 80.0)
    place(2, 60.0)
    assert rule.select_action()[0] == rule.expert.left
    env.unwrapped.road.vehicles.pop(2)  # the left lane's car goes, and another comes 40 m ahead there
    place(0, 40.0)
    assert rule.select_action()[0] == rule.expert.right  # the right lane's 60 m is now the farthest
    env.unwrapped.road.vehicles.pop(1)  # nothing ahead in the ego's own lane: it stays
    assert rule.select_action()[0] == rule.expert.stay


def test_farthest_gap_keeps_its_lane_within_the_hysteresis(scene):
    env, place = scene
    rule = FarthestGap(env)
    place(1, 30.0)
    place(0, 33.0)
    place(2, 34.0)
    assert rule.select_action()[0] == rule.expert.stay  # 3-4 m more is not worth a change (hysteresis 5 m)
    env.unwrapped.road.vehicles[-1].position = env.unwrapped.road.vehicles[-1].position + [20.0, 0.0]
    assert rule.select_action()[0] == rule.expert.right


def test_guard_decides_takes_the_experts_lane_where_the_expert_finds_no_gap(scene):
    env, place = scene
    expert, rule = LaneSwitchExpert(env), GuardDecides(env)
    place(1, 25.0, dv=-10.0)  # a slow car just ahead: the left lane is worth more
    place(0, 3.0)  # a car beside the ego in the left lane: the expert's gap check says no
    place(2, 25.0, dv=-10.0)
    assert expert.select_action()[0] == expert.stay
    assert rule.select_action()[0] == rule.left  # it leaves that to the env's guard
