"""The lane-switching task: its traffic, its reward, its lane-change primitives, and the expert's headroom."""

import numpy as np
import pytest

from lanebus.common.config import ConfigError, EnvConfig
from lanebus.common.envs.factory import make_env, stay_action
from lanebus.common.envs.lane_switch import (
    DEFAULT_TRAFFIC_SPEEDS,
    PRIMITIVES,
    gap_feature,
    lane_switch_reward,
    sample_preferred_speeds,
)


def test_preferred_speeds_follow_the_documented_mixture():
    speeds = sample_preferred_speeds(np.random.default_rng(0), 200_000, DEFAULT_TRAFFIC_SPEEDS)
    slow, middle, fast = (speeds <= 18.0), (speeds >= 20.0) & (speeds <= 24.0), (speeds >= 27.0)
    assert slow.sum() + middle.sum() + fast.sum() == len(speeds)  # nothing falls between the bands
    assert np.allclose([slow.mean(), middle.mean(), fast.mean()], [0.40, 0.40, 0.20], atol=0.005)
    assert speeds.min() >= 14.0 and speeds.max() <= 31.0
    assert abs(speeds[slow].mean() - 16.0) < 0.02 and abs(speeds[fast].mean() - 29.0) < 0.03  # uniform in a band
    # two bands with weights 3:1 -> three quarters in the first
    two = sample_preferred_speeds(np.random.default_rng(1), 100_000, (3.0, 10.0, 11.0, 1.0, 20.0, 21.0))
    assert abs((two < 15).mean() - 0.75) < 0.005


def test_the_cars_on_the_road_drive_at_their_drawn_speeds():
    env = make_env(EnvConfig(), seed=0)
    env.reset(seed=3)
    others = [v for v in env.unwrapped.road.vehicles if v is not env.unwrapped.vehicle]
    assert len(others) == 30
    targets = np.array([v.target_speed for v in others])
    assert (targets < 19).sum() >= 5 and (targets > 26).sum() >= 2  # slow and fast cars share the road
    assert np.allclose([v.speed for v in others], targets)  # they start at their preferred speed


def test_reward_formula_by_hand():
    # r = min(v, v_set)/v_set - crash_penalty*crashed - lane_change_cost*changed
    assert lane_switch_reward(24.0, 30.0, False, False, 5.0, 0.0) == pytest.approx(0.8)
    assert lane_switch_reward(33.0, 30.0, False, False, 5.0, 0.0) == pytest.approx(1.0)  # capped at v_set
    assert lane_switch_reward(15.0, 30.0, True, False, 5.0, 0.0) == pytest.approx(0.5 - 5.0)
    assert lane_switch_reward(27.0, 30.0, False, True, 5.0, 0.1) == pytest.approx(0.9 - 0.1)
    assert lane_switch_reward(-1.0, 30.0, False, False, 5.0, 0.0) == 0.0


def test_env_rewards_are_the_formula_of_its_own_speed_and_lane_changes():
    env = make_env(EnvConfig(lane_change_cost=0.25), seed=0)
    env.reset(seed=5)
    ego = env.unwrapped.vehicle
    for action in (0, 1, 2, 1, 1):
        _, reward, terminated, _, info = env.step(action)
        v = ego.speed * np.cos(ego.heading)
        expected = min(v, 30.0) / 30.0 - 5.0 * info["crashed"] - 0.25 * info["lane_change"]
        assert reward == pytest.approx(expected)
        if terminated:
            break
    assert env.unwrapped.config["duration"] == 40


def _lane_change_seconds(primitive: str) -> float:
    """Seconds from the command until the ego is within 0.5 m of the new lane's centre, on an empty road."""
    env = make_env(EnvConfig(actions="primitives", cars=1, density=0.05), seed=0)
    env.reset(seed=1, options={"config": {"initial_lane_id": 1}})
    u = env.unwrapped
    ego = u.vehicle
    ego.act(primitive)
    lane = u.road.network.get_lane(ego.target_lane_index)
    assert ego.target_lane_index[2] != 1
    dt, t = 1 / u.config["simulation_frequency"], 0.0
    while abs(lane.local_coordinates(ego.position)[1]) > 0.5:
        u.road.act()
        u.road.step(dt)
        t += dt
        assert t < 10, f"{primitive} never reached the new lane"
    return t


def test_the_three_lane_change_primitives_take_clearly_different_times():
    env = make_env(EnvConfig(actions="primitives"), seed=0)
    assert env.action_space.n == 7 and list(env.unwrapped.action_type.actions.values()) == list(PRIMITIVES)
    assert stay_action(env) == 3
    for side in ("LEFT", "RIGHT"):
        aggressive = _lane_change_seconds(f"LANE_{side}_AGGRESSIVE")
        normal = _lane_change_seconds(f"LANE_{side}")
        slow = _lane_change_seconds(f"LANE_{side}_SLOW")
        assert aggressive * 2 <= normal and normal * 2 <= slow, (aggressive, normal, slow)


def test_variants_and_bad_options():
    uniform = make_env(EnvConfig(variant="uniform"), seed=0)
    uniform.reset(seed=0)
    targets = [v.target_speed for v in uniform.unwrapped.road.vehicles if v is not uniform.unwrapped.vehicle]
    assert 20.5 < min(targets) and max(targets) < 24.5  # highway-env's stock traffic
    stock = make_env(EnvConfig(variant="stock"), seed=0)
    assert type(stock.unwrapped.vehicle).__name__ == "MDPVehicle"  # highway-env's own ego, no cruise control
    with pytest.raises(ConfigError, match="traffic_speeds"):
        EnvConfig(traffic_speeds=(0.5, 20.0))
    with pytest.raises(ConfigError, match="primitives"):
        EnvConfig(variant="stock", actions="primitives")


def test_the_lanes_observation_by_hand():
    env = make_env(EnvConfig(observation="lanes", cars=1), seed=0)
    env.reset(seed=1)
    road, ego = env.unwrapped.road, env.unwrapped.vehicle
    ahead = ego.create_from(ego)  # a car 50 m ahead in the ego's lane, 5 m/s slower
    lane = road.network.get_lane(ego.lane_index)
    s, _ = lane.local_coordinates(ego.position)
    ahead.position, ahead.speed = lane.position(s + 50.0, 0.0), ego.speed - 5.0
    road.vehicles = [ego, ahead]
    obs = env.unwrapped.observation_type.observe()
    rows = obs[:15].reshape(3, 5)  # the lane left of the ego, its own, the lane right of it
    lane_id = ego.lane_index[2]
    me = rows[1]
    assert me.tolist() == pytest.approx([1.0, 50 / 150, -5 / 20, 1.0, 0.0], abs=1e-3)
    for offset, row in zip((-1, 1), rows[[0, 2]]):
        exists = 0 <= lane_id + offset < 3
        assert row.tolist() == pytest.approx([float(exists), 1.0, 0.0, 1.0, 0.0])  # no car: a free lane
    assert obs[15] == pytest.approx(ego.speed / 40, abs=1e-3) and abs(obs[16]) < 0.05


def test_the_road_observation_by_hand():
    """Every lane, leftmost first, the ego's marked: a slow car 60 m ahead two lanes over is in view."""
    env = make_env(EnvConfig(observation="road", cars=1), seed=0)
    env.reset(seed=1)
    road, ego = env.unwrapped.road, env.unwrapped.vehicle
    ego_lane = ego.lane_index[2]
    far = 0 if ego_lane == 2 else 2  # a lane the ego is not beside only when it is in an outer lane
    far_index = (*ego.lane_index[:2], far)
    lane = road.network.get_lane(far_index)
    s, _ = lane.local_coordinates(ego.position)
    slow, behind = ego.create_from(ego), ego.create_from(ego)
    slow.position, slow.speed = lane.position(s + 60.0, 0.0), ego.speed - 8.0
    slow.lane_index = far_index
    behind.position, behind.speed = lane.position(s - 30.0, 0.0), ego.speed + 4.0
    behind.lane_index = far_index
    road.vehicles = [ego, slow, behind]
    obs = env.unwrapped.observation_type.observe()
    assert obs.shape == (18,) and env.observation_space.shape == (18,)
    rows = obs[:15].reshape(3, 5)
    assert rows[:, 0].tolist() == [float(i == ego_lane) for i in range(3)]
    assert rows[far].tolist() == pytest.approx([0.0, 60 / 150, -8 / 20, 30 / 150, 4 / 20], abs=1e-3)
    for i in set(range(3)) - {far}:
        assert rows[i, 1:].tolist() == pytest.approx([1.0, 0.0, 1.0, 0.0])  # no car: a free lane
    assert obs[15] == pytest.approx(ego.speed / 40, abs=1e-3) and abs(obs[16]) < 0.05
    assert obs[17] == 0.0  # not changing lanes
    ego.act("LANE_LEFT" if ego_lane > 0 else "LANE_RIGHT")
    assert env.unwrapped.observation_type.observe()[17] == (-1.0 if ego_lane > 0 else 1.0)


def test_kinematics_and_road_together_are_each_observation_side_by_side():
    cfgs = {name: EnvConfig(observation=name) for name in ("kinematics", "road", "kinematics+road")}
    envs = {name: make_env(cfg, seed=0) for name, cfg in cfgs.items()}
    assert envs["kinematics+road"].observation_space.shape == (5 * 5 + 18,)
    obs = {name: env.reset(seed=4)[0] for name, env in envs.items()}
    for action in (0, 1, 2, 2, 1):
        assert np.array_equal(obs["kinematics+road"], np.concatenate([obs["kinematics"].ravel(), obs["road"]]))
        obs = {name: env.step(action)[0] for name, env in envs.items()}


def test_near_gaps_by_hand():
    """--env.near-gap-m M reads a gap g as g/(g+M), rescaled so 150 m still reads 1."""
    assert [gap_feature(g, 150.0) for g in (-3.0, 0.0, 15.0, 150.0, 400.0)] == pytest.approx([0, 0, 0.1, 1, 1])
    assert [gap_feature(g, 150.0, 20.0) for g in (-3.0, 0.0, 2.5, 15.0, 20.0, 150.0, 400.0)] == pytest.approx(
        [0, 0, 2.5 / 22.5 * 170 / 150, 15 / 35 * 170 / 150, 0.5 * 170 / 150, 1, 1])
    env = make_env(EnvConfig(observation="lanes", cars=1, near_gap_m=20.0), seed=0)
    env.reset(seed=1)
    road, ego = env.unwrapped.road, env.unwrapped.vehicle
    ahead = ego.create_from(ego)
    lane = road.network.get_lane(ego.lane_index)
    s, _ = lane.local_coordinates(ego.position)
    ahead.position, ahead.speed = lane.position(s + 4.0, 0.0), ego.speed + 3.0  # a car just ahead
    road.vehicles = [ego, ahead]
    me = env.unwrapped.observation_type.observe()[5:10]
    assert me.tolist() == pytest.approx([1.0, 4 / 24 * 170 / 150, 3 / 20, 1.0, 0.0], abs=1e-3)


def test_near_gaps_change_only_the_gap_entries_of_kinematics_and_road():
    envs = [make_env(EnvConfig(observation="kinematics+road", near_gap_m=m), seed=0) for m in (0.0, 20.0)]
    gaps = [25 + 5 * i + j for i in range(3) for j in (1, 3)]  # each lane's gap ahead and gap behind
    obs = [env.reset(seed=4)[0] for env in envs]
    for action in (0, 1, 2, 2, 1, 0, 0):
        linear, near = obs
        rest = np.ones(linear.shape, bool)
        rest[gaps] = False
        assert np.array_equal(linear[rest], near[rest])
        assert near[gaps] == pytest.approx([gap_feature(g * 150.0, 150.0, 20.0) for g in linear[gaps]], abs=1e-5)
        obs = [env.step(action)[0] for env in envs]
