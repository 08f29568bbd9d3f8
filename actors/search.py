"""The search actor: rebuilds theta from seeds, scores its share of each generation, reports scalars.

It asks the learner's queryables for the current theta (Weights) and generation
once, then follows Generation messages: each one carries the previous
generation's coefficients, so theta_{g+1} is rebuilt locally from seeds
(common/perturbation.py); only when it missed a generation does it ask for the
full theta again. Every candidate of a generation plays the same env seeds
(common random numbers), and each score goes out as one Fitness message.

    run_search_actor(RunConfig(algo="es", env=EnvConfig(id="CartPole-v1")), actor_id=0)
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from actors.evaluate import play_episode
from actors.lifecycle import stop_signal
from actors.policies import behaviour_policy
from common import keys, perturbation, wire
from common.bus import Bus
from common.config import RunConfig
from common.envs import env_spec, make_env
from common.networks import set_single_thread

__all__ = ["run_search_actor", "LatestGeneration", "score"]

log = logging.getLogger("lanebus.actor")


class LatestGeneration:
    """Keeps the newest Generation message seen (by number) and wakes whoever waits for a newer one."""

    def __init__(self):
        self._msg = None
        self._cond = threading.Condition()

    def offer(self, msg) -> None:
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


def run_search_actor(cfg: RunConfig, actor_id: int, weights_timeout: float = 60.0) -> dict:
    """Score candidates until STOP/FINISHED or the learner leaves; returns the final counters."""
    set_single_thread()
    env = make_env(cfg.env, seed=cfg.seed + 1000 * (actor_id + 1))
    obs_shape, n_actions = env_spec(env)
    policy = behaviour_policy(cfg, obs_shape, n_actions, seed=cfg.seed + actor_id, greedy=True)
    generations = LatestGeneration()
    counters = {"actor/fitness_published": 0, "actor/episodes": 0, "actor/env_steps": 0, "actor/generations": 0,
                "actor/skipped_generations": 0, "actor/weights_queries": 0}
    state = {"theta": None, "version": -1}

    with Bus(cfg.bus, cfg.run, "actor", actor_id) as bus:
        stop = stop_signal(bus, cfg.run, actor_id)
        bus.subscribe(keys.generation(cfg.run), "Generation", lambda _k, m: generations.offer(m))
        fitness_pub = bus.publisher(keys.fitness(cfg.run, actor_id))
        metrics_pub = bus.publisher(keys.metrics(cfg.run, "actor", actor_id))

        def fetch_theta() -> bool:
            """The learner's current theta from its queryable; False if it did not answer."""
            counters["actor/weights_queries"] += 1
            answer = bus.query(keys.weights(cfg.run), "Weights", timeout=1.0)
            if answer is None:
                return False
            policy.load(answer)  # checks names and shapes against our network
            state["theta"], state["version"] = perturbation.flatten(policy.net), int(answer.version)
            return True

        def follow(gen) -> bool:
            """Bring theta to ``gen.generation``: from seeds if we hold the one before, else by asking."""
            g = int(gen.generation)
            if state["version"] == g - 1:
                state["theta"] = perturbation.advance(state["theta"], gen.prev_base_seed, gen.prev_coefficients,
                                                      gen.prev_decay)
                state["version"] = g
            elif state["version"] != g:
                fetch_theta()
                if state["version"] == g - 1:  # the learner had not moved on yet
                    return follow(gen)
            return state["version"] == g

        deadline = time.monotonic() + weights_timeout
        while not stop.is_set() and not fetch_theta():  # a late joiner asks the learner's queryable
            if time.monotonic() > deadline:
                raise TimeoutError(f"actor {actor_id}: no weights from the learner on "
                                   f"{keys.weights(cfg.run)} within {weights_timeout:.0f} s")
            stop.wait(0.2)  # no queryable yet: the query returns at once, so do not spin
        answer = bus.query(keys.generation(cfg.run), "Generation", timeout=1.0)
        if answer is not None:
            generations.offer(answer)
        start, seq, done = time.monotonic(), 0, -1

        def metrics(extra: dict) -> None:
            elapsed = max(time.monotonic() - start, 1e-9)
            values = {**counters, **extra, "actor/steps_per_s": counters["actor/env_steps"] / elapsed,
                      "policy/version": state["version"], "bus/dropped": bus.drops.total}
            metrics_pub.put(wire.encode(wire.Metrics(role="actor", id=actor_id, wall_time=time.time(),
                                                     values=values)))

        while not stop.is_set():
            gen = generations.wait_newer(done, timeout=0.1)
            if gen is None:
                continue
            done = int(gen.generation)
            if not follow(gen):  # we are ahead of this announcement (or the learner is unreachable): skip it
                counters["actor/skipped_generations"] += 1
                continue
            seeds = perturbation.env_seeds(cfg.seed, done, gen.episodes_per_candidate)
            mine, returns = perturbation.assigned(gen, actor_id), []
            if not mine and actor_id >= gen.actors and not counters["actor/generations"]:
                log.warning("actor %d: the learner shares generations among actors 0..%d only; this one idles",
                            actor_id, gen.actors - 1)
            for k, sign in mine:
                if stop.is_set() or generations.newest() > done:  # the learner moved on: these scores are stale
                    break
                perturbation.load_flat(policy.net, perturbation.candidate(
                    state["theta"], gen.base_seed + k, sign, gen.sigma))
                ret, steps, any_crash = score(env, policy, seeds)
                fitness_pub.put(wire.encode(wire.Fitness(
                    actor_id=actor_id, generation=done, perturbation=k, sign=sign, episode_return=ret,
                    env_steps=steps, seq=seq, wall_time=time.time(), crashed=any_crash)))
                seq += 1
                returns.append(ret)
                counters["actor/fitness_published"] += 1
                counters["actor/episodes"] += len(seeds)
                counters["actor/env_steps"] += steps
            counters["actor/generations"] += 1
            metrics({"charts/episodic_return": float(np.mean(returns))} if returns else {})
        metrics({"actor/final": 1.0})
        env.close()
        return dict(counters)
