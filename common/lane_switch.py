"""The lane-switching env: highway-env's highway with a cruise-controlled ego car.

As in the seed, a smart cruise control does the longitudinal part: the ego car
holds its set speed (30 m/s, the road's limit) and, like every other car here, slows behind a slower car
(the Intelligent Driver Model) instead of running into it. The policy only
decides lanes: left, stay or right. Staying behind a slow car costs speed
reward; a lane change into a gap too small costs a crash.

    env = LaneSwitchFastEnv(config=lane_switch_config())
"""

from __future__ import annotations

import functools

from highway_env.envs.common.action import DiscreteMetaAction
from highway_env.envs.highway_env import HighwayEnv, HighwayEnvFast
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import MDPVehicle

__all__ = ["CruiseControlVehicle", "LaneSwitchEnv", "LaneSwitchFastEnv", "lane_switch_config"]


class CruiseControlVehicle(MDPVehicle):
    """Lanes from the policy; acceleration from a speed tracker capped by IDM car-following."""

    COMFORT_ACC_MAX = IDMVehicle.COMFORT_ACC_MAX
    COMFORT_ACC_MIN = IDMVehicle.COMFORT_ACC_MIN
    DISTANCE_WANTED = IDMVehicle.DISTANCE_WANTED
    TIME_WANTED = IDMVehicle.TIME_WANTED
    DELTA = IDMVehicle.DELTA
    idm_acceleration = IDMVehicle.acceleration
    desired_gap = IDMVehicle.desired_gap

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # The set speed is the top target speed (the road's limit); traffic is what slows it.
        self.speed_index = self.target_speeds.size - 1
        self.target_speed = self.index_to_speed(self.speed_index)

    def act(self, action=None) -> None:
        super().act(action)  # target lane, steering, and acceleration toward the set speed
        if self.crashed or not self.action:
            return
        front, _ = self.road.neighbour_vehicles(self, self.lane_index)
        follow = self.idm_acceleration(self, front)
        if self.lane_index != self.target_lane_index:  # mid-change: mind the car ahead in the new lane too
            target_front, _ = self.road.neighbour_vehicles(self, self.target_lane_index)
            follow = min(follow, self.idm_acceleration(self, target_front))
        self.action["acceleration"] = max(min(self.action["acceleration"], follow), -self.ACC_MAX_BRAKE)

    ACC_MAX_BRAKE = 6.0  # [m/s2] the cruise control's strongest braking


class CruiseLateralAction(DiscreteMetaAction):
    """DiscreteMetaAction whose ego car is cruise-controlled."""

    @property
    def vehicle_class(self):
        return functools.partial(CruiseControlVehicle, target_speeds=self.target_speeds)


class _CruiseControlled:
    def define_spaces(self) -> None:
        super().define_spaces()
        options = {k: v for k, v in self.config["action"].items() if k != "type"}
        self.action_type = CruiseLateralAction(self, **options)
        self.action_space = self.action_type.space()


class LaneSwitchEnv(_CruiseControlled, HighwayEnv):
    """Lane switching on highway-v0 (15 Hz simulation, 50 cars)."""


class LaneSwitchFastEnv(_CruiseControlled, HighwayEnvFast):
    """Lane switching on highway-fast-v0 (5 Hz simulation, 20 cars): the default."""


def lane_switch_config(observation: str = "kinematics", vehicles: int = 5) -> dict:
    """3 lanes, lateral meta-actions, and K-car kinematics or an occupancy grid."""
    if observation == "kinematics":
        obs = {
            "type": "Kinematics",
            "vehicles_count": vehicles,  # fixed size: absent cars are zero rows with presence 0
            "features": ["presence", "x", "y", "vx", "vy"],
            "absolute": False,
            "normalize": True,
            "order": "sorted",
        }
    elif observation == "occupancy":
        obs = {
            "type": "OccupancyGrid",
            "features": ["presence", "vx", "vy"],
            "grid_size": [[-27.5, 27.5], [-27.5, 27.5]],
            "grid_step": [5, 5],
            "absolute": False,
        }
    else:
        raise ValueError(f"observation={observation!r} is not valid; choose one of ['kinematics', 'occupancy']")
    return {
        "lanes_count": 3,
        "observation": obs,
        "action": {"type": "DiscreteMetaAction", "longitudinal": False, "lateral": True},
    }
