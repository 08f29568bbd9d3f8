"""A lookahead planner on copies of the true simulator: the ceiling a lane-switching policy is measured against.

At each decision, for every action, a copy of the env (``copy.deepcopy`` of the simulator itself: every car,
the road and the random generator, so the copy's traffic does what the real traffic will do) takes that action
and a base rule (:mod:`lanebus.actors.evaluation.rules`, guard-decides by default) then drives it ``horizon``
more steps; the planner takes the action whose copy earned the most return (an episode's end cuts a copy short,
and a crash costs its penalty there). It knows what no policy can see, the other drivers' future, so where it
does no better than the best rule a task leaves nothing for learning to find. It is slow: every decision plays
``actions x (horizon + 1)`` simulator steps. ``bench/planner_room.py`` measures the room it finds.

    >>> # planner = LookaheadPlanner(env); action, _ = planner.select_action(obs)
"""

from __future__ import annotations

import copy
import math

from lanebus.actors.evaluation.rules import RULES

__all__ = ["LookaheadPlanner"]


class LookaheadPlanner:
    """``select_action(obs) -> (action, 0.0)``: each action, then ``base`` for ``horizon`` steps, on a copy."""

    version = 0

    def __init__(self, env, horizon: int = 12, base: str = "guard-decides"):
        if horizon < 0:
            raise ValueError(f"horizon must be at least 0, got {horizon}")
        if base not in RULES:
            raise ValueError(f"base={base!r} is not valid; choose one of {list(RULES)}")
        self.env, self.horizon, self.base = env.unwrapped, horizon, RULES[base]
        self.actions = list(range(env.action_space.n))
        self.stay = self.env.action_type.actions_indexes["IDLE"]
        self.copies = 0  # simulator copies played, for a reader of its cost

    def value(self, action: int) -> float:
        """The return a copy of the simulator earns with ``action`` now and the base rule after it."""
        sim = copy.deepcopy(self.env)
        self.copies += 1
        rule = self.base(sim)
        total, a = 0.0, action
        for _ in range(self.horizon + 1):
            _, reward, terminated, truncated, _ = sim.step(a)
            total += float(reward)
            if terminated or truncated:
                break
            a = rule.select_action()[0]
        return total

    def select_action(self, obs=None) -> tuple[int, float]:
        if self.env.vehicle.crashed:
            return self.stay, 0.0
        best, best_value = self.stay, -math.inf
        for action in [self.stay] + [a for a in self.actions if a != self.stay]:  # a tie keeps the lane
            v = self.value(action)
            if v > best_value + 1e-9:
                best, best_value = action, v
        return best, 0.0
