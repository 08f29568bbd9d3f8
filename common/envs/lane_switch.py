"""The lane-switching env: a 3-lane highway whose traffic moves at different speeds.

As in the seed, a smart cruise control does the longitudinal part: the ego car
holds its comfortable set speed and, like every other car, slows behind a
slower car (the Intelligent Driver Model) instead of running into it. The
policy only decides lanes. Other cars "have different ideas about the optimal
speed to drive at" (the seed): each draws its preferred speed from a mixture
of slow, middle and fast bands, so lanes differ and changing lanes pays.

Reward per decision step (1 s), as docs/task.md writes it:

    r_t = min(v_t, v_set) / v_set  -  crash_penalty * crashed_t  -  lane_change_cost * changed_t

so an episode's return is about its mean speed in units of v_set times its length.

Variants (``variant``): ``mixed`` (the default, above), ``uniform`` (highway-env's
stock traffic, all 21-24 m/s, and its stock reward, with the cruise-controlled
ego: lanebus's task before mixed traffic), ``stock`` (highway-env's own ego
without cruise control, stock traffic and reward, to set figures beside
highway-env's published DQN recipe).

Simulator (``sim``): ``fast`` (the default, common/envs/fast_sim.py) or ``stock``
(highway-env's own code); both compute the same episodes, float for float.

    env = LaneSwitchFastEnv(config=lane_switch_config(EnvConfig(cars=20)))
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from highway_env import utils
from highway_env.envs.common.action import DiscreteMetaAction
from highway_env.envs.common.observation import ObservationType, observation_factory
from highway_env.envs.highway_env import HighwayEnv, HighwayEnvFast
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import MDPVehicle
from highway_env.vehicle.kinematics import Vehicle

from lanebus.common.config import DEFAULT_TRAFFIC_SPEEDS, EnvConfig
from lanebus.common.envs.fast_sim import SIMS, FastSimulation, kinematics_type
from lanebus.common.envs.fast_vehicles import FAST_IDM_VEHICLE
from lanebus.common.envs.lane_safety import lane_change_clear

__all__ = ["CruiseControlVehicle", "KinematicsRoadObservation", "LaneGapsObservation", "LaneSwitchEnv", "gap_feature",
           "LaneSwitchFastEnv", "lane_switch_config", "PRIMITIVES", "StockHighwayEnv", "StockHighwayFastEnv",
           "VARIANTS", "OBSERVATIONS", "DEFAULT_TRAFFIC_SPEEDS", "sample_preferred_speeds", "lane_switch_reward",
           "no_op_mask"]

VARIANTS = ("mixed", "uniform", "stock")
OBSERVATIONS = ("kinematics", "occupancy", "lanes", "road", "kinematics+road")
# Lane-change motion primitives: the lateral time constant of the steering controller [s].
# highway-env's own is 0.6 s; 'aggressive' moves over about twice as fast, 'slow' about half as fast.
PRIMITIVES = {"LANE_LEFT_AGGRESSIVE": ("LANE_LEFT", 0.3), "LANE_LEFT": ("LANE_LEFT", 0.6),
              "LANE_LEFT_SLOW": ("LANE_LEFT", 1.4), "IDLE": ("IDLE", None),
              "LANE_RIGHT_SLOW": ("LANE_RIGHT", 1.4), "LANE_RIGHT": ("LANE_RIGHT", 0.6),
              "LANE_RIGHT_AGGRESSIVE": ("LANE_RIGHT", 0.3)}


def sample_preferred_speeds(rng: np.random.Generator, n: int, bands=DEFAULT_TRAFFIC_SPEEDS) -> np.ndarray:
    """``n`` preferred speeds from a mixture of uniform bands ``(w0, lo0, hi0, w1, lo1, hi1, ...)``."""
    b = np.asarray(bands, dtype=float).reshape(-1, 3)
    weights = b[:, 0] / b[:, 0].sum()
    band = rng.choice(len(b), size=n, p=weights)
    return rng.uniform(b[band, 1], b[band, 2])


def lane_switch_reward(speed: float, set_speed: float, crashed: bool, changed: bool,
                       crash_penalty: float, lane_change_cost: float) -> float:
    """r = min(v, v_set)/v_set - crash_penalty*crashed - lane_change_cost*changed (v below 0 counts as 0)."""
    progress = min(max(speed, 0.0), set_speed) / set_speed
    return progress - crash_penalty * float(crashed) - lane_change_cost * float(changed)


def no_op_mask(vehicle, actions: dict[int, str]) -> np.ndarray:
    """Per action index, 1 if the action does something, 0 for a lane change toward a side with no lane
    (any left in the leftmost lane, any right in the rightmost): there highway-env keeps the target lane,
    so the action is 'stay' under another name. Counted from the lane the ego is heading to, as
    highway-env counts a lane change."""
    _from, _to, lane = vehicle.target_lane_index
    last = len(vehicle.road.network.graph[_from][_to]) - 1
    mask = np.ones(len(actions), dtype=np.uint8)
    for index, name in actions.items():
        side = PRIMITIVES.get(name, (name, None))[0]
        if (side == "LANE_LEFT" and lane == 0) or (side == "LANE_RIGHT" and lane == last):
            mask[index] = 0
    return mask


class CruiseControlVehicle(MDPVehicle):
    """Lanes from the policy; acceleration from a speed tracker capped by IDM car-following."""

    COMFORT_ACC_MAX = IDMVehicle.COMFORT_ACC_MAX
    COMFORT_ACC_MIN = IDMVehicle.COMFORT_ACC_MIN
    DISTANCE_WANTED = IDMVehicle.DISTANCE_WANTED
    TIME_WANTED = IDMVehicle.TIME_WANTED
    DELTA = IDMVehicle.DELTA
    idm_acceleration = IDMVehicle.acceleration
    desired_gap = IDMVehicle.desired_gap
    ACC_MAX_BRAKE = 6.0  # [m/s2] the cruise control's strongest braking
    GUARD_T_CLOSE = 1.0  # [s] the lane-change guard's extra gap per m/s of closing speed

    def __init__(self, *args, set_speed: float | None = None, guard_gap_m: float = 0.0, **kwargs):
        super().__init__(*args, **kwargs)
        self.guard_gap_m = guard_gap_m
        self.guarded = 0  # lane changes the guard refused
        # The set speed defaults to the top target speed (the road's limit); traffic is what slows it.
        self.speed_index = self.target_speeds.size - 1
        self.target_speed = float(set_speed) if set_speed else self.index_to_speed(self.speed_index)
        self.lane_changes = 0

    def act(self, action=None) -> None:
        if action in PRIMITIVES:
            action, tau = PRIMITIVES[action]
            if tau is not None:
                self.KP_LATERAL = 1.0 / tau  # an instance attribute: this car's primitive, until the next one
        if self.guard_gap_m > 0 and action in ("LANE_LEFT", "LANE_RIGHT") and not self.clear_to_change(action):
            action = "IDLE"  # keeps the target lane (a change under way goes on)
            self.guarded += 1
        before = self.target_lane_index
        target = self.target_speed
        super().act(action)  # target lane, steering, and acceleration toward the set speed
        self.target_speed = target  # MDPVehicle snaps it to its discrete speeds; the set speed is continuous
        if self.target_lane_index != before and action in ("LANE_LEFT", "LANE_RIGHT"):
            self.lane_changes += 1
        if self.crashed or not self.action:
            return
        self.action["acceleration"] = self.speed_control(self.target_speed)
        front, _ = self.road.neighbour_vehicles(self, self.lane_index)
        follow = self.idm_acceleration(self, front)
        if self.lane_index != self.target_lane_index:  # mid-change: mind the car ahead in the new lane too
            target_front, _ = self.road.neighbour_vehicles(self, self.target_lane_index)
            follow = min(follow, self.idm_acceleration(self, target_front))
        self.action["acceleration"] = max(min(self.action["acceleration"], follow), -self.ACC_MAX_BRAKE)

    def clear_to_change(self, action: str) -> bool:
        """The guard's test (common/envs/lane_safety.py, min gap ``guard_gap_m``) on the lane ``action`` would
        target, counted from the target lane as highway-env counts it; True where there is no lane."""
        step = -1 if action == "LANE_LEFT" else 1
        _from, _to, lane = self.target_lane_index
        if not 0 <= lane + step < len(self.road.network.graph[_from][_to]):
            return True
        return lane_change_clear(self, (_from, _to, lane + step), step, self.guard_gap_m, self.GUARD_T_CLOSE)


class CruiseLateralAction(DiscreteMetaAction):
    """Lateral meta-actions (or the seed's seven primitives) for a cruise-controlled ego car."""

    def __init__(self, env, primitives: bool = False, set_speed: float | None = None, guard_gap_m: float = 0.0,
                 **kwargs):
        super().__init__(env, **kwargs)
        self.set_speed, self.guard_gap_m = set_speed, guard_gap_m
        if primitives:
            self.actions = dict(enumerate(PRIMITIVES))
            self.actions_indexes = {v: k for k, v in self.actions.items()}

    @property
    def vehicle_class(self):
        return functools.partial(CruiseControlVehicle, target_speeds=self.target_speeds, set_speed=self.set_speed,
                                 guard_gap_m=self.guard_gap_m)


def gap_feature(gap: float, range_m: float, near_m: float = 0.0) -> float:
    """A gap [m] as the 'lanes' and 'road' observations give it, in [0, 1]: g/range_m (``near_m`` 0), or
    g/(g + near_m) * (range_m + near_m)/range_m, with g clipped to [0, range_m] either way."""
    g = min(max(float(gap), 0.0), range_m)
    return g / range_m if near_m <= 0 else g / (g + near_m) * (range_m + near_m) / range_m


class LaneGapsObservation(ObservationType):
    """Per lane, is there one (or, with ``all_lanes``, is the ego in it) and the nearest car ahead and behind in
    it (gap, clipped at ``range_m`` and scaled to [0, 1]; speed relative to the ego, scaled by ``speed_scale``
    and clipped to [-1, 1]; a missing car reads as a full gap at the ego's speed); then the ego's speed / 40 and
    its lateral offset from its lane's centre / lane width. 3 x 5 + 2 = 17 numbers.

    With ``near_m`` > 0 a gap g reads g/(g + near_m), rescaled so that ``range_m`` still reads 1: the gaps a
    lane change is decided on (a car alongside, 0-5 m, against an acceptable 12-20 m) then span a third of
    [0, 1] instead of a tenth (:func:`gap_feature`).

    The lanes are the ego's own and the two beside it ('lanes'), or, with ``all_lanes``, every lane of the road
    from the leftmost ('road'), so a lane two over, which the expert weighs, is in view too. The ego's lane
    and where it is heading (``all_lanes`` only: the target lane's offset, -1, 0 or 1) close the vector then.

    What a gap-accepting driver looks at: K-car kinematics often miss the slow car 100 m ahead.
    """

    def __init__(self, env, range_m: float = 150.0, speed_scale: float = 20.0, all_lanes: bool = False,
                 near_m: float = 0.0, **kwargs):
        super().__init__(env)
        self.range_m, self.speed_scale, self.all_lanes, self.near_m = range_m, speed_scale, all_lanes, near_m

    def space(self) -> spaces.Space:
        return spaces.Box(low=-1.0, high=1.0, shape=(18 if self.all_lanes else 17,), dtype=np.float32)

    def _car(self, ego, lane, car, ahead: bool) -> list[float]:
        if car is None:
            return [1.0, 0.0]
        gap = lane.local_coordinates(car.position)[0] - lane.local_coordinates(ego.position)[0]
        gap = gap if ahead else -gap
        return [gap_feature(gap, self.range_m, self.near_m),
                float(np.clip((car.speed - ego.speed) / self.speed_scale, -1.0, 1.0))]

    def observe(self) -> np.ndarray:
        ego = self.observer_vehicle
        network = ego.road.network
        road_from, road_to, lane_id = ego.lane_index
        n_lanes = len(network.all_side_lanes(ego.lane_index))
        lanes = range(n_lanes) if self.all_lanes else (lane_id - 1, lane_id, lane_id + 1)
        features: list[float] = []
        for lid in lanes:
            if not 0 <= lid < n_lanes:
                features += [0.0, 1.0, 0.0, 1.0, 0.0]
                continue
            index = (road_from, road_to, lid)
            front, rear = ego.road.neighbour_vehicles(ego, index)
            lane = network.get_lane(index)
            flag = float(lid == lane_id) if self.all_lanes else 1.0
            features += [flag] + self._car(ego, lane, front, True) + self._car(ego, lane, rear, False)
        own = network.get_lane(ego.lane_index)
        lateral = own.local_coordinates(ego.position)[1] / own.width_at(own.local_coordinates(ego.position)[0])
        features += [float(np.clip(ego.speed / 40.0, -1.0, 1.0)), float(np.clip(lateral, -1.0, 1.0))]
        if self.all_lanes:
            target = getattr(ego, "target_lane_index", ego.lane_index)[2]
            features.append(float(np.clip(target - lane_id, -1, 1)))
        return np.asarray(features, dtype=np.float32)


class KinematicsRoadObservation(ObservationType):
    """The K-car kinematics (flattened) followed by the 'road' lane gaps: the nearby cars' positions and
    lateral speeds (a car starting to merge shows in its vy) and every lane's nearest cars out to 150 m."""

    def __init__(self, env, kinematics: dict, road: dict, **kwargs):
        super().__init__(env)
        self.kinematics = kinematics_type(env.config)(env, **kinematics)
        self.road = LaneGapsObservation(env, all_lanes=True, **road)
        self.size = int(np.prod(self.kinematics.space().shape)) + self.road.space().shape[0]

    def space(self) -> spaces.Space:
        return spaces.Box(low=-1.0, high=1.0, shape=(self.size,), dtype=np.float32)

    def observe(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.kinematics.observe(), np.float32).ravel(), self.road.observe()])


class _LaneSwitch:
    """What the lanebus variants add to highway-env's highway: action type, traffic, reward, info."""

    def define_spaces(self) -> None:
        obs = dict(self.config["observation"])
        if obs.get("type") == "LaneGaps":
            obs.pop("type")
            self.observation_type = LaneGapsObservation(self, **obs)
        elif obs.get("type") == "KinematicsRoad":
            obs.pop("type")
            self.observation_type = KinematicsRoadObservation(self, **obs)
        else:
            self.observation_type = observation_factory(self, obs)
        self.observation_space = self.observation_type.space()
        options = {k: v for k, v in self.config["action"].items() if k != "type"}
        self.action_type = CruiseLateralAction(self, primitives=self.config["primitives"],
                                               set_speed=self.config["set_speed"],
                                               guard_gap_m=self.config["guard_gap_m"], **options)
        self.action_space = self.action_type.space()

    def _create_vehicles(self) -> None:
        if self.config["variant"] != "mixed":
            return super()._create_vehicles()
        other_type = utils.class_from_path(self.config["other_vehicles_type"])
        ego = Vehicle.create_random(self.road, speed=25.0, lane_id=self.config["initial_lane_id"],
                                    spacing=self.config["ego_spacing"])
        ego = self.action_type.vehicle_class(self.road, ego.position, ego.heading, ego.speed)
        self.controlled_vehicles = [ego]
        self.road.vehicles.append(ego)
        speeds = sample_preferred_speeds(self.np_random, self.config["vehicles_count"],
                                         self.config["traffic_speeds"])
        for speed in speeds:
            # starting at its preferred speed, spaced for it, a car needs no braking to settle
            vehicle = other_type.create_random(self.road, speed=float(speed),
                                               spacing=1 / self.config["vehicles_density"])
            vehicle.target_speed = float(speed)
            vehicle.randomize_behavior()
            if isinstance(self, HighwayEnvFast):
                vehicle.check_collisions = False  # as highway-fast-v0: only the ego's collisions are checked
            self.road.vehicles.append(vehicle)

    def _reset(self) -> None:
        super()._reset()
        self._changes_before = self._guarded_before = 0

    def _simulate(self, action=None) -> None:
        self._changes_before = self.vehicle.lane_changes
        self._guarded_before = self.vehicle.guarded
        super()._simulate(action)

    def _lane_changed(self) -> bool:
        return self.vehicle.lane_changes != self._changes_before

    def _reward(self, action) -> float:
        if self.config["variant"] != "mixed":
            return super()._reward(action)
        forward_speed = float(self.vehicle.speed * np.cos(self.vehicle.heading))
        return lane_switch_reward(forward_speed, self.vehicle.target_speed, self.vehicle.crashed,
                                  self._lane_changed(), self.config["crash_penalty"],
                                  self.config["lane_change_cost"])

    def _info(self, obs, action=None) -> dict:
        info = super()._info(obs, action)
        info["lane_change"] = self._lane_changed()
        info["lane"] = int(self.vehicle.lane_index[2])
        info["guarded"] = self.vehicle.guarded != self._guarded_before  # the guard refused this step's change
        info["action_mask"] = self.action_mask()
        return info

    def action_mask(self) -> np.ndarray:
        """1 for each action that does something now (:func:`no_op_mask`)."""
        return no_op_mask(self.vehicle, self.action_type.actions)


class LaneSwitchEnv(FastSimulation, _LaneSwitch, HighwayEnv):
    """Lane switching on highway-v0 (15 Hz simulation)."""


class LaneSwitchFastEnv(FastSimulation, _LaneSwitch, HighwayEnvFast):
    """Lane switching on highway-fast-v0 (5 Hz simulation; only the ego's collisions are checked): the default."""


class StockHighwayEnv(FastSimulation, HighwayEnv):
    """Variant 'stock': highway-env's highway-v0 as it is (its ego, traffic and reward), on either simulator."""


class StockHighwayFastEnv(FastSimulation, HighwayEnvFast):
    """Variant 'stock' on highway-fast-v0."""


_LANE_GAPS = {"range_m": 150.0, "speed_scale": 20.0}  # the 'lanes' and 'road' observations' gap and speed scales


def _observation(observation: str, vehicles: int, near_gap_m: float = 0.0) -> dict:
    if observation == "kinematics":
        return {
            "type": "Kinematics",
            "vehicles_count": vehicles,  # fixed size: absent cars are zero rows with presence 0
            "features": ["presence", "x", "y", "vx", "vy"],
            # ego row absolute (its lane and speed), others relative; ranges that keep speed gaps visible
            "features_range": {"x": [-100, 100], "y": [-12, 12], "vx": [-40, 40], "vy": [-40, 40]},
            "absolute": False,
            "normalize": True,
            "order": "sorted",
        }
    if observation == "occupancy":
        return {
            "type": "OccupancyGrid",
            "features": ["presence", "on_road", "vx"],
            # 60 m ahead, 30 m behind, one row per lane offset (-8, -4, 0, 4, 8 m)
            "grid_size": [[-30, 60], [-10, 10]],
            "grid_step": [5, 4],
            "features_range": {"vx": [-20, 20], "vy": [-20, 20]},
            "absolute": False,
        }
    if observation == "kinematics+road":
        kinematics = {k: v for k, v in _observation("kinematics", vehicles).items() if k != "type"}
        return {"type": "KinematicsRoad", "kinematics": kinematics, "road": {**_LANE_GAPS, "near_m": near_gap_m}}
    if observation in ("lanes", "road"):
        return {"type": "LaneGaps", **_LANE_GAPS, "near_m": near_gap_m, "all_lanes": observation == "road"}
    raise ValueError(f"observation={observation!r} is not valid; choose one of {list(OBSERVATIONS)}")


def lane_switch_config(env: EnvConfig = EnvConfig()) -> dict:
    """The highway-env config of one lane-switch EnvConfig: 3 lanes, lateral meta-actions (or the
    primitives), K-car kinematics or an occupancy grid. ``uniform`` and ``stock`` keep highway-env's
    traffic and reward."""
    if env.variant not in VARIANTS:
        raise ValueError(f"variant={env.variant!r} is not valid; choose one of {list(VARIANTS)}")
    if env.actions not in ("lateral", "primitives"):
        raise ValueError(f"actions={env.actions!r} is not valid; choose one of ['lateral', 'primitives']")
    if env.sim not in SIMS:
        raise ValueError(f"sim={env.sim!r} is not valid; choose one of {list(SIMS)}")
    mixed = env.variant == "mixed"
    return {
        "lanes_count": 3,
        "observation": _observation(env.observation, env.vehicles, env.near_gap_m),
        "action": {"type": "DiscreteMetaAction", "longitudinal": False, "lateral": True},
        "variant": env.variant,
        "primitives": env.actions == "primitives",
        "traffic_speeds": tuple(env.traffic_speeds),
        "vehicles_density": env.density if mixed else 1.0,
        **({"vehicles_count": env.cars, "duration": env.duration} if mixed else {}),
        "set_speed": env.set_speed if mixed else None,
        "crash_penalty": env.crash_penalty,
        "lane_change_cost": env.lane_change_cost,
        "guard_gap_m": env.guard_gap_m if env.variant != "stock" else 0.0,  # highway-env's own ego has no guard
        "sim": env.sim,  # 'fast': common/envs/fast_sim.py, the same episodes as highway-env's own code ('stock')
        "other_vehicles_type": FAST_IDM_VEHICLE if env.sim == "fast" else "highway_env.vehicle.behavior.IDMVehicle",
    }
