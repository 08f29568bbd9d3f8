"""Checkpoint selection by periodic greedy evaluation (as SB3's EvalCallback keeps a best model).

Every ``select_every`` updates the greedy policy (argmax of the network's outputs: Q-values or
logits) plays ``select_episodes`` episodes on seeds DEV_SEED+k (the development set: the final
evaluation plays the test set, and training resets seed neither; common/config/seeds.py), and the best-scoring weights (of equal scores, the later) are kept; the run's
checkpoint is then that copy. Who plays them (``--eval.select-by``, resolved by :func:`scored_by`):

- **the learner**, inside its loop (:meth:`BestWeights.maybe_score`): extra env steps on the
  learner's core, during which it takes in and trains nothing;
- **an actor** (:class:`ActorScores`): the learner attaches a request to a weights broadcast
  (``Weights.score_actor/score_episodes/score_seed``), keeps a copy of exactly those weights, and
  that actor plays the episodes greedily with them after its current episode, marking the pieces
  (``Rollout.score_episode`` = k+1). The score is the mean of their returns. Those transitions are
  archived, and the learner neither trains on them nor counts them in the budget (``select/env_steps``):
  the checkpoint is not chosen on its own training data. One request is open at a time, actors take turns, and a request
  whose episodes have not all come back within ``3 * select_every`` updates is abandoned.

The last weights are always scored by the learner itself (the actors are stopping by then), and
so, at the budget, are the episodes of a request still open (:meth:`ActorScores.close`), so the
checkpoint written then is the best of every scoring asked for; pieces that come back later are
counted in ``select/late`` and change nothing.

    selector = BestWeights(make_env(cfg.env), cfg.eval)
    selector.maybe_score(trainer.updates, net)                   # the learner plays
    scores = ActorScores(cfg.eval, selector)                     # or an actor does:
    request = scores.request(updates, version, state_dict, actor_ids)   # -> fields for the Weights message
    scores.observe(rollout_msg)                                  # each piece that comes back
    scores.close(net)                                            # at the budget: the learner ends the open one
    state = selector.best_state or trainer.state_dict()
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from lanebus.common.config import EvalConfig
from lanebus.common.config.seeds import DEV_SEED
from lanebus.common.envs.factory import action_mask
from lanebus.common.networks import masked_logits

__all__ = ["greedy_return", "BestWeights", "ActorScores", "scored_by", "SELECTION_SEED"]

SELECTION_SEED = DEV_SEED


def scored_by(cfg: EvalConfig, acting: str, max_episode_steps: int | None, updates_per_step: float) -> str:
    """'actors' or 'learner': who plays the selection episodes of a run (``--eval.select-by``).

    'auto' picks actors for an epsilon-greedy (DQN) learner when a scoring's longest episodes take at
    most half the env steps between two scorings (lane switching: 5 x 40 of 1000), so greedy data
    stays a minority of what replay holds; else (CartPole's 500-step episodes, on-policy learners,
    whose batches must come from the behaviour policy) the learner.

    >>> scored_by(EvalConfig(), "epsilon-greedy", 40, 1.0), scored_by(EvalConfig(), "epsilon-greedy", 500, 1.0)
    ('actors', 'learner')
    """
    if cfg.select_by != "auto":
        return cfg.select_by
    if acting != "epsilon-greedy" or not max_episode_steps or cfg.select_every <= 0:
        return "learner"
    between = cfg.select_every / updates_per_step
    return "actors" if max_episode_steps * cfg.select_episodes <= between / 2 else "learner"


@torch.no_grad()
def greedy_return(env, net: torch.nn.Module, seed: int, masked: bool = False) -> float:
    """Return of one episode reset with ``seed``, acting by argmax of ``net``'s outputs (``masked``: among the
    actions the env's mask allows, env.mask_no_ops)."""
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        out = net(torch.as_tensor(np.asarray(obs, np.float32)).unsqueeze(0))[0]
        action = int(masked_logits(out, action_mask(env) if masked else None).argmax().item())
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        done = terminated or truncated
    return total


class BestWeights:
    """The best-scoring weights so far, and when the next scoring is due."""

    def __init__(self, env, cfg: EvalConfig, masked: bool = False):
        self.env, self.cfg, self.masked = env, cfg, masked
        self.best_score = float("-inf")
        self.best_state: dict[str, torch.Tensor] | None = None
        self.best_updates = -1
        self.last_score = float("nan")
        self._next = cfg.select_every
        self.scores = 0

    def due(self, updates: int) -> bool:
        return self.cfg.select_every > 0 and updates >= self._next

    def scheduled(self, updates: int) -> None:
        """A scoring starts now: the next is due ``select_every`` updates later."""
        self._next = updates + self.cfg.select_every

    def offer(self, score: float, updates: int, state: dict[str, torch.Tensor]) -> bool:
        """A finished scoring of the weights ``state`` (after ``updates``); True if it is the new best.

        A tie goes to the later weights: where returns are capped (CartPole's 500) several scorings often
        tie at the cap, and the later weights have trained longer, at the annealed learning rate's lower
        step (in-process CartPole DQN, 10 runs with the learning test's config: in the 9 where scorings tied
        at 500, the first tied weights scored 465.1-500 on 30 other seeds, two of them below 500, and the
        last 500 in all 9).
        """
        self.scores += 1
        self.last_score = float(score)
        if self.last_score >= self.best_score:
            self.best_score, self.best_updates = self.last_score, updates
            self.best_state = {k: v.detach().clone() for k, v in state.items()}
            return True
        return False

    def maybe_score(self, updates: int, net: torch.nn.Module, force: bool = False) -> bool:
        """The learner plays: score ``net`` if a scoring is due (or ``force``); True if it is the new best."""
        if self.cfg.select_every <= 0 or (not self.due(updates) and not force):
            return False
        self.scheduled(updates)
        score = np.mean([self.play(net, k) for k in range(self.cfg.select_episodes)])
        return self.offer(float(score), updates, net.state_dict())

    def play(self, net: torch.nn.Module, k: int) -> float:
        """The return of scoring episode ``k`` (seed SELECTION_SEED + k) with ``net``, greedily."""
        return greedy_return(self.env, net, SELECTION_SEED + k, self.masked)

    def metrics(self) -> dict[str, float]:
        if self.cfg.select_every <= 0:
            return {}
        best = self.best_score if self.best_state is not None else float("nan")  # NaN: not scored yet
        return {"select/last_score": self.last_score, "select/best_score": best,
                "select/best_updates": float(self.best_updates), "select/scores": float(self.scores)}


class _Request:
    def __init__(self, updates: int, version: int, state: dict[str, torch.Tensor], actor: int):
        self.updates, self.version, self.state, self.actor = updates, version, state, actor
        self.returns: dict[int, float] = {}  # scoring episode k -> its return


class ActorScores:
    """The selection scorings actors play for the learner: one open request at a time."""

    def __init__(self, cfg: EvalConfig, best: BestWeights):
        self.cfg, self.best = cfg, best
        self.open: _Request | None = None
        self._turn = 0
        self.requested = self.abandoned = self.ignored = self.late = self.closed_open = 0
        self.closed = False

    def request(self, updates: int, version: int, state: dict[str, torch.Tensor],
                actor_ids: list[int]) -> dict[str, int] | None:
        """If a scoring is due and none is open: open one for these weights (kept as a copy) and return the
        Weights fields that ask the next actor in turn to play it; else None."""
        self._expire(updates)
        if self.closed or self.open is not None or not actor_ids or not self.best.due(updates):
            return None
        actor = sorted(actor_ids)[self._turn % len(actor_ids)]
        self._turn += 1
        self.best.scheduled(updates)
        self.open = _Request(updates, version, {k: v.detach().clone() for k, v in state.items()}, actor)
        self.requested += 1
        return {"score_actor": actor, "score_episodes": self.cfg.select_episodes, "score_seed": SELECTION_SEED}

    def _expire(self, updates: int) -> None:
        if self.open is not None and updates - self.open.updates > 3 * self.cfg.select_every:
            self.open = None  # its actor left, restarted or fell far behind
            self.abandoned += 1

    def observe(self, msg) -> bool:
        """A rollout piece came in. A scoring episode's last piece of the open request records its return;
        the request's last one finishes the scoring. True if that made a new best."""
        k = int(msg.score_episode) - 1
        if k < 0 or not (msg.terminated or msg.truncated):
            return False
        if self.closed:
            self.late += 1  # after the checkpoint: the learner played what was still open itself
            return False
        req = self.open
        if (req is None or msg.actor_id != req.actor or msg.policy_version != req.version
                or k >= self.cfg.select_episodes or k in req.returns):
            self.ignored += 1  # not asked for: an old request's, a duplicate, or out of range
            return False
        req.returns[k] = float(msg.episode_return)
        if len(req.returns) < self.cfg.select_episodes:
            return False
        self.open = None
        return self.best.offer(float(np.mean(list(req.returns.values()))), req.updates, req.state)

    def close(self, net: torch.nn.Module) -> bool:
        """At the budget, before the checkpoint: no more requests, and the learner plays the open request's
        missing episodes itself (``net``: a network of the same shape, left as it is) and offers its score.
        True if that made a new best."""
        self.closed, req, self.open = True, self.open, None
        if req is None:
            return False
        self.closed_open += 1
        player = copy.deepcopy(net)
        player.load_state_dict(req.state)
        for k in range(self.cfg.select_episodes):
            if k not in req.returns:
                req.returns[k] = self.best.play(player, k)
        return self.best.offer(float(np.mean(list(req.returns.values()))), req.updates, req.state)

    def metrics(self) -> dict[str, float]:
        return {"select/requested": float(self.requested), "select/abandoned": float(self.abandoned),
                "select/ignored": float(self.ignored), "select/open": float(self.open is not None),
                "select/late": float(self.late), "select/closed_by_learner": float(self.closed_open)}
