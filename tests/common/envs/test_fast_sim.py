"""The fast simulator (--env.sim fast) computes highway-env's own episodes, float for float."""

import dataclasses

import numpy as np
import pytest
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle

from lanebus.actors.evaluation.expert import LaneSwitchExpert
from lanebus.common.config import ConfigError, EnvConfig
from lanebus.common.config.options import from_dict
from lanebus.common.envs.factory import make_env, stay_action
from lanebus.common.envs.fast_observation import FastKinematicObservation
from lanebus.common.envs.fast_road import FastRoad, fast_network
from lanebus.common.envs.fast_vehicles import FastIDMVehicle


def _cars(env) -> list[tuple]:
    """Every vehicle's state: class, position, speed, heading, lane, target lane, crashed, last action."""
    return [(type(v).__name__.replace("FastIDM", "IDM"), v.position.tolist(), float(v.speed), float(v.heading),
             tuple(int(i) if k == 2 else i for k, i in enumerate(v.lane_index)),
             tuple(getattr(v, "target_lane_index", ()) or ()), bool(v.crashed),
             {k: float(a) for k, a in v.action.items()}) for v in env.unwrapped.road.vehicles]


def _info(info: dict) -> dict:
    return {k: (dict(v) if isinstance(v, dict) else v.tolist() if isinstance(v, np.ndarray) else v)
            for k, v in info.items() if k != "action"}


def _episode_pair(cfg: EnvConfig, seed: int, random_share: float):
    """Steps a stock and a fast env side by side on one seed, actions a mix of random and the expert's;
    asserts that every step is the same; returns the episode's length and how many lane changes it saw
    (steps at which some car's target lane was not its lane)."""
    stock = make_env(dataclasses.replace(cfg, sim="stock"), seed=seed)
    fast = make_env(dataclasses.replace(cfg, sim="fast"), seed=seed)
    obs_s, _ = stock.reset(seed=seed)
    obs_f, _ = fast.reset(seed=seed)
    assert np.array_equal(obs_s, obs_f) and _cars(stock) == _cars(fast)
    experts = LaneSwitchExpert(stock), LaneSwitchExpert(fast)
    rng = np.random.default_rng(seed)
    changing = 0
    for t in range(1000):
        expert_s, expert_f = experts[0].select_action()[0], experts[1].select_action()[0]
        assert expert_s == expert_f, f"seed {seed} step {t}: the expert reads a different state"
        action = int(rng.integers(stock.action_space.n)) if rng.random() < random_share else expert_s
        step_s, step_f = stock.step(action), fast.step(action)
        where = f"{cfg.variant}/{cfg.actions}/{cfg.observation} seed {seed} step {t}"
        assert np.array_equal(step_s[0], step_f[0]), f"{where}: observations differ"
        assert step_s[1:4] == step_f[1:4], f"{where}: reward/terminated/truncated {step_s[1:4]} != {step_f[1:4]}"
        assert _info(step_s[4]) == _info(step_f[4]), where
        cars = _cars(stock)
        assert cars == _cars(fast), f"{where}: the cars differ"
        changing += sum(c[4] != c[5] for c in cars)
        if step_s[2] or step_s[3]:
            return t + 1, changing
    raise AssertionError("an episode did not end")


@pytest.mark.parametrize("actions", ["lateral", "primitives"])
def test_whole_episodes_equal_stock_highway_env(actions):
    runs = [_episode_pair(EnvConfig(actions=actions), seed, share) for seed, share in ((0, 0.3), (1, 0.6), (2, 0.3))]
    assert sum(length for length, _ in runs) >= 60 and all(changes >= 5 for _, changes in runs), runs


@pytest.mark.parametrize("cfg", [EnvConfig(variant="uniform"), EnvConfig(variant="stock"),
                                 EnvConfig(observation="lanes"), EnvConfig(observation="road"),
                                 EnvConfig(observation="kinematics+road"), EnvConfig(observation="occupancy"),
                                 EnvConfig(base="highway-v0", duration=12), EnvConfig(vehicles=10, cars=50)],
                         ids=["uniform", "stock", "lanes", "road", "kinematics+road", "occupancy", "highway-v0",
                              "K10-50cars"])
def test_the_other_variants_and_observations_equal_stock(cfg):
    length, _ = _episode_pair(cfg, 8, 0.1)
    assert length >= 5


class _CompareAfterEachFrame:
    """Stands in for ``road.step``: steps the frame, then observes the state both ways and compares."""

    def __init__(self, env):
        u = env.unwrapped
        assert type(u.observation_type) is FastKinematicObservation
        self.u, self.frame, self.states = u, u.road.step, 0
        self.stock = KinematicObservation(u, **{k: v for k, v in u.config["observation"].items() if k != "type"})
        u.road.step = self

    def __call__(self, dt):
        self.frame(dt)
        obs, expected = self.u.observation_type.observe(), self.stock.observe()
        assert obs.shape == expected.shape == (self.stock.vehicles_count, 5)
        assert obs.dtype == expected.dtype == np.float32
        assert np.abs(obs - expected).max() == 0.0, (self.u.config["variant"], self.stock.vehicles_count, self.states)
        self.states += 1


@pytest.mark.parametrize("variant", ["mixed", "uniform", "stock"])
def test_the_kinematics_observation_is_the_stock_array(variant):
    """Both observations of the same state after every simulation frame of several episodes: max |fast - stock|
    == 0, a thousand states and more per variant."""
    states = 0
    for vehicles in (5, 10):
        env = make_env(EnvConfig(variant=variant, vehicles=vehicles), seed=0)
        rng = np.random.default_rng(vehicles)
        steps, seed = 0, 100
        while steps < 100:
            env.reset(seed=seed)
            compare = _CompareAfterEachFrame(env)  # the road is new each reset
            done = False
            while not done:
                action = int(rng.integers(env.action_space.n)) if rng.random() < 0.3 else stay_action(env)
                _, _, terminated, truncated, _ = env.step(action)
                steps, done = steps + 1, terminated or truncated
            states, seed = states + compare.states, seed + 1
    assert states >= 1000


def test_neighbour_and_close_car_searches_break_ties_as_stock():
    """Cars at the same longitudinal coordinate, on a lane's margin, and at the perception distance: the same
    cars from both roads, each car built on its own road (so the fast road sees its own lanes)."""
    env = make_env(EnvConfig(cars=1, sim="stock"), seed=0)
    env.reset(seed=0)
    network = env.unwrapped.road.network
    x, y = env.unwrapped.vehicle.position
    layout = [(x, y), (x + 20, y), (x + 20, y), (x - 15, y + 3.0), (x - 15, y + 1.0), (x + 200.0, y), (x - 15, y),
              (x + 7.5, y + 4.0), (x + 7.5, y + 4.0), (x + 199.99999999, y), (x - 40, y - 4.0), (x - 10.0, y + 3.01)]
    roads = Road(network=network), FastRoad(network=fast_network(network))
    for road in roads:
        road.vehicles = [IDMVehicle(road, np.array(p, dtype=float), speed=20.0) for p in layout]

    def numbers(road, found):
        return [None if v is None else road.vehicles.index(v) for v in found]

    stock, fast = roads
    for i in range(len(layout)):
        for lane_index in network.lanes_dict():
            expected = numbers(stock, stock.neighbour_vehicles(stock.vehicles[i], lane_index))
            assert numbers(fast, fast.neighbour_vehicles(fast.vehicles[i], lane_index)) == expected, (i, lane_index)
        for see_behind in (True, False):
            for count in (None, 3):
                expected = numbers(stock, stock.close_objects_to(stock.vehicles[i], 200.0, count, see_behind))
                assert numbers(fast, fast.close_objects_to(fast.vehicles[i], 200.0, count, see_behind)) == expected
    assert numbers(stock, stock.neighbour_vehicles(stock.vehicles[0])) == [2, 3]  # the last of a tie in front,
    #                                                                               the first behind (on the margin)
    assert 9 in numbers(stock, stock.close_objects_to(stock.vehicles[0], 200.0))  # just inside the distance
    assert 5 not in numbers(stock, stock.close_objects_to(stock.vehicles[0], 200.0))  # exactly at it: out


def _frames(sim: str) -> list[np.ndarray]:
    env = make_env(EnvConfig(sim=sim), seed=0, render_mode="rgb_array")
    env.reset(seed=4)
    frames = [env.render()]
    for action in (0, 1, 2):
        env.step(action)
        frames.append(env.render())
    env.close()
    return frames


def test_the_renderer_draws_the_same_frames():
    assert all(np.array_equal(a, b) and a.std() > 0 for a, b in zip(_frames("stock"), _frames("fast"), strict=True))


def test_fast_is_the_default_and_stock_is_highway_envs_own_code():
    fast = make_env(EnvConfig(), seed=0).unwrapped
    assert type(fast.road) is FastRoad and type(fast.observation_type) is FastKinematicObservation
    assert all(type(v) is FastIDMVehicle for v in fast.road.vehicles[1:])
    stock = make_env(EnvConfig(sim="stock"), seed=0).unwrapped
    assert type(stock.road) is Road and type(stock.observation_type) is KinematicObservation
    assert all(type(v) is IDMVehicle for v in stock.road.vehicles[1:])
    with pytest.raises(ConfigError, match=r"sim='quick' is not valid; choose one of \['fast', 'stock'\]"):
        from_dict(EnvConfig, {"sim": "quick"})
    with pytest.raises(ValueError, match=r"sim='quick' is not valid; choose one of \['fast', 'stock'\]"):
        make_env(EnvConfig(sim="quick"))
