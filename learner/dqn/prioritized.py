"""Prioritized experience replay (Schaul et al. 2016, proportional variant) over lanebus's n-step replay.

Transition i is drawn with probability P(i) = p_i^alpha / sum_k p_k^alpha, where p_i is its last
absolute TD error plus a small epsilon (new transitions get the largest priority seen so far, so
each is replayed at least once soon). The bias this sampling adds is corrected by importance
weights w_i = (N * P(i))^-beta / max_batch w, with beta annealed from ``beta`` to 1 over the
budget. A batch is drawn stratified: one sample from each of B equal slices of the total priority.
What it is for here: the rare transitions with large errors -- a crash, a car that cuts in -- are
replayed in proportion to how wrong the network still is about them, not to how rare they are.

    buf = PrioritizedReplay(50000, (25,), alpha=0.6)
    batch = buf.sample(32, rng, beta=0.4)          # batch.indices, batch.weights
    buf.update_priorities(batch.indices, td_abs)   # after the update
"""

from __future__ import annotations

import dataclasses

import numpy as np

from lanebus.learner.dqn.replay_buffer import Batch, ReplayBuffer

__all__ = ["PrioritySums", "PrioritizedReplay", "PRIORITY_EPS"]

PRIORITY_EPS = 1e-3  # added to |TD error|: a transition the network fits exactly can still be drawn


class PrioritySums:
    """Non-negative values in blocks of ``BLOCK`` with each block's sum kept, so drawing by prefix sum
    (:meth:`find`) is a search over the block sums and then within one block, and an update re-sums only
    the blocks it touched. A batch of 32 over 50k transitions, drawn and given its new priorities, took
    0.16 ms here (uniform sampling 0.03 ms; a binary sum tree in numpy, one vectorized step per level,
    0.3 ms), against about 0.8 ms for the update itself."""

    BLOCK = 128

    def __init__(self, capacity: int):
        self.blocks = -(-capacity // self.BLOCK)
        self.leaves = np.zeros((self.blocks, self.BLOCK), np.float64)
        self.sums = np.zeros(self.blocks, np.float64)

    @property
    def total(self) -> float:
        return float(self.sums.sum())

    def values(self, idx: np.ndarray) -> np.ndarray:
        return self.leaves.reshape(-1)[np.asarray(idx)]

    def update(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Set ``idx`` to ``values`` (a repeated index keeps its last value) and re-sum their blocks."""
        self.leaves.reshape(-1)[np.asarray(idx)] = values
        touched = np.unique(np.asarray(idx) // self.BLOCK)
        self.sums[touched] = self.leaves[touched].sum(axis=1)

    def find(self, prefix: np.ndarray) -> np.ndarray:
        """For each prefix sum u in [0, total), the index i with sum(values < i) <= u < sum(values <= i)."""
        u = np.asarray(prefix, np.float64)
        ends = np.cumsum(self.sums)
        block = np.minimum(np.searchsorted(ends, u, side="right"), self.blocks - 1)
        within = u - (ends[block] - self.sums[block])
        offset = (np.cumsum(self.leaves[block], axis=1) <= within[:, None]).sum(axis=1)
        return block * self.BLOCK + np.minimum(offset, self.BLOCK - 1)


class PrioritizedReplay(ReplayBuffer):
    """:class:`ReplayBuffer` whose :meth:`sample` draws by priority and returns indices and importance weights."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], n_step: int = 1, gamma: float = 1.0,
                 alpha: float = 0.6):
        super().__init__(capacity, obs_shape, n_step, gamma)
        self.alpha = alpha
        self.tree = PrioritySums(capacity)
        self.max_priority = 1.0  # the largest p_i seen (before the exponent alpha)

    def add_rollout(self, observations, actions, rewards, terminated) -> None:
        idx = (self.inserted + np.arange(len(actions))) % self.capacity
        super().add_rollout(observations, actions, rewards, terminated)
        self.tree.update(idx, np.full(len(idx), self.max_priority ** self.alpha))

    def sample(self, batch_size: int, rng: np.random.Generator, beta: float = 0.4) -> Batch:
        n = len(self)
        if n == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        total = self.tree.total
        prefix = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        idx = np.minimum(self.tree.find(np.minimum(prefix, np.nextafter(total, 0))), n - 1)
        probs = self.tree.values(idx) / total
        weights = (n * probs) ** -beta
        weights = (weights / weights.max()).astype(np.float32)
        plain = self._batch(idx)
        return dataclasses.replace(plain, indices=idx, weights=weights)

    def update_priorities(self, idx: np.ndarray, td_abs: np.ndarray) -> None:
        """Each sampled transition's new priority: its absolute TD error after the update's forward pass."""
        p = np.abs(np.asarray(td_abs, np.float64)) + PRIORITY_EPS
        self.max_priority = max(self.max_priority, float(p.max()))
        self.tree.update(idx, p ** self.alpha)
