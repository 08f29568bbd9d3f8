"""The actor of `lanebus collect`: a fixed policy drives, only so the recorder archives what happens.

The policy is a reference from the evaluation table (the rule-based expert, random, a constant
one) or a checkpoint's greedy policy (built from the checkpoint's own config), optionally mixed
with uniformly random actions (``collect.epsilon``). Nothing is learned: it takes no weights from
the bus; the learner role only counts the rollouts and its credit stops the actors at the budget.

    CollectActor(cfg, actor_id=0).run()
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lanebus.actors.evaluation.evaluate import policy_by_name
from lanebus.actors.rollout.loop import Actor
from lanebus.actors.rollout.role import CreditedActor
from lanebus.common.bus import keys
from lanebus.common.bus.weights import load_checkpoint
from lanebus.common.config import RunConfig
from lanebus.common.config.algorithms import unroll
from lanebus.common.config.options import from_dict
from lanebus.common.config.seeds import actor_seed
from lanebus.common.envs.factory import env_spec, make_env

__all__ = ["CollectActor", "EpsilonMix"]


class EpsilonMix:
    """With probability ``epsilon`` a uniformly random action, else the (deterministic) base policy's; the
    log-probability is that of the mixture."""

    def __init__(self, base, n_actions: int, epsilon: float, seed: int):
        self.base, self.n, self.epsilon = base, n_actions, epsilon
        self.rng = np.random.default_rng(seed)
        self.version = max(int(getattr(base, "version", 0)), 0)

    def select_action(self, obs) -> tuple[int, float]:
        greedy, logp = self.base.select_action(obs)
        if self.epsilon <= 0:
            return greedy, logp
        action = int(self.rng.integers(self.n)) if self.rng.random() < self.epsilon else greedy
        p = self.epsilon / self.n + (1.0 - self.epsilon) * (action == greedy)
        return action, math.log(p)


class CollectActor(CreditedActor):
    """Steps one env with a fixed policy and publishes its rollouts under the learner's credit (the sending,
    the episode metrics and the loop are :class:`CreditedActor`'s); it takes no weights."""

    tick_each_step = True  # metrics every metrics_period, not only per episode

    def setup(self) -> None:
        cfg, c = self.cfg, self.cfg.collect
        seed = actor_seed(cfg.seed, self.ident)
        self.env = make_env(cfg.env, seed=seed)
        policy_cfg = cfg
        if c.policy == "trained":  # the network as the checkpoint's run built it
            policy_cfg = from_dict(RunConfig, load_checkpoint(c.checkpoint, arrays=True)[1].get("config", {}))
            policy_cfg = dataclasses.replace(policy_cfg, env=cfg.env)
        base = policy_by_name(c.policy, self.env, policy_cfg, c.checkpoint or None, seed)
        self.policy = EpsilonMix(base, env_spec(self.env)[1], c.epsilon, seed + 1)

    def declare(self) -> None:
        run = self.cfg.run
        self.bus.subscribe(keys.credit(run), "Credit", lambda _k, m: self.gate.offer(m))
        self.rollout_pub = self.bus.publisher(keys.rollout(run, self.ident))

    def start_actor(self) -> Actor:
        return Actor(self.env, self.policy, self._send, None, actor_id=self.ident, unroll=unroll(self.cfg),
                     on_episode=self._on_episode)
