"""Checkpoint selection by periodic greedy evaluation (as SB3's EvalCallback keeps a best model).

Every ``select_every`` updates the learner plays ``select_episodes`` greedy episodes
(argmax of the network's outputs: Q-values or logits) on seeds 20000+k, which the
final evaluation (10000+k) never uses, and keeps a copy of the best-scoring
weights; the run's checkpoint is then that copy.

    selector = BestWeights(make_env(cfg.env), cfg.eval)
    selector.maybe_score(trainer.updates, net, trainer.state_dict)
    state = selector.best_state or trainer.state_dict()
"""

from __future__ import annotations

import numpy as np
import torch

from common.config import EvalConfig

__all__ = ["greedy_return", "BestWeights", "SELECTION_SEED"]

SELECTION_SEED = 20_000


@torch.no_grad()
def greedy_return(env, net: torch.nn.Module, seed: int) -> float:
    """Return of one episode reset with ``seed``, acting by argmax of ``net``'s outputs."""
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        action = int(net(torch.as_tensor(np.asarray(obs, np.float32)).unsqueeze(0)).argmax(dim=1).item())
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        done = terminated or truncated
    return total


class BestWeights:
    def __init__(self, env, cfg: EvalConfig):
        self.env, self.cfg = env, cfg
        self.best_score = float("-inf")
        self.best_state: dict[str, torch.Tensor] | None = None
        self.best_updates = -1
        self.last_score = float("nan")
        self._next = cfg.select_every
        self.scores = 0

    def maybe_score(self, updates: int, net: torch.nn.Module, force: bool = False) -> bool:
        """Score ``net`` if ``select_every`` more updates have passed (or ``force``); True if it is the new best."""
        if self.cfg.select_every <= 0 or (updates < self._next and not force):
            return False
        self._next = updates + self.cfg.select_every
        self.scores += 1
        self.last_score = float(np.mean([greedy_return(self.env, net, SELECTION_SEED + k)
                                         for k in range(self.cfg.select_episodes)]))
        if self.last_score > self.best_score:
            self.best_score, self.best_updates = self.last_score, updates
            self.best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            return True
        return False

    def metrics(self) -> dict[str, float]:
        if self.cfg.select_every <= 0:
            return {}
        best = self.best_score if self.best_state is not None else float("nan")  # NaN: not scored yet
        return {"select/last_score": self.last_score, "select/best_score": best,
                "select/best_updates": float(self.best_updates), "select/scores": float(self.scores)}
