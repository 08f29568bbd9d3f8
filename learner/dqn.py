"""DQN (Mnih et al. 2015): TD targets from a target network theta_old, mini-batch SGD on the TD loss.

The losses are pure functions of tensors; :class:`QNetworks` holds theta, theta_old and
Adam and takes one SGD step; :class:`DQNTrainer` (the learner's Trainer) feeds it from replay.

    target(x, a, x') = r + gamma * max_a' Q(x', a'; theta_old) * (1 - terminated)
    Double DQN:        r + gamma * Q(x', argmax_a' Q(x', a'; theta); theta_old) * (1 - terminated)
    n-step:            r is R_t = sum_{i<k} gamma^i r_{t+i}, x' is x_{t+k}, gamma is gamma^k (per sample)
    prioritized:       batches drawn by |TD error| (learner/prioritized.py), each loss term times its weight

    >>> td_target(torch.tensor([1.0, 1.0]), torch.tensor([[2.0, 3.0], [5.0, 4.0]]),
    ...           torch.tensor([False, True]), gamma=0.5)
    tensor([2.5000, 1.0000])
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

from common.config import DQNConfig
from common.networks import q_network
from learner.flat_adam import FlatAdam, flatten_parameters
from learner.prioritized import PrioritizedReplay
from learner.replay import Batch, ReplayBuffer
from learner.resume import numpy_rng_state, set_numpy_rng_state
from learner.td_grad import TDGradient, layers_of

__all__ = ["td_target", "td_loss", "chosen_td_loss", "cql_penalty", "clip_grad_norm", "QNetworks", "DQNTrainer", "updates_due", "insert_limit"]


def td_target(rewards: torch.Tensor, next_q_target: torch.Tensor, terminated: torch.Tensor,
              gamma: float | torch.Tensor, next_q_online: torch.Tensor | None = None) -> torch.Tensor:
    """r + gamma * Q_old(x', a*) masked at terminal states; a* = argmax of the target net's Q,
    or of ``next_q_online`` (Double DQN). Truncation is not termination: pass terminated only."""
    if next_q_online is None:
        next_value = next_q_target.max(dim=1).values
    else:
        next_value = next_q_target.gather(1, next_q_online.argmax(dim=1, keepdim=True)).squeeze(1)
    return rewards + gamma * next_value * (~terminated).to(rewards.dtype)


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
            # every parameter a view of one buffer (learner/flat_adam.py): clipping, Adam and the target refresh
            # are one kernel each, where torch.optim.Adam.step spent 3/4 of its time around its fused kernel
            self.opt = FlatAdam(self.params, lr=cfg.lr)
            self.target_flat = flatten_parameters(list(self.q_target.parameters()))
        else:
            # fused: one kernel for every parameter's Adam step, the same arithmetic as the per-tensor loop
            self.opt = torch.optim.Adam(self.params, lr=cfg.lr, fused=True)
            self.target_flat = None
        # the hand-written backward pass (learner/td_grad.py) where the network has a shape it knows
        # (both that q_network builds); autograd otherwise, and always for the CQL penalty
        self.td_grad = (TDGradient(self.q, self.q_target, cfg.loss, self.opt.grads if flat else None)
                        if manual_grad and layers_of(self.q) else None)
        self.updates = 0

    def update(self, batch: Batch, cql_alpha: float = 0.0) -> dict[str, float]:
        """One SGD step on the TD loss (plus ``cql_alpha`` times :func:`cql_penalty`, offline)."""
        obs = torch.from_numpy(batch.obs)
        next_obs = torch.from_numpy(batch.next_obs)
        rewards = torch.from_numpy(batch.rewards)
        terminated = torch.from_numpy(batch.terminated)
        actions = torch.from_numpy(batch.actions)
        discounts = torch.from_numpy(batch.discounts)
        weights = None if batch.weights is None else torch.from_numpy(batch.weights)
        stats = {}
        if self.td_grad is not None and cql_alpha == 0:
            next_q_target, next_q_online = self.td_grad.next_q(next_obs, self.cfg.double)
            target = td_target(rewards, next_q_target, terminated, discounts, next_q_online)
            q, chosen = self.td_grad(obs, actions, target, weights)
            loss = chosen_td_loss(chosen, target, self.cfg.loss, weights)
        else:
            with torch.no_grad():
                next_q_target = self.q_target(next_obs)
                next_q_online = self.q(next_obs) if self.cfg.double else None
                target = td_target(rewards, next_q_target, terminated, discounts, next_q_online)
            q = self.q(obs)
            chosen = q.gather(1, actions.long().unsqueeze(1)).squeeze(1)
            loss = chosen_td_loss(chosen, target, self.cfg.loss, weights)
            if cql_alpha > 0:
                penalty = cql_penalty(q, actions)
                loss = loss + cql_alpha * penalty
                stats["losses/cql_penalty"] = float(penalty.item())
            self.opt.zero_grad()
            loss.backward()
        q_mean = q.detach().mean()
        if weights is not None:  # prioritized replay: |Q(x, a) - target| before this step, the batch's new priorities
            self.td_abs = (chosen.detach() - target).abs_().numpy()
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
        return {"losses/td_loss": float(loss.item()), "losses/q_values": float(q_mean.item()),
                "losses/grad_norm": grad_norm, **stats}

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

    Implements :class:`learner.algorithm.Trainer`; the version bumps every ``weights_every`` updates.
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
        """Into a :class:`learner.resume.ResumeState`: both networks, Adam, counters, the sampling RNG."""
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
        """Do up to ``max_updates`` of the updates that are due; returns how many were done."""
        due = updates_due(self.inserted, self.cfg) - self.nets.updates
        done = 0
        while done < min(due, max_updates):
            beta = {"beta": self.priority_beta()} if self.cfg.prioritized else {}
            batch = self.replay.sample(self.cfg.batch_size, self.rng, **beta)
            self.last = self.nets.update(batch)
            if batch.indices is not None:
                self.replay.update_priorities(batch.indices, self.nets.td_abs)
            done += 1
            if self.nets.updates % self.cfg.weights_every == 0:
                self.version += 1
        return done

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
