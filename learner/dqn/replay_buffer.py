"""A uniform experience-replay buffer of n-step transitions (x_t, a_t, R_t, x_{t+k}, terminated, gamma^k).

With ``n_step`` n, each stored transition sums k = min(n, steps left in its piece)
discounted rewards, R_t = sum_{i<k} gamma^i r_{t+i}, and bootstraps from x_{t+k}
with discount gamma^k (n = 1: the one-step transitions of the seed's DQN).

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
    discounts: np.ndarray  # gamma^k of each transition's bootstrap term
    indices: np.ndarray | None = None  # prioritized replay: the slots drawn (for their new priorities)
    weights: np.ndarray | None = None  # prioritized replay: importance weights, max 1 (None: all 1)


class ReplayBuffer:
    """A ring of ``capacity`` transitions; the newest overwrite the oldest."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], n_step: int = 1, gamma: float = 1.0):
        if capacity < 1 or n_step < 1:
            raise ValueError(f"replay capacity ({capacity}) and n_step ({n_step}) must be at least 1")
        self.capacity, self.n_step, self.gamma = capacity, n_step, gamma
        self.obs = np.zeros((capacity, *obs_shape), np.float32)
        self.next_obs = np.zeros((capacity, *obs_shape), np.float32)
        self.actions = np.zeros(capacity, np.int64)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, bool)
        self.discounts = np.zeros(capacity, np.float32)
        self.inserted = 0  # transitions ever added

    def __len__(self) -> int:
        return min(self.inserted, self.capacity)

    def add_rollout(self, observations: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
                    terminated: bool) -> None:
        """Add the T transitions of one piece; only the last may be terminal.

        A truncated piece is not terminal: its last x' is still bootstrapped from.
        """
        t = len(actions)
        k = np.arange(t)
        ahead = np.minimum(k + self.n_step, t)  # t + k: where each transition bootstraps
        if self.n_step == 1:
            returns = rewards  # R_t = r_t
        else:
            returns = np.zeros(t, np.float64)
            for i in range(self.n_step):  # R_t = sum_{i<k} gamma^i r_{t+i}
                src = k + i
                ok = src < ahead
                returns[ok] += self.gamma ** i * rewards[src[ok]]
        start = self.inserted % self.capacity
        # the piece's slots: a slice while it does not wrap round the ring (the usual case, and several
        # times faster to write than an index array), else each transition's slot
        idx = slice(start, start + t) if start + t <= self.capacity else (self.inserted + k) % self.capacity
        self.obs[idx] = observations[:-1]
        self.next_obs[idx] = observations[1:] if self.n_step == 1 else observations[ahead]
        self.actions[idx] = actions
        self.rewards[idx] = returns
        self.discounts[idx] = self.gamma ** (ahead - k)
        self.terminated[idx] = bool(terminated) & (ahead == t)
        self.inserted += t

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        if len(self) == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return self._batch(rng.integers(0, len(self), size=batch_size))

    def _batch(self, idx: np.ndarray) -> Batch:
        return Batch(self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminated[idx],
                     self.discounts[idx])
