"""The interface every learning algorithm offers the learner loop, and the registry of them.

    trainer = make_trainer(cfg, obs_shape, n_actions)
    trainer.observe(rollout_msg, arrays)   # for each checked Rollout
    trainer.train(max_updates=64)          # the updates that are due, a bounded chunk at a time
    trainer.version                        # bumps when new weights should be broadcast
"""

from __future__ import annotations

from typing import Protocol

import torch

from common.config import RunConfig

__all__ = ["Trainer", "make_trainer"]


class Trainer(Protocol):
    algo: str
    version: int
    updates: int

    def observe(self, msg, arrays: dict) -> None: ...
    def train(self, max_updates: int = 64) -> int: ...
    def insert_limit(self) -> int: ...
    @property
    def network(self) -> torch.nn.Module: ...
    def state_dict(self) -> dict[str, torch.Tensor]: ...
    def metrics(self) -> dict[str, float]: ...


def make_trainer(cfg: RunConfig, obs_shape: tuple[int, ...], n_actions: int) -> Trainer:
    if cfg.algo == "dqn":
        from learner.dqn import DQNTrainer

        return DQNTrainer(obs_shape, n_actions, cfg.dqn, seed=cfg.seed, total_steps=cfg.steps)
    if cfg.algo == "reinforce":
        from learner.reinforce import ReinforceTrainer

        return ReinforceTrainer(obs_shape, n_actions, cfg.reinforce, cfg.onpolicy, seed=cfg.seed)
    if cfg.algo == "ppo":
        from learner.ppo import PPOTrainer

        return PPOTrainer(obs_shape, n_actions, cfg.ppo, cfg.onpolicy, seed=cfg.seed)
    raise ValueError(f"algo={cfg.algo!r} has no rollout trainer; choose one of ['dqn', 'reinforce', 'ppo'] "
                     f"(hill-climbing and ES run learner.search)")
