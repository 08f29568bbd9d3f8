"""Exploration schedules for epsilon-greedy actors.

    >>> round(apex_epsilon(0, 8), 3), round(apex_epsilon(7, 8), 6)
    (0.4, 0.000655)
    >>> LinearDecay(1.0, 0.1, 10)(5)
    0.55
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["apex_epsilon", "LinearDecay", "Constant", "epsilon_schedule"]


def apex_epsilon(i: int, n: int, epsilon: float = 0.4, alpha: float = 7.0) -> float:
    """Ape-X (Horgan et al. 2018): actor i of n explores with eps^(1 + alpha*i/(n-1))."""
    if n < 2:
        return epsilon
    return epsilon ** (1.0 + alpha * i / (n - 1))


@dataclass(frozen=True)
class LinearDecay:
    start: float
    end: float
    duration: int

    def __call__(self, step: int) -> float:
        if self.duration <= 0 or step >= self.duration:
            return self.end
        frac = min(1.0, step / self.duration)
        return self.start + frac * (self.end - self.start)


@dataclass(frozen=True)
class Constant:
    value: float

    def __call__(self, step: int) -> float:
        return self.value


def epsilon_schedule(actor_id: int, n_actors: int, dqn, actor_steps: int):
    """The actor's epsilon: a linear decay over a fraction of its share of the budget, or Ape-X's fixed spread.

    ``dqn.exploration`` 'auto' decays with fewer than ``dqn.apex_min_actors`` actors: Ape-X's spread is made
    for many (with 2 it is a constant 0.4 on one actor and 0.0007 on the other, and nothing decays).
    """
    mode = dqn.exploration
    if mode == "auto":
        mode = "apex" if n_actors >= dqn.apex_min_actors else "decay"
    if mode == "apex":
        return Constant(apex_epsilon(actor_id, n_actors, dqn.apex_epsilon, dqn.apex_alpha))
    return LinearDecay(dqn.epsilon_start, dqn.epsilon_final, int(dqn.exploration_fraction * actor_steps))
