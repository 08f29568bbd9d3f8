"""highway-env's IDM/MOBIL car with the same decisions and the same floats, in cheaper Python.

What changes is only how each number is reached, never which IEEE operations make it:
``np.clip`` of a scalar (a few microseconds each, six or more per car per frame) becomes
comparisons, which pick the same value; the car's heading vector is computed once per
heading instead of three times per IDM call; the lane lookups go through the road's
cheaper lanes (common/envs/fast_road.py). ``np.power``, ``np.arcsin``, ``np.cos`` and the other
transcendental calls stay numpy calls: numpy's own SIMD versions need not round as libm does.

    >>> config["other_vehicles_type"] = FAST_IDM_VEHICLE   # a highway-env config
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

__all__ = ["FAST_IDM_VEHICLE", "FastIDMVehicle"]

FAST_IDM_VEHICLE = "lanebus.common.envs.fast_vehicles.FastIDMVehicle"
_QUARTER_PI = np.pi / 4


def _clip(x, low, high):
    """np.clip of one (non-NaN) number: max(x, low) then min(., high), as numpy does; the same value."""
    return min(max(x, low), high)


class FastIDMVehicle(IDMVehicle):
    """IDMVehicle, same behaviour, same trajectories."""

    _direction_heading = None

    @property
    def direction(self) -> np.ndarray:
        """[cos h, sin h], kept while the heading object is the same (it is rebound, never mutated); read-only."""
        heading = self.heading
        if heading is not self._direction_heading:
            direction = np.array([np.cos(heading), np.sin(heading)])
            direction.flags.writeable = False
            self._direction, self._direction_heading = direction, heading
        return self._direction

    def act(self, action=None):
        if self.crashed:
            return
        action = {}
        self.follow_road()
        if self.enable_lane_change:
            self.change_lane_policy()
        action["steering"] = _clip(self.steering_control(self.target_lane_index),
                                   -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE)
        front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.lane_index)
        acceleration = self.acceleration(ego_vehicle=self, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle)
        if self.lane_index != self.target_lane_index:  # changing lane: mind both lanes
            front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.target_lane_index)
            acceleration = min(acceleration, self.acceleration(ego_vehicle=self, front_vehicle=front_vehicle,
                                                               rear_vehicle=rear_vehicle))
        action["acceleration"] = _clip(acceleration, -self.ACC_MAX, self.ACC_MAX)
        Vehicle.act(self, action)

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        if not ego_vehicle or not isinstance(ego_vehicle, Vehicle):
            return 0
        ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
        lane = ego_vehicle.lane
        if lane and lane.speed_limit is not None:
            ego_target_speed = _clip(ego_target_speed, 0, lane.speed_limit)
        acceleration = self.COMFORT_ACC_MAX * (
            1 - np.power(max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)), self.DELTA))
        if front_vehicle:
            d = ego_vehicle.lane_distance_to(front_vehicle)
            acceleration -= self.COMFORT_ACC_MAX * np.power(
                self.desired_gap(ego_vehicle, front_vehicle) / utils.not_zero(d), 2)
        return acceleration

    def steering_control(self, target_lane_index) -> float:
        target_lane = self.road.network.get_lane(target_lane_index)
        lane_coords = target_lane.local_coordinates(self.position)
        lane_next_coords = lane_coords[0] + self.speed * self.TAU_PURSUIT
        lane_future_heading = target_lane.heading_at(lane_next_coords)
        lateral_speed_command = -self.KP_LATERAL * lane_coords[1]
        heading_command = np.arcsin(_clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
        heading_ref = lane_future_heading + _clip(heading_command, -_QUARTER_PI, _QUARTER_PI)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(_clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        return float(_clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
