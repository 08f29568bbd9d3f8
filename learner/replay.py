"""A uniform experience-replay buffer of (x, a, r, x', terminated) transitions.

    >>> buf = ReplayBuffer(3, (2,))
    >>> buf.add_rollout(np.zeros((5, 2), np.float32), np.arange(4), np.ones(4, np.float32), terminated=True)
    >>> len(buf), buf.terminated.tolist()     # 4 transitions into 3 slots: the oldest is overwritten
    (3, [True, False, False])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ReplayBuffer", "Batch"]


@dataclass(frozen=True)
class Batch:
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray


class ReplayBuffer:
    """A ring of ``capacity`` transitions; the newest overwrite the oldest."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...]):
        if capacity < 1:
            raise ValueError(f"replay capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self.obs = np.zeros((capacity, *obs_shape), np.float32)
        self.next_obs = np.zeros((capacity, *obs_shape), np.float32)
        self.actions = np.zeros(capacity, np.int64)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, bool)
        self.inserted = 0  # transitions ever added

    def __len__(self) -> int:
        return min(self.inserted, self.capacity)

    def add_rollout(self, observations: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
                    terminated: bool) -> None:
        """Add the T transitions of one piece; only the last may be terminal.

        A truncated piece is not terminal: its last x' is still bootstrapped from.
        """
        t = len(actions)
        idx = (self.inserted + np.arange(t)) % self.capacity
        self.obs[idx] = observations[:-1]
        self.next_obs[idx] = observations[1:]
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.terminated[idx] = False
        if terminated:
            self.terminated[idx[-1]] = True
        self.inserted += t

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        if len(self) == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, len(self), size=batch_size)
        return Batch(self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminated[idx])
