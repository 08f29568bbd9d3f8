import gymnasium as gym
import numpy as np
import pytest

from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import LANE_SWITCH_ID, env_spec, make_env, stay_action


def test_lane_switch_is_a_registered_gymnasium_id_with_lateral_actions():
    env = gym.make(LANE_SWITCH_ID)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5, 5) and env.action_space.n == 3
    assert env.unwrapped.config["lanes_count"] == 3
    assert env.unwrapped.action_type.actions_indexes == {"LANE_LEFT": 0, "IDLE": 1, "LANE_RIGHT": 2}
    assert env.unwrapped.vehicle.target_speed == 30.0  # the cruise control's set speed
    assert stay_action(env) == 1


def test_the_cruise_control_follows_traffic_instead_of_crashing():
    env = make_env(EnvConfig(), seed=0)
    stay = stay_action(env)
    speeds, crashes = [], 0
    for seed in range(2):
        env.reset(seed=seed)
        done = False
        while not done:
            _, reward, terminated, truncated, info = env.step(stay)
            speeds.append(info["speed"])
            crashes += bool(info["crashed"])
            done = terminated or truncated
    assert crashes == 0
    assert max(speeds) <= 30.5 and min(speeds) < 24.0  # slowed behind slower cars, never past the set speed


def test_k_closest_cars_and_occupancy_grid_options():
    env = make_env(EnvConfig(vehicles=10), seed=0)
    obs, _ = env.reset(seed=0)
    assert env_spec(env) == ((10, 5), 3) and set(np.unique(obs[:, 0])) <= {0.0, 1.0}  # presence flags
    grid = make_env(EnvConfig(observation="occupancy"), seed=0)
    assert env_spec(grid)[0] == (3, 18, 5)  # presence, on_road, vx; 90 m x 5 lane offsets


def test_unknown_env_id_is_a_clear_error():
    with pytest.raises(ValueError, match="'CartPol-v1' is not registered"):
        make_env(EnvConfig(id="CartPol-v1"))
