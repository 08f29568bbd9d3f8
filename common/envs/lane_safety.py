"""Whether a lane is clear enough to start moving into it: one rule for the expert's gap acceptance
(actors/evaluation/expert.py) and the ego's lane-change guard (env.guard_gap_m, common/envs/lane_switch.py).

For every other car in the target lane (on it or moving into it) and in the lane beyond it (whose
cars may merge into the target lane meanwhile), with ``gap`` the bumper-to-bumper distance along the
target lane and ``closing`` the speed at which that gap shrinks (ego minus a car ahead, a car behind
minus ego):

    clear  =  gap >= min_gap + t_close * max(0, closing)     for every such car

    >>> # lane_change_clear(ego, ("0", "1", 2), step=1, min_gap=10.0, t_close=2.5)
"""

from __future__ import annotations

__all__ = ["lane_change_clear"]


def lane_change_clear(ego, lane_index, step: int, min_gap: float, t_close: float) -> bool:
    """True if no car of ``lane_index`` or of the lane ``step`` beyond it is too near (the module's rule)."""
    lane = ego.road.network.get_lane(lane_index)
    s = lane.local_coordinates(ego.position)[0]
    _from, _to, target = lane_index
    lanes = {lane_index, (_from, _to, target + step)}
    for other in ego.road.vehicles:
        if other is ego or not {other.lane_index, getattr(other, "target_lane_index", None)} & lanes:
            continue
        ahead = lane.local_coordinates(other.position)[0] - s
        if ahead >= 0:
            gap, closing = ahead - other.LENGTH, ego.speed - other.speed
        else:
            gap, closing = -ahead - ego.LENGTH, other.speed - ego.speed
        if gap < min_gap + t_close * max(0.0, closing):
            return False
    return True
