"""The actor role: an :class:`~actors.actor.Actor` wired to the bus.

Receives weights (the learner's queryable at start, broadcasts after), waits
on the learner's credit when it runs ahead, publishes rollouts and per-episode
metrics, and exits on STOP/FINISHED or when the learner's liveliness goes.

    run_actor(RunConfig(env=EnvConfig(id="CartPole-v1")), actor_id=0)
"""

from __future__ import annotations

import logging
import threading
import time

from actors.actor import Actor, EpisodeStats
from actors.exploration import epsilon_schedule
from actors.lifecycle import stop_signal
from actors.policies import behaviour_policy, unroll_for
from common import keys, wire
from common.bus import Bus
from common.config import SEARCH_ALGOS, RunConfig, auto_actor_count
from common.envs import env_spec, make_env
from common.networks import set_single_thread

__all__ = ["run_actor", "LatestWeights", "CreditGate"]

log = logging.getLogger("lanebus.actor")


class LatestWeights:
    """Keeps the newest Weights message seen (by version)."""

    def __init__(self):
        self._msg = None
        self._lock = threading.Lock()
        self.received = 0

    def offer(self, msg) -> None:
        with self._lock:
            self.received += 1
            if self._msg is None or msg.version > self._msg.version:
                self._msg = msg

    def latest(self):
        with self._lock:
            return self._msg


class CreditGate:
    """Blocks an actor while the learner has accepted all the env steps it can use for now.

    The learner's last Credit says how many steps it had and how many it accepts; the
    steps this actor sent since that message count against the limit too, so an actor
    never outruns a learner that is busy with a long update.
    """

    def __init__(self):
        self._credit = None
        self._since = 0
        self._cond = threading.Condition()
        self.waited_s = 0.0

    def offer(self, credit) -> None:
        with self._cond:
            self._credit, self._since = credit, 0
            self._cond.notify_all()

    def sent(self, steps: int) -> None:
        with self._cond:
            self._since += steps

    def _blocked(self) -> bool:
        c = self._credit
        return c is not None and c.insert_limit > 0 and c.inserted + self._since >= c.insert_limit

    def wait(self, stop: threading.Event, poll: float = 0.05) -> None:
        start = time.monotonic()
        with self._cond:
            while not stop.is_set() and self._blocked():
                self._cond.wait(poll)
        self.waited_s += time.monotonic() - start


def run_actor(cfg: RunConfig, actor_id: int, weights_timeout: float = 60.0) -> dict:
    """Act until told to stop; returns the final counters (also published as metrics)."""
    if cfg.algo in SEARCH_ALGOS:  # gradient-free search: seeds in, returns out, no rollouts
        from actors.search import run_search_actor

        return run_search_actor(cfg, actor_id, weights_timeout)
    set_single_thread()
    n_actors = auto_actor_count(cfg.actors)
    seed = cfg.seed + 1000 * (actor_id + 1)
    env = make_env(cfg.env, seed=seed)
    obs_shape, n_actions = env_spec(env)
    policy = behaviour_policy(cfg, obs_shape, n_actions,
                              epsilon_schedule(actor_id, n_actors, cfg.dqn, cfg.steps // n_actors), seed)
    weights, gate = LatestWeights(), CreditGate()

    with Bus(cfg.bus, cfg.run, "actor", actor_id) as bus:
        stop = stop_signal(bus, cfg.run, actor_id)
        bus.subscribe(keys.weights(cfg.run), "Weights", lambda _k, m: weights.offer(m))
        bus.subscribe(keys.credit(cfg.run), "Credit", lambda _k, m: gate.offer(m))
        rollout_pub = bus.publisher(keys.rollout(cfg.run, actor_id))
        metrics_pub = bus.publisher(keys.metrics(cfg.run, "actor", actor_id))
        counters = {"actor/rollouts_published": 0, "actor/episodes": 0}

        deadline = time.monotonic() + weights_timeout
        while weights.latest() is None and not stop.is_set():  # a late joiner asks the learner's queryable
            answer = bus.query(keys.weights(cfg.run), "Weights", timeout=1.0)
            if answer is not None:
                weights.offer(answer)
            elif time.monotonic() > deadline:
                raise TimeoutError(f"actor {actor_id}: no weights from the learner on "
                                   f"{keys.weights(cfg.run)} within {weights_timeout:.0f} s")

        start = time.monotonic()

        def metrics(extra: dict) -> None:
            elapsed = max(time.monotonic() - start, 1e-9)
            values = {**counters, **extra, "actor/env_steps": actor.env_steps,
                      "actor/steps_per_s": actor.env_steps / elapsed, "policy/version": policy.version,
                      **({"actor/epsilon": float(policy.epsilon(policy.steps))} if hasattr(policy, "epsilon") else {}),
                      "actor/credit_wait_s": gate.waited_s,
                      "actor/weights_received": weights.received, "bus/dropped": bus.drops.total}
            metrics_pub.put(wire.encode(wire.Metrics(role="actor", id=actor_id, wall_time=time.time(),
                                                     values=values)))

        def send(msg):
            gate.sent(int(msg.rewards.shape[0]))
            rollout_pub.put(wire.encode(msg))
            counters["actor/rollouts_published"] += 1

        def on_episode(ep: EpisodeStats):
            counters["actor/episodes"] += 1
            metrics({"charts/episodic_return": ep.episode_return, "charts/episodic_length": ep.length,
                     "charts/crashed": float(ep.crashed)})

        actor = Actor(env, policy, send, weights, actor_id=actor_id, unroll=unroll_for(cfg), on_episode=on_episode)
        while not stop.is_set():
            if actor.at_piece_start:  # pieces are atomic: a whole episode is never split by a wait
                gate.wait(stop)
                if stop.is_set():
                    break
            actor.step()
        metrics({"actor/final": 1.0})
        env.close()
        return {**counters, "actor/env_steps": actor.env_steps}
