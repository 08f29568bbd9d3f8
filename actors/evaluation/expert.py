"""A rule-based lane-switching expert: gap acceptance over the ego's own cruise control.

At each decision it scores the current lane and each adjacent lane by the speed
the cruise control could hold there, and moves to the best adjacent lane when
that gains at least ``gain`` m/s and both gaps are safe (a lane two over counts
through the lane between, less ``gain``); otherwise it stays.
It reads the simulator's state directly (privileged, as a reference should):

    lane speed  = v_set                                   if no car within ``lookahead`` m ahead
                = min(v_set, v_front + (gap - s0) / T_h)   otherwise   (a gap buys speed for a while)
    safe        = gap_front >= s0 + t_close * max(0, v_ego - v_front)
              and gap_rear  >= s0 + t_close * max(0, v_rear - v_ego)
                  for every car in the target lane, moving into it, or in the lane beyond it

It never interrupts a lane change already under way.

    >>> # expert = LaneSwitchExpert(env); action, _ = expert.select_action(obs)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lanebus.common.envs.lane_safety import lane_change_clear

__all__ = ["ExpertRules", "LaneSwitchExpert"]


@dataclass(frozen=True)
class ExpertRules:
    lookahead: float = 120.0  # [m] a car farther ahead than this does not slow a lane
    s0: float = 10.0  # [m] the smallest gap, bumper to bumper, the expert accepts
    t_close: float = 2.5  # [s] extra gap per m/s of closing speed
    horizon: float = 8.0  # [s] T_h: how long a free gap lets the ego go faster than the car ahead
    gain: float = 0.5  # [m/s] the smallest speed gain worth a lane change
    two_over: bool = True  # move toward a faster lane two over, through a safe lane between


class LaneSwitchExpert:
    """The reference policy of lane switching; ``select_action(obs) -> (action, 0.0)``."""

    version = 0

    def __init__(self, env, rules: ExpertRules = ExpertRules()):
        self.env, self.rules = env.unwrapped, rules
        indexes = self.env.action_type.actions_indexes
        self.stay, self.left, self.right = indexes["IDLE"], indexes["LANE_LEFT"], indexes["LANE_RIGHT"]

    def gaps(self, ego, lane_index):
        """(car ahead, gap to it, car behind, gap to it) in ``lane_index`` at the ego's position [m]; inf: none."""
        front, rear = ego.road.neighbour_vehicles(ego, lane_index)
        lane = ego.road.network.get_lane(lane_index)
        s = lane.local_coordinates(ego.position)[0]
        gap_front = math.inf if front is None else lane.local_coordinates(front.position)[0] - s - front.LENGTH
        gap_rear = math.inf if rear is None else s - lane.local_coordinates(rear.position)[0] - ego.LENGTH
        return front, gap_front, rear, gap_rear

    def lane_speed(self, ego, lane_index) -> float:
        r, v_set = self.rules, ego.target_speed
        front, gap_front, _, _ = self.gaps(ego, lane_index)
        if front is None or gap_front > r.lookahead:
            return v_set
        return min(v_set, front.speed + max(0.0, gap_front - r.s0) / r.horizon)

    def safe(self, ego, lane_index) -> bool:
        """Both gaps hold for every car in the lane, moving into it, or in the lane beyond (it may merge too)."""
        return lane_change_clear(ego, lane_index, lane_index[2] - ego.lane_index[2], self.rules.s0, self.rules.t_close)

    def select_action(self, obs=None) -> tuple[int, float]:
        ego = self.env.vehicle
        if ego.crashed or ego.lane_index != ego.target_lane_index:
            return self.stay, 0.0
        here = self.lane_speed(ego, ego.lane_index)
        best, best_speed = self.stay, here + self.rules.gain
        _from, _to, lane_id = ego.lane_index
        lanes = len(ego.road.network.graph[_from][_to])
        for action, step in ((self.left, -1), (self.right, 1)):
            side = lane_id + step
            if not 0 <= side < lanes or not self.safe(ego, (_from, _to, side)):
                continue
            speed = self.lane_speed(ego, (_from, _to, side))
            beyond = lane_id + 2 * step  # a lane two over is reached through this one
            if self.rules.two_over and 0 <= beyond < lanes:
                speed = max(speed, self.lane_speed(ego, (_from, _to, beyond)) - self.rules.gain)
            if speed >= best_speed:
                best, best_speed = action, speed
        return best, 0.0
