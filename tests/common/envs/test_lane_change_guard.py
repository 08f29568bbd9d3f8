"""env.guard_gap_m: the ego does not start a lane change into a car beside it (the crash every learned
policy's failures on lane switching were, by a look at them), and lets every other change start. It is on
(2 m) by default; 0 turns it off."""

import pytest

from lanebus.common.config import ConfigError, EnvConfig
from lanebus.common.envs.factory import crashed, make_env


def _beside(guard: float, behind: float, sim: str = "fast", beyond: bool = False):
    """The ego in the leftmost lane and one other car, ``behind`` m behind the ego's centre at its speed, in
    the middle lane (or, ``beyond``, in the rightmost lane, moving into the middle one); the ego is told to
    move right. Returns (crashed, guarded, the ego now heads for the middle lane)."""
    env = make_env(EnvConfig(guard_gap_m=guard, sim=sim))
    env.reset(seed=3)
    u = env.unwrapped
    ego, network = u.vehicle, u.road.network
    _f, _t, _lane = ego.lane_index

    def put(car, lane_id: int, s: float):
        lane = network.get_lane((_f, _t, lane_id))
        car.position, car.heading = lane.position(s, 0.0), lane.heading_at(s)
        car.lane_index, car.lane = (_f, _t, lane_id), lane

    s = ego.lane.local_coordinates(ego.position)[0]
    put(ego, 0, s)
    ego.target_lane_index = ego.lane_index
    other = next(v for v in u.road.vehicles if v is not ego)
    u.road.vehicles[:] = [ego, other]
    put(other, 2 if beyond else 1, s - behind)
    other.target_lane_index = (_f, _t, 1)
    other.speed = other.target_speed = ego.speed
    _obs, _r, _term, _trunc, info = env.step(u.action_type.actions_indexes["LANE_RIGHT"])
    return crashed(info), bool(info["guarded"]), u.vehicle.target_lane_index[2] == 1


@pytest.mark.parametrize("sim", ["fast", "stock"])
def test_without_the_guard_the_ego_changes_into_a_car_beside_it_and_crashes(sim):
    assert _beside(0.0, behind=1.0, sim=sim) == (True, False, True)


@pytest.mark.parametrize("sim", ["fast", "stock"])
def test_the_guard_refuses_that_change_and_the_ego_keeps_its_lane(sim):
    assert _beside(2.0, behind=1.0, sim=sim) == (False, True, False)
    assert _beside(2.0, behind=-4.0, sim=sim) == (False, True, False)  # beside it, a little ahead


def test_the_guard_counts_a_car_two_lanes_over_that_moves_into_the_same_lane():
    assert _beside(2.0, behind=1.0, beyond=True)[1:] == (True, False)


def test_the_guard_lets_a_change_with_room_start():
    assert _beside(2.0, behind=40.0) == (False, False, True)
    assert _beside(2.0, behind=-40.0) == (False, False, True)


def test_the_guard_is_on_by_default_and_only_for_the_cruise_controlled_ego():
    assert EnvConfig().guard_gap_m == 2.0
    assert make_env(EnvConfig()).unwrapped.vehicle.guard_gap_m == 2.0
    # highway-env's own ego has no guard, and other envs have no lane changes: the default does not stop them
    stock = make_env(EnvConfig(variant="stock"))
    stock.reset(seed=0)
    assert not hasattr(stock.unwrapped.vehicle, "guard_gap_m")
    assert make_env(EnvConfig(id="CartPole-v1")).action_space.n == 2
    with pytest.raises(ConfigError, match="--env.guard-gap-m -1.0 is out of range: it must be >= 0"):
        EnvConfig(guard_gap_m=-1.0)


def test_the_guard_never_refuses_the_experts_changes():
    from lanebus.actors.evaluation.evaluate import play_episode
    from lanebus.actors.evaluation.expert import LaneSwitchExpert

    plain, guarded = make_env(EnvConfig(guard_gap_m=0.0)), make_env(EnvConfig(guard_gap_m=2.0))
    for seed in (10_000, 10_001, 10_002):
        a = play_episode(plain, LaneSwitchExpert(plain), seed)
        b = play_episode(guarded, LaneSwitchExpert(guarded), seed)
        assert a == b and a.lane_changes >= 1 and guarded.unwrapped.vehicle.guarded == 0
