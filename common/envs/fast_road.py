"""highway-env's road, network and straight lanes with cheaper arithmetic and the same numbers.

Two things cost most of a highway step: every car's IDM/MOBIL looks for its neighbours by
converting every other car's position into lane coordinates (``np.dot`` of 2-vectors, a
Python loop over all cars, several times per car per frame), and every car finds its
lane by the same conversion. Here:

- ``FastStraightLane``: on a lane along +x (direction exactly (1, 0), as all lanes of
  highway-env's straight road), ``np.dot(delta, (1, 0)) == delta[0]`` and
  ``np.dot(delta, (-0, 1)) == delta[1]`` exactly (the products by 1 and 0 are exact, so
  no rounding or summation order can change them): local coordinates are two subtractions.
- ``FastRoad.neighbour_vehicles``: while the road's cars act (their positions do not move
  then) each lane's cars are sorted once by longitudinal coordinate; a query is a bisection.
  Ties are broken as the stock loop breaks them (the front car: the last in road order, the
  rear car: the first).
- ``FastRoad.close_objects_to``: the distances and lane distances of all cars at once.

Anything else (curved lanes, connected-lane search, obstacles) goes to the stock code.

    >>> road = FastRoad.from_road(road)   # a stock Road's network, cars and settings
"""

from __future__ import annotations

from bisect import bisect_left

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.objects import Landmark, RoadObject

__all__ = ["FastRoad", "FastRoadNetwork", "FastStraightLane", "fast_network"]


class FastStraightLane(StraightLane):
    """A straight lane; along +x its local coordinates are plain subtractions (the stock values)."""

    @classmethod
    def from_lane(cls, lane: StraightLane) -> FastStraightLane:
        return cls(lane.start, lane.end, lane.width, lane.line_types, lane.forbidden, lane.speed_limit, lane.priority)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        d, lat = self.direction, self.direction_lateral
        self.along_x = bool(d[0] == 1.0 and d[1] == 0.0 and lat[0] == 0.0 and lat[1] == 1.0)
        self._start_x, self._start_y = float(self.start[0]), float(self.start[1])

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        if not self.along_x:
            return super().local_coordinates(position)
        return float(position[0] - self._start_x), float(position[1] - self._start_y)

    def on_lane(self, position, longitudinal=None, lateral=None, margin=0) -> bool:
        if longitudinal is None or lateral is None:
            longitudinal, lateral = self.local_coordinates(position)
        return (abs(lateral) <= self.width_at(longitudinal) / 2 + margin
                and -self.VEHICLE_LENGTH <= longitudinal < self.length + self.VEHICLE_LENGTH)

    def distance_with_heading(self, position, heading, heading_weight: float = 1.0):
        if heading is None:
            return self.distance(position)
        s, r = self.local_coordinates(position)
        angle = abs(self.local_angle(heading, s))
        return abs(r) + max(s - self.length, 0) + max(0 - s, 0) + heading_weight * angle


class FastRoadNetwork(RoadNetwork):
    """The closest lane without building two lists and calling ``np.argmin`` (the first minimum, as argmin)."""

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        best, best_distance = None, None
        for _from, to_dict in self.graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    distance = lane.distance_with_heading(position, heading)
                    if best_distance is None or distance < best_distance:
                        best, best_distance = (_from, _to, _id), distance
        return best


def fast_network(network: RoadNetwork) -> FastRoadNetwork:
    """The same graph, its straight lanes rebuilt as ``FastStraightLane`` from the same parameters."""
    fast = FastRoadNetwork()
    for _from, to_dict in network.graph.items():
        for _to, lanes in to_dict.items():
            for lane in lanes:
                fast.add_lane(_from, _to, FastStraightLane.from_lane(lane) if type(lane) is StraightLane else lane)
    return fast


def _fast_lane(lane) -> bool:
    return isinstance(lane, FastStraightLane) and lane.along_x


class FastRoad(Road):
    """A Road whose neighbour and close-car searches are sorted or vectorised; same results as the stock one."""

    @classmethod
    def from_road(cls, road: Road) -> FastRoad:
        return cls(network=fast_network(road.network), vehicles=road.vehicles, road_objects=road.objects,
                   np_random=road.np_random, record_history=road.record_history,
                   neighbour_vehicles_connected_lanes=road.neighbour_vehicles_connected_lanes)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._acting = None  # while the cars act: {lane: (sorted s, cars in that order)} and their positions

    def act(self) -> None:
        self._acting = {}  # positions hold still until step(), so one sort per lane serves every car
        try:
            super().act()
        finally:
            self._acting = None

    def step(self, dt: float) -> None:
        """As Road.step, without the calls that return at once (neither car checks its collisions)."""
        vehicles = self.vehicles
        for vehicle in vehicles:
            vehicle.step(dt)
        checks = [v.check_collisions for v in vehicles]
        for i, vehicle in enumerate(vehicles):
            stock = type(vehicle).handle_collisions is RoadObject.handle_collisions
            for j in range(i + 1, len(vehicles)):
                if checks[i] or checks[j] or not stock:
                    vehicle.handle_collisions(vehicles[j], dt)
            for other in self.objects:
                vehicle.handle_collisions(other, dt)

    def _positions(self) -> tuple[np.ndarray, np.ndarray]:
        """The cars' positions (N, 2) and which of them are not landmarks."""
        cache = self._acting
        if cache is not None and "positions" in cache:
            return cache["positions"]
        vehicles = self.vehicles
        positions = np.array([v.position for v in vehicles], dtype=float).reshape(len(vehicles), 2)
        real = np.array([not isinstance(v, Landmark) for v in vehicles], dtype=bool)
        if cache is not None:
            cache["positions"] = positions, real
        return positions, real

    def _sorted_lane(self, lane: FastStraightLane) -> tuple[list[float], list]:
        """The cars on ``lane`` (its on_lane with margin 1, as the stock search) by (s, -road order)."""
        cache = self._acting
        if cache is not None and lane in cache:
            return cache[lane]
        positions, real = self._positions()
        s = positions[:, 0] - lane._start_x
        lateral = positions[:, 1] - lane._start_y
        on = real & (np.abs(lateral) <= lane.width_at(0.0) / 2 + 1) & (-lane.VEHICLE_LENGTH <= s) \
            & (s < lane.length + lane.VEHICLE_LENGTH)
        index = np.flatnonzero(on)
        order = np.lexsort((-index, s[index]))
        vehicles = self.vehicles
        entry = s[index][order].tolist(), [vehicles[i] for i in index[order]]
        if cache is not None:
            cache[lane] = entry
        return entry

    def neighbour_vehicles(self, vehicle, lane_index=None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if self.objects or self.neighbour_vehicles_connected_lanes or not _fast_lane(lane):
            return super().neighbour_vehicles(vehicle, lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        lane_s, lane_cars = self._sorted_lane(lane)
        p = bisect_left(lane_s, s)  # the first car with s_v >= s: in front (min s_v, the last such in road order)
        front = rear = None
        for i in range(p, len(lane_cars)):
            if lane_cars[i] is not vehicle:
                front = lane_cars[i]
                break
        for i in range(p - 1, -1, -1):  # behind: max s_v < s, the first such in road order
            if lane_cars[i] is not vehicle:
                rear = lane_cars[i]
                break
        return front, rear

    def close_objects_to(self, vehicle, distance, count=None, see_behind=True, sort=True, vehicles_only=False):
        lane = vehicle.lane
        if self.objects or not _fast_lane(lane) or type(vehicle).lane_distance_to is not RoadObject.lane_distance_to:
            return super().close_objects_to(vehicle, distance, count, see_behind, sort, vehicles_only)
        vehicles = self.vehicles
        positions, _ = self._positions()
        delta = positions - vehicle.position
        norm = np.sqrt(delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1])
        near = norm < distance
        # np.linalg.norm may round its last bit otherwise (BLAS dot): where that could flip the test, ask it
        for i in np.flatnonzero(np.abs(norm - distance) <= 1e-9 * abs(distance)):
            near[i] = np.linalg.norm(vehicles[i].position - vehicle.position) < distance
        lane_distance = (positions[:, 0] - lane._start_x) - float(vehicle.position[0] - lane._start_x)
        if not see_behind:
            near &= -2 * vehicle.LENGTH < lane_distance
        index = [i for i in np.flatnonzero(near).tolist() if vehicles[i] is not vehicle]
        if sort:
            index = [index[k] for k in np.argsort(np.abs(lane_distance[index]), kind="stable")]
        if count:
            index = index[:count]
        return [vehicles[i] for i in index]
