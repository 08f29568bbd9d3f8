"""PPO (Schulman et al. 2017): clipped surrogate, GAE(lambda), value loss, entropy bonus.

    r_t = pi(a_t|x_t; theta) / mu(a_t|x_t)         (mu: the behaviour policy, logged by the actor)
    L   = -mean(min(r_t A_t, clip(r_t, 1-eps, 1+eps) A_t)) + c_v mean((V - R)^2) - c_e mean(H)

The ratio is taken against the behaviour log-probabilities the actor sent, so a
piece that is a version or two old is corrected by the same clipped ratio;
pieces older than ``max_lag`` are dropped with ``stale="drop"``.

    >>> ppo_clip_loss(torch.zeros(2), torch.zeros(2), torch.tensor([1.0, -1.0]), 0.2)
    tensor(-0.)
"""

from __future__ import annotations

import numpy as np
import torch

from lanebus.common.config import OnPolicyConfig, PPOConfig
from lanebus.common.networks import masked_logits, value_network
from lanebus.learner.policy_gradient.onpolicy import OnPolicyTrainer, Piece, step_masks
from lanebus.learner.policy_gradient.returns import gae, normalize

__all__ = ["ppo_clip_loss", "orthogonal_init_", "PPOTrainer"]


def ppo_clip_loss(logp: torch.Tensor, logp_old: torch.Tensor, advantages: torch.Tensor, clip: float) -> torch.Tensor:
    ratio = torch.exp(logp - logp_old)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages
    return -torch.min(unclipped, clipped).mean()


def orthogonal_init_(net: torch.nn.Module, head_gain: float) -> None:
    """Orthogonal weights and zero biases (as in baselines' PPO): every Linear but the last gets gain
    sqrt(2) (ReLU), the last ``head_gain`` (Andrychowicz et al. 2021: a policy head ~100x smaller
    starts near-uniform and learns better; the value head uses 1)."""
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    for i, layer in enumerate(linears):
        torch.nn.init.orthogonal_(layer.weight, gain=head_gain if i == len(linears) - 1 else 2 ** 0.5)
        torch.nn.init.zeros_(layer.bias)


class PPOTrainer(OnPolicyTrainer):
    """Collects ``steps_per_update`` transitions of pieces, then several epochs of mini-batch SGD."""

    algo = "ppo"

    @classmethod
    def from_run(cls, cfg, obs_shape, n_actions: int) -> "PPOTrainer":
        return cls(obs_shape, n_actions, cfg.ppo, cfg.onpolicy, seed=cfg.seed, total_steps=cfg.steps)

    def __init__(self, obs_shape, n_actions: int, cfg: PPOConfig, onpolicy: OnPolicyConfig, seed: int = 0,
                 total_steps: int = 0):
        super().__init__(obs_shape, n_actions, cfg.hidden, onpolicy, seed)
        self.cfg = cfg
        self.value = value_network(obs_shape, cfg.hidden)
        if cfg.orthogonal_init:
            orthogonal_init_(self.policy, cfg.policy_head_gain)
            orthogonal_init_(self.value, 1.0)
        # the updates the budget holds, for lr_end_fraction (0: unknown, the rate stays constant)
        self.total_updates = total_steps // cfg.steps_per_update
        self.params = list(self.policy.parameters()) + list(self.value.parameters())
        self.opt = torch.optim.Adam(self.params, lr=cfg.lr, eps=1e-5)
        self.pieces: list[Piece] = []
        self.batch_steps = 0
        self.rng = np.random.default_rng(seed)

    def parts(self):
        return {"policy": self.policy, "value": self.value}, {"opt": self.opt}

    def observe(self, msg, arrays) -> None:
        piece = self.admit(msg, arrays)
        if piece is not None:
            self.pieces.append(piece)
            self.batch_steps += len(piece)

    def train(self, max_updates: int = 1) -> int:
        if self.batch_steps < self.cfg.steps_per_update or max_updates < 1:
            return 0
        pieces, self.pieces, self.batch_steps = self.pieces, [], 0
        return self._updated(self.update(pieces))

    def advantages(self, pieces: list[Piece]) -> tuple[torch.Tensor, torch.Tensor]:
        adv, ret = [], []
        with torch.no_grad():
            for p in pieces:
                values = self.value(torch.from_numpy(p.obs)).squeeze(1)
                a, r = gae(torch.from_numpy(p.rewards), values[:-1], float(values[-1]), p.terminated,
                           self.cfg.gamma, self.cfg.gae_lambda)
                adv.append(a)
                ret.append(r)
        return torch.cat(adv), torch.cat(ret)

    def learning_rate(self) -> float:
        """lr decayed linearly from lr (update 0) to lr * lr_end_fraction (the budget's last update)."""
        if self.cfg.lr_end_fraction == 1.0 or self.total_updates <= 0:
            return self.cfg.lr
        frac = min(1.0, self.updates / self.total_updates)
        return self.cfg.lr * (1.0 - frac * (1.0 - self.cfg.lr_end_fraction))

    def update(self, pieces: list[Piece]) -> dict[str, float]:
        lr = self.learning_rate()
        for group in self.opt.param_groups:
            group["lr"] = lr
        obs = torch.from_numpy(np.concatenate([p.obs[:-1] for p in pieces]))
        actions = torch.from_numpy(np.concatenate([p.actions for p in pieces]))
        logp_old = torch.from_numpy(np.concatenate([p.behaviour_logp for p in pieces]))
        masks = step_masks(pieces)  # the policy is scored as it acted: among the allowed actions only
        adv, returns = self.advantages(pieces)
        n = len(actions)
        stats = {"pg": 0.0, "v": 0.0, "ent": 0.0, "clipfrac": 0.0, "k": 0}
        for _ in range(self.cfg.epochs):
            # ceil(n / size) mini-batches of near-equal size: no tiny last one gets a full step
            for part in np.array_split(self.rng.permutation(n), max(1, n // self.cfg.minibatch_size)):
                idx = torch.from_numpy(part)
                logits = masked_logits(self.policy(obs[idx]), None if masks is None else masks[idx])
                logp_all = torch.log_softmax(logits, dim=1)
                logp = logp_all.gather(1, actions[idx].unsqueeze(1)).squeeze(1)
                entropy = -(logp_all.exp() * logp_all).sum(dim=1).mean()
                mb_adv = normalize(adv[idx])
                pg = ppo_clip_loss(logp, logp_old[idx], mb_adv, self.cfg.clip)
                v = 0.5 * ((self.value(obs[idx]).squeeze(1) - returns[idx]) ** 2).mean()
                loss = pg + self.cfg.value_coef * v - self.cfg.entropy_coef * entropy
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                if self.cfg.max_grad_norm > 0:
                    torch.nn.utils.clip_grad_norm_(self.params, self.cfg.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    clipped = ((torch.exp(logp - logp_old[idx]) - 1.0).abs() > self.cfg.clip).float().mean()
                for key, val in (("pg", pg), ("v", v), ("ent", entropy), ("clipfrac", clipped)):
                    stats[key] += float(val.detach())
                stats["k"] += 1
        k = max(stats["k"], 1)
        return {"losses/policy_loss": stats["pg"] / k, "losses/value_loss": stats["v"] / k,
                "losses/entropy": stats["ent"] / k, "losses/clipfrac": stats["clipfrac"] / k,
                "charts/batch_steps": float(n), "losses/lr": lr}

    def insert_limit(self) -> int:
        """Just the transitions the batch still lacks (dropped stale pieces do not fill it)."""
        return self.inserted + max(self.cfg.steps_per_update - self.batch_steps, 0)

    def metrics(self) -> dict[str, float]:
        return {**self.last, **self.fresh.metrics(), "onpolicy/batch_steps": float(self.batch_steps)}
