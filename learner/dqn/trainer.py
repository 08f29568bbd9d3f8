"""DQN (Mnih et al. 2015): TD targets from a target network theta_old, mini-batch SGD on the TD loss.

The losses are pure functions of tensors; :class:`QNetworks` holds theta, theta_old and
Adam and takes one SGD step; :class:`DQNTrainer` (the learner's Trainer) feeds it from replay.

    target(x, a, x') = r + gamma * max_a' Q(x', a'; theta_old) * (1 - terminated)
    Double DQN:        r + gamma * Q(x', argmax_a' Q(x', a'; theta); theta_old) * (1 - terminated)
    n-step:            r is R_t = sum_{i<k} gamma^i r_{t+i}, x' is x_{t+k}, gamma is gamma^k (per sample)
    prioritized:       batches drawn by |TD error| (learner/dqn/prioritized.py), each loss term times its weight

    >>> td_target(torch.tensor([1.0, 1.0]), torch.tensor([[2.0, 3.0], [5.0, 4.0]]),
    ...           torch.tensor([False, True]), gamma=0.5)
    tensor([2.5000, 1.0000])
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

from lanebus.common.config import DQNConfig
from lanebus.common.networks import q_network
from lanebus.learner.dqn.flat_adam import FlatAdam, flatten_parameters
from lanebus.learner.dqn.prioritized import PrioritizedReplay
from lanebus.learner.dqn.replay_buffer import Batch, ReplayBuffer
from lanebus.learner.dqn.td_grad import TDGradient, layers_of
from lanebus.learner.resume import numpy_rng_state, set_numpy_rng_state

__all__ = ["td_target", "td_target_array", "td_loss", "chosen_td_loss", "cql_penalty", "clip_grad_norm", "QNetworks", "DQNTrainer", "updates_due", "insert_limit"]


def td_target(rewards: torch.Tensor, next_q_target: torch.Tensor, terminated: torch.Tensor,
              gamma: float | torch.Tensor, next_q_online: torch.Tensor | None = None) -> torch.Tensor:
    """r + gamma * Q_old(x', a*) masked at terminal states; a* = argmax of the target net's Q,
    or of ``next_q_online`` (Double DQN). Truncation is not termination: pass terminated only."""
    if next_q_online is None:
        next_value = next_q_target.max(dim=1).values
    else:
        next_value = next_q_target.gather(1, next_q_online.argmax(dim=1, keepdim=True)).squeeze(1)
    return rewards + gamma * next_value * (~terminated).to(rewards.dtype)


def td_target_array(rewards: np.ndarray, next_q_target: np.ndarray, terminated: np.ndarray,
                    gamma: float | np.ndarray, next_q_online: np.ndarray | None = None) -> np.ndarray:
    """:func:`td_target`'s arithmetic, in the same order, on numpy arrays (the hand-written gradient's path).

    >>> td_target_array(np.array([1.0, 1.0]), np.array([[2.0, 3.0], [5.0, 4.0]]), np.array([False, True]), 0.5)
    array([2.5, 1. ])
    """
    if next_q_online is None:
        next_value = next_q_target.max(axis=1)
    else:
        next_value = np.take_along_axis(next_q_target, next_q_online.argmax(axis=1)[:, None], axis=1)[:, 0]
    return rewards + gamma * next_value * ~terminated


def td_loss(q: torch.Tensor, actions: torch.Tensor, target: torch.Tensor, kind: str = "huber",
            weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean TD loss between Q(x, a; theta) and the (detached) target; ``weights``: each sample's term times
    its importance weight (prioritized replay)."""
    return chosen_td_loss(q.gather(1, actions.long().unsqueeze(1)).squeeze(1), target, kind, weights)


def chosen_td_loss(chosen: torch.Tensor, target: torch.Tensor, kind: str = "huber",
                   weights: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`td_loss` from Q(x, a; theta) at the batch's actions."""
    if kind == "huber":
        per = F.smooth_l1_loss(chosen, target.detach(), reduction="none")
    elif kind == "mse":
        per = F.mse_loss(chosen, target.detach(), reduction="none")
    else:
        raise ValueError(f"loss={kind!r} is not valid; choose one of ['huber', 'mse']")
    return (per if weights is None else per * weights).mean()


def cql_penalty(q: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """CQL(H)'s regularizer for discrete actions (Kumar et al. 2020, eq. 4): the mean over the batch of
    logsumexp_a Q(x, a) - Q(x, a_data). Added to the TD loss (times alpha) it pushes down the Q-values of
    actions the data never took, so the greedy policy stays where the data has support.

    >>> round(float(cql_penalty(torch.tensor([[1.0, 2.0]]), torch.tensor([0]))), 4)
    1.3133
    """
    chosen = q.gather(1, actions.long().unsqueeze(1)).squeeze(1)
    return (torch.logsumexp(q, dim=1) - chosen).mean()


@torch.no_grad()
def clip_grad_norm(params: list[torch.Tensor], max_norm: float) -> torch.Tensor:
    """Scale the gradients so their global L2 norm is at most ``max_norm``; returns the norm before.

    torch.nn.utils.clip_grad_norm_'s arithmetic (total = ||(||g_i||)_i||, g *= min(1, max/(total+1e-6)))
    without its per-call grouping of tensors by device, which cost a tenth of an update here.
    """
    grads = [p.grad for p in params if p.grad is not None]
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    torch._foreach_mul_(grads, (max_norm / (total + 1e-6)).clamp(max=1.0))
    return total


class QNetworks:
    """The online and target Q-networks and their optimizer; one SGD step per :meth:`update`."""

    def __init__(self, obs_shape: tuple[int, ...], n_actions: int, cfg: DQNConfig, seed: int = 0,
                 total_updates: int = 0, manual_grad: bool = True, flat: bool = True):
        torch.manual_seed(seed)
        self.cfg = cfg
        self.total_updates = total_updates
        self.q = q_network(obs_shape, n_actions, cfg.hidden, cfg.dueling)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.params = list(self.q.parameters())
        if flat:
            # every parameter a view of one buffer (learner/dqn/flat_adam.py): clipping, Adam and the target refresh
            # are one kernel each, where torch.optim.Adam.step spent 3/4 of its time around its fused kernel
            self.opt = FlatAdam(self.params, lr=cfg.lr)
            self.target_flat = flatten_parameters(list(self.q_target.parameters()))
        else:
            # fused: one kernel for every parameter's Adam step, the same arithmetic as the per-tensor loop
            self.opt = torch.optim.Adam(self.params, lr=cfg.lr, fused=True)
            self.target_flat = None
        # the hand-written backward pass (learner/dqn/td_grad.py) where the network has a shape it knows
        # (both that q_network builds); autograd otherwise, and always for the CQL penalty
        self.td_grad = (TDGradient(self.q, self.q_target, cfg.loss, self.opt.grads if flat else None)
                        if manual_grad and layers_of(self.q) else None)
        self.updates = 0

    def update(self, batch: Batch, cql_alpha: float = 0.0) -> dict[str, float]:
        """One SGD step on the TD loss (plus ``cql_alpha`` times :func:`cql_penalty`, offline)."""
        return self.update_many([batch], cql_alpha)

    def update_many(self, batches: list[Batch], cql_alpha: float = 0.0) -> dict[str, float]:
        """One SGD step per batch, in order, each the step :meth:`update` takes on it; the last step's stats.

        With the hand-written gradient, the target network is the same for every step of a run that no
        refresh falls in, so its forward pass over all their next observations is one matrix product per
        layer (k batches of 32 rows as one of 32k rows: one call instead of k, and a larger product runs
        nearer the BLAS kernel's peak), and the loss and the mean Q-value, which only the last step
        reports, are computed for it alone.
        """
        if self.td_grad is None or cql_alpha != 0:
            stats: dict[str, float] = {}
            for batch in batches:
                stats = self._autograd_update(batch, cql_alpha)
            return stats
        stats, done = {}, 0
        while done < len(batches):
            run = batches[done:done + self.cfg.target_update_interval - self.updates % self.cfg.target_update_interval]
            for k, (batch, target) in enumerate(zip(run, self._targets(run))):
                stats = self._manual_update(batch, target, report=done + k == len(batches) - 1)
            done += len(run)
        return stats

    def _targets(self, run: list[Batch]) -> list[np.ndarray]:
        """Each batch's TD target from one forward pass of the target network over the run's next observations;
        with Double DQN each batch's Q(x', .; theta_old), as the online network picks a' at the batch's own step."""
        def joined(name: str) -> np.ndarray:
            return getattr(run[0], name) if len(run) == 1 else np.concatenate([getattr(b, name) for b in run])
        next_q_target = self.td_grad.target.forward(joined("next_obs"))
        if not self.cfg.double:
            next_q_target = td_target_array(joined("rewards"), next_q_target, joined("terminated"),
                                            joined("discounts"))
        return np.split(next_q_target, np.cumsum([len(b.actions) for b in run[:-1]]))

    def _manual_update(self, batch: Batch, target: np.ndarray, report: bool) -> dict[str, float]:
        """The hand-written gradient's step toward ``target`` (with Double DQN, Q(x', .; theta_old) to finish),
        in numpy up to the optimizer (at batch 32 a torch op's dispatch costs more than its arithmetic)."""
        if self.cfg.double:
            target = td_target_array(batch.rewards, target, batch.terminated, batch.discounts,
                                     self.td_grad.online.forward(batch.next_obs))
        q, chosen = self.td_grad(batch.obs, batch.actions, target, batch.weights)
        if batch.weights is not None:  # prioritized replay: |Q(x, a) - target| before this step, the new priorities
            self.td_abs = np.abs(chosen.numpy() - target)
        stats = {}
        if report:
            weights = None if batch.weights is None else torch.from_numpy(batch.weights)
            stats = {"losses/td_loss": float(chosen_td_loss(chosen, torch.from_numpy(target), self.cfg.loss, weights)),
                     "losses/q_values": float(q.mean())}
        return self._step(stats)

    def _autograd_update(self, batch: Batch, cql_alpha: float) -> dict[str, float]:
        obs = torch.from_numpy(batch.obs)
        actions = torch.from_numpy(batch.actions)
        weights = None if batch.weights is None else torch.from_numpy(batch.weights)
        with torch.no_grad():
            next_obs = torch.from_numpy(batch.next_obs)
            next_q_target = self.q_target(next_obs)
            next_q_online = self.q(next_obs) if self.cfg.double else None
            target = td_target(torch.from_numpy(batch.rewards), next_q_target, torch.from_numpy(batch.terminated),
                               torch.from_numpy(batch.discounts), next_q_online)
        q = self.q(obs)
        chosen = q.gather(1, actions.long().unsqueeze(1)).squeeze(1)
        loss = chosen_td_loss(chosen, target, self.cfg.loss, weights)
        stats = {}
        if cql_alpha > 0:
            penalty = cql_penalty(q, actions)
            loss = loss + cql_alpha * penalty
            stats["losses/cql_penalty"] = float(penalty.item())
        self.opt.zero_grad()
        loss.backward()
        if weights is not None:  # prioritized replay: |Q(x, a) - target| before this step, the batch's new priorities
            self.td_abs = (chosen.detach() - target).abs_().numpy()
        stats = {"losses/td_loss": float(loss.item()), "losses/q_values": float(q.detach().mean().item()), **stats}
        return self._step(stats)

    def _step(self, stats: dict[str, float]) -> dict[str, float]:
        """The optimizer's step on the gradient in ``.grad``: the learning-rate schedule, clipping, Adam, the
        target refresh when it is due; ``stats`` gains the gradient's norm."""
        if self.cfg.lr_end_fraction != 1.0 and self.total_updates > 0:
            frac = min(1.0, self.updates / self.total_updates)
            for group in self.opt.param_groups:
                group["lr"] = self.cfg.lr * (1.0 - frac * (1.0 - self.cfg.lr_end_fraction))
        if self.cfg.max_grad_norm <= 0:
            grad_norm = float("nan")
        elif isinstance(self.opt, FlatAdam):
            grad_norm = self.opt.clip_grad_norm(self.cfg.max_grad_norm)
        else:
            grad_norm = float(clip_grad_norm(self.params, self.cfg.max_grad_norm))
        self.opt.step()
        self.updates += 1
        if self.updates % self.cfg.target_update_interval == 0:
            self.refresh_target()
        if stats:
            stats["losses/grad_norm"] = grad_norm
        return stats

    @torch.no_grad()
    def refresh_target(self) -> None:
        """theta_old <- tau * theta + (1 - tau) * theta_old (tau = 1: a hard copy)."""
        tau = self.cfg.tau
        if self.target_flat is not None:
            self.target_flat.mul_(1.0 - tau).add_(self.opt.flat, alpha=tau)
            return
        for p_old, p in zip(self.q_target.parameters(), self.q.parameters()):
            p_old.mul_(1.0 - tau).add_(p, alpha=tau)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.q.state_dict()


def updates_due(inserted: int, cfg: DQNConfig) -> int:
    """Total updates the samples-per-insert ratio asks for after ``inserted`` transitions."""
    if inserted < cfg.learning_starts:
        return 0
    return int((inserted - cfg.learning_starts + 1) * cfg.updates_per_step)


def insert_limit(updates: int, cfg: DQNConfig) -> int:
    """Transitions the learner accepts before it has caught up on updates.

    It always admits the transitions that make update ``updates + 1`` due, so with any ratio and any
    slack the credit arithmetic cannot reach a point where actors wait for updates that wait for them.
    """
    return cfg.learning_starts + int(np.ceil((updates + 1) / cfg.updates_per_step)) + cfg.credit_slack


class DQNTrainer:
    """The DQN side of the learner loop: replay in, updates at the samples-per-insert ratio out.

    Implements :class:`lanebus.learner.trainers.Trainer`; the version bumps every ``weights_every`` updates.
    """

    algo = "dqn"

    @classmethod
    def from_run(cls, cfg, obs_shape: tuple[int, ...], n_actions: int) -> "DQNTrainer":
        return cls(obs_shape, n_actions, cfg.dqn, seed=cfg.seed, total_steps=cfg.steps)

    def __init__(self, obs_shape: tuple[int, ...], n_actions: int, cfg: DQNConfig, seed: int = 0,
                 total_steps: int = 0):
        self.cfg = cfg
        self.nets = QNetworks(obs_shape, n_actions, cfg, seed, total_updates=updates_due(total_steps, cfg))
        self.replay = (PrioritizedReplay(cfg.buffer_size, obs_shape, cfg.n_step, cfg.gamma, cfg.priority_alpha)
                       if cfg.prioritized else ReplayBuffer(cfg.buffer_size, obs_shape, cfg.n_step, cfg.gamma))
        self.rng = np.random.default_rng(seed)
        self.version = 0
        self.inserted = 0  # transitions observed (the updates ratio counts these, not refilled ones)
        self.last: dict[str, float] = {}

    def observe(self, msg, arrays) -> None:
        self.replay.add_rollout(arrays["observations"], arrays["actions"], arrays["rewards"], msg.terminated)
        self.inserted += len(arrays["actions"])

    def refill(self, msg, arrays) -> None:
        """A transition a previous learner process already counted (read back from the run's archive): into
        replay, not into the counts."""
        self.replay.add_rollout(arrays["observations"], arrays["actions"], arrays["rewards"], msg.terminated)

    def save_state(self, state) -> None:
        """Into a :class:`lanebus.learner.resume.ResumeState`: both networks, Adam, counters, the sampling RNG."""
        state.add_module("q", self.nets.q)
        state.add_module("q_target", self.nets.q_target)
        state.add_optimizer("opt", self.nets.opt)
        state.meta["trainer"] = {"updates": self.nets.updates, "version": self.version, "inserted": self.inserted,
                                 "rng": numpy_rng_state(self.rng)}

    def load_state(self, state) -> None:
        state.load_module("q", self.nets.q)
        state.load_module("q_target", self.nets.q_target)
        state.load_optimizer("opt", self.nets.opt)
        t = state.meta["trainer"]
        self.nets.updates, self.version, self.inserted = int(t["updates"]), int(t["version"]), int(t["inserted"])
        set_numpy_rng_state(self.rng, t["rng"])

    def train(self, max_updates: int = 64) -> int:
        """Do up to ``max_updates`` of the updates that are due; returns how many were done.

        Uniform replay draws every batch first (the same draws, in the same order, as one at a time: no
        step changes the buffer or the generator) and hands them to :meth:`QNetworks.update_many`;
        prioritized replay's next batch depends on the priorities the step before set, so it goes one by one.
        """
        n = max(0, min(updates_due(self.inserted, self.cfg) - self.nets.updates, max_updates))
        if n == 0:
            return 0
        before = self.nets.updates
        if self.cfg.prioritized:
            for _ in range(n):
                batch = self.replay.sample(self.cfg.batch_size, self.rng, beta=self.priority_beta())
                self.last = self.nets.update(batch)
                self.replay.update_priorities(batch.indices, self.nets.td_abs)
        else:
            self.last = self.nets.update_many([self.replay.sample(self.cfg.batch_size, self.rng) for _ in range(n)])
        self.version += self.nets.updates // self.cfg.weights_every - before // self.cfg.weights_every
        return n

    def priority_beta(self) -> float:
        """Prioritized replay's importance exponent: dqn.priority_beta at the start, 1 at the budget's end."""
        frac = min(1.0, self.nets.updates / self.nets.total_updates) if self.nets.total_updates > 0 else 0.0
        return self.cfg.priority_beta + frac * (1.0 - self.cfg.priority_beta)

    @property
    def updates(self) -> int:
        return self.nets.updates

    def insert_limit(self) -> int:
        return insert_limit(self.nets.updates, self.cfg)

    @property
    def network(self) -> torch.nn.Module:
        """The acting network (what actors receive and the checkpoint holds)."""
        return self.nets.q

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.nets.state_dict()

    def metrics(self) -> dict[str, float]:
        out = {**self.last, "replay/size": float(len(self.replay))}
        if self.cfg.prioritized:
            out.update({"replay/priority_beta": self.priority_beta(), "replay/max_priority": self.replay.max_priority})
        return out
