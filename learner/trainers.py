"""The interface every rollout algorithm's update logic (its *trainer*) offers the learner role.

    trainer = make_trainer(cfg, obs_shape, n_actions)
    trainer.observe(rollout_msg, arrays)   # for each checked Rollout
    trainer.train(max_updates=64)          # the updates that are due, a bounded chunk at a time
    trainer.version                        # bumps when new weights should be broadcast

Which class is ``cfg.algo``'s trainer is written once, in :data:`TRAINERS` (a rollout trainer) or
:data:`SEARCH_RULES` (a gradient-free search rule), one entry per name of common/config/algorithms.py.
"""

from __future__ import annotations

from typing import Protocol

import torch

from lanebus.common.config import RunConfig
from lanebus.common.config.algorithms import algorithm

__all__ = ["Trainer", "TRAINERS", "SEARCH_RULES", "make_trainer", "trainer_class", "search_rule_class"]


class Trainer(Protocol):
    algo: str
    version: int
    updates: int

    @classmethod
    def from_run(cls, cfg: RunConfig, obs_shape: tuple[int, ...], n_actions: int) -> "Trainer": ...
    def observe(self, msg, arrays: dict) -> None: ...
    def train(self, max_updates: int = 64) -> int: ...
    def insert_limit(self) -> int: ...
    @property
    def network(self) -> torch.nn.Module: ...
    def state_dict(self) -> dict[str, torch.Tensor]: ...
    def metrics(self) -> dict[str, float]: ...


def _dqn():
    from lanebus.learner.dqn.trainer import DQNTrainer

    return DQNTrainer


def _reinforce():
    from lanebus.learner.policy_gradient.reinforce import ReinforceTrainer

    return ReinforceTrainer


def _ppo():
    from lanebus.learner.policy_gradient.ppo import PPOTrainer

    return PPOTrainer


def _hillclimb():
    from lanebus.learner.search.rules import HillClimb

    return HillClimb


def _es():
    from lanebus.learner.search.rules import EvolutionStrategy

    return EvolutionStrategy


# each algorithm's update logic, imported when a run asks for it (a learner loads only its own algorithm's torch code)
TRAINERS = {"dqn": _dqn, "reinforce": _reinforce, "ppo": _ppo}
SEARCH_RULES = {"hillclimb": _hillclimb, "es": _es}


def trainer_class(algo: str):
    """The Trainer class of rollout algorithm ``algo``."""
    return TRAINERS[algo]()


def search_rule_class(algo: str):
    """The update rule of gradient-free algorithm ``algo`` (:class:`lanebus.learner.search.role.SearchLearner`'s)."""
    return SEARCH_RULES[algo]()


def make_trainer(cfg: RunConfig, obs_shape: tuple[int, ...], n_actions: int) -> Trainer:
    if cfg.collect.policy:  # `lanebus collect`: a fixed policy records data, nothing is learned
        from lanebus.learner.collect import CollectTrainer

        return CollectTrainer.from_run(cfg, obs_shape, n_actions)
    alg = algorithm(cfg.algo)
    if alg.search:
        raise ValueError(f"algo={cfg.algo!r} is gradient-free: it runs lanebus.learner.search.role's SearchLearner, "
                         "not a rollout trainer")
    return trainer_class(cfg.algo).from_run(cfg, obs_shape, n_actions)
