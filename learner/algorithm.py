"""The interface every rollout algorithm's update logic (its *trainer*) offers the learner role.

    trainer = make_trainer(cfg, obs_shape, n_actions)
    trainer.observe(rollout_msg, arrays)   # for each checked Rollout
    trainer.train(max_updates=64)          # the updates that are due, a bounded chunk at a time
    trainer.version                        # bumps when new weights should be broadcast

Which class is ``cfg.algo``'s trainer is written once, in common/algorithms.py.
"""

from __future__ import annotations

import importlib
from typing import Protocol

import torch

from common.algorithms import algorithm
from common.config import RunConfig

__all__ = ["Trainer", "make_trainer", "load_entry"]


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


def load_entry(path: str):
    """The class a registry entry names as 'module:Class'."""
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def make_trainer(cfg: RunConfig, obs_shape: tuple[int, ...], n_actions: int) -> Trainer:
    if cfg.collect.policy:  # `lanebus collect`: a fixed policy records data, nothing is learned
        from learner.collect import CollectTrainer

        return CollectTrainer.from_run(cfg, obs_shape, n_actions)
    alg = algorithm(cfg.algo)
    if alg.search:
        raise ValueError(f"algo={cfg.algo!r} is gradient-free: it runs learner.search's SearchLearner, "
                         "not a rollout trainer")
    return load_entry(alg.trainer).from_run(cfg, obs_shape, n_actions)
