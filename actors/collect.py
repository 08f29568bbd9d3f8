"""The actor of `lanebus collect`: a fixed policy drives, only so the recorder archives what happens.

The policy is a reference from the evaluation table (the rule-based expert, random, a constant
one) or a checkpoint's greedy policy (built from the checkpoint's own config), optionally mixed
with uniformly random actions (``collect.epsilon``). Nothing is learned: it takes no weights from
the bus; the learner role only counts the rollouts and its credit stops the actors at the budget.

    run_collect_actor(cfg, actor_id=0)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lanebus.actors.rollout.loop import Actor
from lanebus.actors.actor_role import ActorRole
from lanebus.actors.evaluation.evaluate import policy_by_name
from lanebus.actors.rollout.role import CreditGate
from lanebus.common.bus import keys, wire
from lanebus.common.config.algorithms import unroll
from lanebus.common.config import RunConfig, auto_actor_count
from lanebus.common.envs.factory import env_spec, make_env
from lanebus.common.config.options import from_dict
from lanebus.common.bus.weights import load_checkpoint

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


class CollectActor(ActorRole):
    stop_when_gone = frozenset({"launcher"})

    def __init__(self, cfg: RunConfig, actor_id: int):
        super().__init__(cfg, actor_id)
        self.gate = CreditGate(actor_id, auto_actor_count(cfg.actors))
        self.actor: Actor | None = None
        self.rollouts_published = self.episodes = 0

    def setup(self) -> None:
        cfg, c = self.cfg, self.cfg.collect
        seed = cfg.seed + 1000 * (self.ident + 1)
        self.env = make_env(cfg.env, seed=seed)
        policy_cfg = cfg
        if c.policy == "trained":  # the network as the checkpoint's run built it
            policy_cfg = from_dict(RunConfig, load_checkpoint(c.checkpoint)[1].get("config", {}))
            policy_cfg = dataclasses.replace(policy_cfg, env=cfg.env)
        base = policy_by_name(c.policy, self.env, policy_cfg, c.checkpoint or None, seed)
        self.policy = EpsilonMix(base, env_spec(self.env)[1], c.epsilon, seed + 1)

    def declare(self) -> None:
        run = self.cfg.run
        self.bus.subscribe(keys.credit(run), "Credit", lambda _k, m: self.gate.offer(m))
        self.rollout_pub = self.bus.publisher(keys.rollout(run, self.ident))

    def _send(self, msg) -> None:
        self.gate.sent(int(msg.rewards.shape[0]))
        self.rollout_pub.put(wire.encode(msg))
        self.rollouts_published += 1

    def _on_episode(self, ep) -> None:
        self.episodes += 1
        self.publish_metrics({"charts/episodic_return": ep.episode_return, "charts/episodic_length": ep.length,
                              "charts/crashed": float(ep.crashed)})

    def metrics(self) -> dict[str, float]:
        steps = self.actor.env_steps if self.actor is not None else 0
        return {"actor/rollouts_published": self.rollouts_published, "actor/episodes": self.episodes,
                "actor/env_steps": steps, "actor/steps_per_s": steps / self.elapsed,
                "actor/credit_wait_s": self.gate.waited_s}

    def loop(self) -> None:
        self.actor = Actor(self.env, self.policy, self._send, None, actor_id=self.ident, unroll=unroll(self.cfg),
                           on_episode=self._on_episode)
        while not self.stop.is_set():
            if self.actor.at_piece_start:
                self.gate.wait(self.stop)
                if self.stop.is_set():
                    break
            self.actor.step()
            self.tick()
