"""REINFORCE with a baseline (Williams 1992) on whole episodes.

    loss = -(1/N) * sum_i sum_t rho_t * (Q_hat(x_t, a_t) - b(x_t)) * log pi(a_t|x_t; theta)
           - entropy_coef * mean entropy
    Q_hat(x_t, a_t) = sum_{k>=t} gamma^(k-t) r_k  (+ gamma^(T-t) V(x_T) when the time limit cut the episode)

b is a learned state-value network (default), the batch mean, or nothing; rho_t
is 1 for fresh steps and a truncated importance ratio for stale steps kept by
``stale="correct"``. Every update bumps the policy version.

    >>> round(reinforce_loss(torch.log(torch.tensor([0.5, 0.25])), torch.tensor([1.0, 2.0]), torch.ones(2), 2).item(), 4)
    1.7329
"""

from __future__ import annotations

import numpy as np
import torch

from lanebus.common.config import OnPolicyConfig, ReinforceConfig
from lanebus.common.networks import masked_logits, value_network
from lanebus.learner.policy_gradient.onpolicy import EpisodeAssembler, OnPolicyTrainer, Piece, step_masks
from lanebus.learner.policy_gradient.returns import normalize, returns_to_go, truncated_ratios

__all__ = ["reinforce_loss", "ReinforceTrainer"]


def reinforce_loss(logp: torch.Tensor, advantages: torch.Tensor, rho: torch.Tensor, n_trajectories: int,
                   entropy: torch.Tensor | None = None, entropy_coef: float = 0.0) -> torch.Tensor:
    """The score-function surrogate whose gradient is the REINFORCE estimate."""
    loss = -(rho.detach() * advantages.detach() * logp).sum() / max(n_trajectories, 1)
    if entropy is not None and entropy_coef:
        loss = loss - entropy_coef * entropy.mean()
    return loss


class ReinforceTrainer(OnPolicyTrainer):
    """Collects N whole episodes, then one policy-gradient step (and value-baseline steps)."""

    algo = "reinforce"

    @classmethod
    def from_run(cls, cfg, obs_shape, n_actions: int) -> "ReinforceTrainer":
        return cls(obs_shape, n_actions, cfg.reinforce, cfg.onpolicy, seed=cfg.seed)

    def __init__(self, obs_shape, n_actions: int, cfg: ReinforceConfig, onpolicy: OnPolicyConfig, seed: int = 0):
        super().__init__(obs_shape, n_actions, cfg.hidden, onpolicy, seed)
        self.cfg = cfg
        self.opt = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr)
        self.value = value_network(obs_shape, cfg.hidden) if cfg.baseline == "value" else None
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=cfg.value_lr) if self.value else None
        self.assembler = EpisodeAssembler()
        self.episodes: list[Piece] = []

    def parts(self):
        modules, optimizers = {"policy": self.policy}, {"opt": self.opt}
        if self.value is not None:
            modules["value"], optimizers["value_opt"] = self.value, self.value_opt
        return modules, optimizers

    def observe(self, msg, arrays) -> None:
        piece = self.admit(msg, arrays)
        if piece is None:
            self.assembler.drop(int(msg.actor_id), int(msg.episode_id), bool(msg.terminated or msg.truncated),
                                int(msg.actor_epoch))
            return
        episode = self.assembler.add(piece)
        if episode is not None:
            self.episodes.append(episode)

    def train(self, max_updates: int = 1) -> int:
        if len(self.episodes) < self.cfg.episodes_per_update or max_updates < 1:
            return 0
        batch, self.episodes = self.episodes[:self.cfg.episodes_per_update], self.episodes[self.cfg.episodes_per_update:]
        # an episode that waited past a full batch was judged fresh against an older version
        batch = [e for e in (self.fresh.rejudge(e, self.version) for e in batch) if e is not None]
        if not batch:
            return 0
        return self._updated(self.update(batch))

    @torch.no_grad()
    def _bootstrap(self, episode: Piece) -> float:
        """V(x_T) for an episode cut by the time limit, as DQN and PPO bootstrap; 0 at a terminal state.

        Without a value network (baseline 'mean' or 'none') there is nothing to bootstrap from.
        """
        if episode.terminated or self.value is None:
            return 0.0
        return float(self.value(torch.from_numpy(episode.obs[-1:])).squeeze())

    def update(self, episodes: list[Piece]) -> dict[str, float]:
        obs = torch.from_numpy(np.concatenate([e.obs[:-1] for e in episodes]))
        actions = torch.from_numpy(np.concatenate([e.actions for e in episodes]))
        mu_logp = torch.from_numpy(np.concatenate([e.behaviour_logp for e in episodes]))
        stale = torch.from_numpy(np.concatenate([e.stale for e in episodes]))
        returns = torch.cat([returns_to_go(torch.from_numpy(e.rewards), self.cfg.gamma, self._bootstrap(e))
                             for e in episodes])
        if self.value is not None:
            with torch.no_grad():
                baseline = self.value(obs).squeeze(1)
        elif self.cfg.baseline == "mean":
            baseline = returns.mean().expand_as(returns)
        else:
            baseline = torch.zeros_like(returns)
        advantages = returns - baseline
        if self.cfg.normalize_advantages:
            advantages = normalize(advantages)
        logits = masked_logits(self.policy(obs), step_masks(episodes))  # as the actors chose: allowed actions only
        logp_all = torch.log_softmax(logits, dim=1)
        logp = logp_all.gather(1, actions.unsqueeze(1)).squeeze(1)
        entropy = -(logp_all.exp() * logp_all).sum(dim=1)
        rho = torch.where(stale, truncated_ratios(logp.detach(), mu_logp, self.onpolicy.rho_clip), torch.ones_like(logp))
        loss = reinforce_loss(logp, advantages, rho, len(episodes), entropy, self.cfg.entropy_coef)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.max_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.cfg.max_grad_norm)
        self.opt.step()
        out = {"losses/policy_loss": float(loss.item()), "losses/entropy": float(entropy.mean().item()),
               "charts/batch_return": float(np.mean([e.rewards.sum() for e in episodes]))}
        if self.value is not None:
            for _ in range(self.cfg.value_epochs):
                v_loss = torch.nn.functional.mse_loss(self.value(obs).squeeze(1), returns)
                self.value_opt.zero_grad(set_to_none=True)
                v_loss.backward()
                self.value_opt.step()
            out["losses/value_loss"] = float(v_loss.item())
        return out

    def insert_limit(self) -> int:
        """Actors may start another episode while the batch still lacks episodes, and wait once it is full.

        Counted in episodes, not steps: a step budget taken from past episode lengths would
        stall as soon as episodes grow longer than it.
        """
        return self.inserted + (1 if len(self.episodes) < self.cfg.episodes_per_update else 0)

    def metrics(self) -> dict[str, float]:
        return {**self.last, **self.fresh.metrics(), "onpolicy/discarded_episodes": float(self.assembler.discarded),
                "onpolicy/batch_episodes": float(len(self.episodes))}
