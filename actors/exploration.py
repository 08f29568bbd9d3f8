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


def epsilon_schedule(actor_id: int, n_actors: int, dqn, total_steps: int):
    """A single actor decays epsilon over a fraction of the budget; several use Ape-X's spread."""
    if n_actors == 1:
        return LinearDecay(dqn.epsilon_start, dqn.epsilon_final, int(dqn.exploration_fraction * total_steps))
    return Constant(apex_epsilon(actor_id, n_actors, dqn.apex_epsilon, dqn.apex_alpha))
