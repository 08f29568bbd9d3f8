"""Hand-written lane-switching rules: the references a learned policy must beat to have shown anything.

A constant policy is a weak reference; these rules are the strongest ones written so far from what a car's
own sensors see (the gaps and speeds of the cars around it), and both leave the safety of a lane change to
the env's guard (``env.guard_gap_m``, common/envs/lane_safety.py), which refuses a change into a lane
without room:

- ``farthest-gap``: move to the adjacent lane whose car ahead is farthest, when that gap beats the own
  lane's by more than ``hysteresis`` m (no car ahead within ``lookahead`` m counts as ``lookahead``);
- ``guard-decides``: the expert's choice of lane (actors/evaluation/expert.py: the speed each lane would
  let the ego hold) without its own gap-acceptance check.

With the guard off (``--env.guard-gap-m 0``) nothing stops them changing into a car: their crashes then
show what the guard is worth. Neither interrupts a lane change already under way.

    >>> # rule = FarthestGap(env); action, _ = rule.select_action(obs)
"""

from __future__ import annotations

import math

from lanebus.actors.evaluation.expert import LaneSwitchExpert

__all__ = ["FarthestGap", "GuardDecides", "RULES"]


class FarthestGap:
    """The adjacent lane with the farthest car ahead, beyond a hysteresis; ``select_action(obs) -> (a, 0.0)``."""

    version = 0

    def __init__(self, env, hysteresis: float = 5.0, lookahead: float = 200.0):
        self.expert = LaneSwitchExpert(env)  # its actions and its gap geometry
        self.env, self.hysteresis, self.lookahead = env.unwrapped, hysteresis, lookahead

    def gap_ahead(self, ego, lane_index) -> float:
        _, gap_front, _, _ = self.expert.gaps(ego, lane_index)
        return min(gap_front, self.lookahead) if not math.isinf(gap_front) else self.lookahead

    def select_action(self, obs=None) -> tuple[int, float]:
        ego, e = self.env.vehicle, self.expert
        if ego.crashed or ego.lane_index != ego.target_lane_index:
            return e.stay, 0.0
        _from, _to, lane_id = ego.lane_index
        lanes = len(ego.road.network.graph[_from][_to])
        best, best_gap = e.stay, self.gap_ahead(ego, ego.lane_index) + self.hysteresis
        for action, side in ((e.left, lane_id - 1), (e.right, lane_id + 1)):
            if 0 <= side < lanes:
                gap = self.gap_ahead(ego, (_from, _to, side))
                if gap > best_gap:
                    best, best_gap = action, gap
        return best, 0.0


class GuardDecides(LaneSwitchExpert):
    """The expert's lane choice with every gap taken as safe: the env's guard decides."""

    def safe(self, ego, lane_index) -> bool:
        return True


RULES = {"farthest-gap": FarthestGap, "guard-decides": GuardDecides}  # reference name -> rule
