"""The search actor: rebuilds theta from seeds, scores its share of each generation, reports scalars.

It asks the learner's queryables for the current theta (Weights) and generation
once, then follows Generation messages: each one carries the previous
generation's coefficients, so theta_{g+1} is rebuilt locally from seeds
(common/perturbation.py); only when it missed a generation does it ask for the
full theta again. Every candidate of a generation plays the same env seeds
(common random numbers), and each score goes out as one Fitness message.

    SearchActor(RunConfig(algo="es", env=EnvConfig(id="CartPole-v1")), actor_id=0).run()
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import torch

from lanebus.actors.actor_role import ActorRole, fetch_weights
from lanebus.actors.evaluation.evaluate import play_episode
from lanebus.actors.rollout.policies import EnvMasked, behaviour_policy
from lanebus.common import perturbation
from lanebus.common.bus import keys, wire
from lanebus.common.bus.validation import check_generation, check_weights, version_ceiling
from lanebus.common.config import RunConfig, auto_actor_count
from lanebus.common.config.algorithms import algorithm
from lanebus.common.config.seeds import actor_seed
from lanebus.common.envs.factory import env_spec, make_env

__all__ = ["SearchActor", "LatestGeneration", "score"]

log = logging.getLogger("lanebus.actor")


class LatestGeneration:
    """Keeps the newest Generation message seen (by number) and wakes whoever waits for a newer one.

    With ``check`` (a function of the message and the newest number seen that raises WireError),
    a generation that does not match the run is refused; the Bus counts it.
    """

    def __init__(self, check=None):
        self._msg = None
        self._cond = threading.Condition()
        self.check = check

    def offer(self, msg) -> None:
        if self.check is not None:
            self.check(msg, self.newest())
        with self._cond:
            if self._msg is None or msg.generation > self._msg.generation:
                self._msg = msg
                self._cond.notify_all()

    def newest(self) -> int:
        with self._cond:
            return -1 if self._msg is None else int(self._msg.generation)

    def wait_newer(self, than: int, timeout: float):
        """The newest message if its generation is above ``than`` (waiting up to ``timeout``), else None."""
        with self._cond:
            self._cond.wait_for(lambda: self._msg is not None and self._msg.generation > than, timeout)
            return self._msg if self._msg is not None and self._msg.generation > than else None


def score(env, policy, seeds: list[int]) -> tuple[float, int, bool]:
    """Mean return of ``policy`` over one episode per reset seed, the steps taken, and whether any crashed."""
    played = [play_episode(env, policy, seed) for seed in seeds]
    return float(np.mean([p.ret for p in played])), sum(p.length for p in played), any(p.crashed for p in played)


class SearchActor(ActorRole):
    """Scores its share of each generation's candidates and publishes one Fitness per candidate."""

    def __init__(self, cfg: RunConfig, actor_id: int, weights_timeout: float = 60.0):
        super().__init__(cfg, actor_id, weights_timeout)
        self.generations = LatestGeneration(self._check_generation)
        self.theta = None
        self.version = -1  # the generation theta belongs to
        self.seq = 0
        self.fitness_published = self.episodes = self.env_steps = self.generations_done = 0
        self.skipped_generations = self.weights_queries = 0

    def setup(self) -> None:
        cfg = self.cfg
        self.env = make_env(cfg.env, seed=actor_seed(cfg.seed, self.ident))
        obs_shape, n_actions = env_spec(self.env)
        self.policy = behaviour_policy(cfg, obs_shape, n_actions, seed=cfg.seed + self.ident, greedy=True)
        self.player = EnvMasked(self.policy, self.env) if cfg.env.mask_no_ops else self.policy
        self.reference = {k: tuple(v.shape) for k, v in self.policy.net.state_dict().items()}
        sc, alg = cfg.search, algorithm(cfg.algo)
        self.expected = {"population": sc.population, "sigma": float(np.float32(sc.sigma)),
                         "antithetic": sc.antithetic, "actors": auto_actor_count(cfg.actors),
                         "episodes_per_candidate": sc.episodes_per_candidate,
                         "evaluate_center": alg.scores_center}

    def _check_generation(self, msg, newest: int) -> None:
        g, population = int(msg.generation), self.cfg.search.population
        check_generation(msg, self.expected, perturbation.generation_seed(self.cfg.seed, g, population),
                         perturbation.generation_seed(self.cfg.seed, g - 1, population) if g > 0 else 0, newest)

    def declare(self) -> None:
        run, bus = self.cfg.run, self.bus
        bus.subscribe(keys.generation(run), "Generation", lambda _k, m: self.generations.offer(m))
        self.fitness_pub = bus.publisher(keys.fitness(run, self.ident))

    def metrics(self) -> dict[str, float]:
        return {"actor/fitness_published": self.fitness_published, "actor/episodes": self.episodes,
                "actor/env_steps": self.env_steps, "actor/generations": self.generations_done,
                "actor/skipped_generations": self.skipped_generations, "actor/weights_queries": self.weights_queries,
                "actor/steps_per_s": self.env_steps / self.elapsed, "policy/version": self.version}

    def _fetch_theta(self, within: float, required: bool) -> bool:
        """The learner's current theta from its queryable; False if it did not answer."""
        self.weights_queries += 1
        held = self.version if self.version >= 0 else None  # the version rule of broadcast weights, from it
        answer = fetch_weights(self.bus, keys.weights(self.cfg.run), self.stop, within, required=required,
                               check=lambda m: self._check_answer(m, held))
        if answer is None:
            return False
        self.policy.load(answer)  # checks names and shapes against our network
        self.theta, self.version = torch.from_numpy(self.policy.net.flat()), int(answer.version)
        return True

    def _check_answer(self, msg, held: int | None) -> None:
        """WireError unless the learner's answer fits the network and the run, at a version no older than the
        one held and at most MAX_VERSION_STEP past it (or, holding none, one the run's budget can reach)."""
        if held is not None and msg.version < held:
            raise wire.WireError("old_version", f"version {msg.version}; this actor holds {held}")
        check_weights(msg, self.reference, held, self.cfg.algo, ceiling=version_ceiling(self.cfg))

    def _follow(self, gen) -> bool:
        """Bring theta to ``gen.generation``: from seeds if we hold the one before, else by asking."""
        g = int(gen.generation)
        if self.version == g - 1:
            self.theta = perturbation.advance(self.theta, gen.prev_base_seed, gen.prev_coefficients, gen.prev_decay)
            self.version = g
        elif self.version != g:
            self._fetch_theta(within=1.0, required=False)
            if self.version == g - 1:  # the learner had not moved on yet
                return self._follow(gen)
        return self.version == g

    def _play(self, gen) -> list[float]:
        """Score this actor's candidates of ``gen``; stops early when the learner moves on."""
        done = int(gen.generation)
        seeds = perturbation.env_seeds(self.cfg.seed, done, gen.episodes_per_candidate)
        mine, returns = perturbation.assigned(gen, self.ident), []
        if not mine and self.ident >= gen.actors and not self.generations_done:
            log.warning("actor %d: the learner shares generations among actors 0..%d only; this one idles",
                        self.ident, gen.actors - 1)
        for k, sign in mine:
            if self.stop.is_set() or self.generations.newest() > done:  # the learner moved on: stale scores
                break
            self.policy.net.load_flat(perturbation.candidate(self.theta, gen.base_seed + k, sign, gen.sigma).numpy())
            ret, steps, any_crash = score(self.env, self.player, seeds)
            self.fitness_pub.put(wire.encode(wire.Fitness(
                actor_id=self.ident, generation=done, perturbation=k, sign=sign, episode_return=ret,
                env_steps=steps, seq=self.seq, wall_time=time.time(), crashed=any_crash)))
            self.seq += 1
            returns.append(ret)
            self.fitness_published += 1
            self.episodes += len(seeds)
            self.env_steps += steps
        return returns

    def loop(self) -> None:
        if not self._fetch_theta(self.weights_timeout, required=True):  # stopped while waiting
            return
        answer = self.bus.query(keys.generation(self.cfg.run), "Generation", timeout=1.0)
        if answer is not None:
            try:
                self.generations.offer(answer)
            except wire.WireError as exc:
                self.bus.drops.drop(exc.kind, keys.generation(self.cfg.run), str(exc))
        done = -1
        while not self.stop.is_set():
            gen = self.generations.wait_newer(done, timeout=0.1)
            if gen is None:
                continue
            done = int(gen.generation)
            if not self._follow(gen):  # we are ahead of this announcement (or the learner is unreachable): skip
                self.skipped_generations += 1
                continue
            returns = self._play(gen)
            self.generations_done += 1
            self.publish_metrics({"charts/episodic_return": float(np.mean(returns))} if returns else {})
