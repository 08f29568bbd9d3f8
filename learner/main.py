"""The learner role: ingest -> trainer -> versioned weights, credits, metrics, checkpoint.

It answers weight queries (late joiners get the current weights at once),
broadcasts weights whenever the trainer's version bumps, publishes credits so
actors wait instead of flooding it, and at the env-step budget writes a
checkpoint and announces FINISHED; it keeps draining until STOP so every
rollout an actor sent is counted. Gradient-free algorithms run
:class:`learner.search.SearchLearner` instead (generations, not rollouts).

    summary = run_learner(cfg, run_dir)
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter, deque
from pathlib import Path

from common import keys, wire
from common.algorithms import algorithm, unroll
from common.config import RunConfig
from common.envs import env_spec, make_env
from common.options import to_dict
from common.role import Role
from common.run_folder import RunFolder
from common.validation import RolloutLimits, max_episode_steps
from common.weights import save_checkpoint, to_message
from learner.algorithm import make_trainer
from learner.ingest import RolloutIngest
from learner.selection import BestWeights

__all__ = ["Learner", "run_learner"]

log = logging.getLogger("lanebus.learner")

CREDIT_REPEAT_S = 0.5  # a credit goes out at least this often, changed or not


class Learner(Role):
    role = "learner"

    def __init__(self, cfg: RunConfig, run_dir: str | Path):
        super().__init__(cfg, 0)
        self.folder = RunFolder(Path(run_dir))
        self.env_steps = self.episodes = self.weights_published = 0
        self.lag_sum = self.lag_max = 0
        self.recent_returns: deque[float] = deque(maxlen=20)
        self.recent_crashes: deque[float] = deque(maxlen=20)
        self.finished = False
        self.env = None  # made in setup()
        self.actors_seen: set[int] = set()
        self.actor_epochs: dict[int, int] = {}
        self.received_steps: Counter[int] = Counter()  # env steps taken in, per actor id
        self.credit_sent, self.credit_at = (-1, -1), 0.0

    def setup(self) -> None:
        self.folder.root.mkdir(parents=True, exist_ok=True)
        self.env = make_env(self.cfg.env, seed=self.cfg.seed)
        obs_shape, n_actions = env_spec(self.env)
        self.trainer = make_trainer(self.cfg, obs_shape, n_actions)
        self.selector = BestWeights(self.env, self.cfg.eval)
        limits = RolloutLimits.for_run(self.cfg, obs_shape, n_actions, max_episode_steps(self.env), unroll(self.cfg))
        self.ingest = RolloutIngest(limits, current_version=lambda: self.trainer.version)
        self.current_weights = self._weights_message()

    def declare(self) -> None:
        run, bus = self.cfg.run, self.bus
        self.weights_pub = bus.publisher(keys.weights(run))
        self.credit_pub = bus.publisher(keys.credit(run))
        self.status_pub = bus.publisher(keys.status(run))
        bus.serve(keys.weights(run), lambda: self.current_weights)
        bus.subscribe(keys.rollouts(run), "Rollout", self.ingest.on_message)
        bus.watch_alive(keys.all_alive(run), self._on_alive)

    def _on_alive(self, key: str, is_alive: bool) -> None:
        role, ident = keys.alive_role(key)
        if role == "actor" and is_alive and ident in self.actors_seen:
            self.ingest.restarted(ident)  # a new process under a known id counts its pieces from 0
        if role == "actor" and is_alive:
            self.actors_seen.add(ident)

    def _weights_message(self):
        t = self.trainer
        return to_message(t.state_dict(), t.version, t.algo, t.updates)

    def publish_weights(self) -> None:
        self.current_weights = self._weights_message()
        self.weights_pub.put(wire.encode(self.current_weights))
        self.weights_published += 1

    def publish_credit(self, force: bool = False) -> None:
        """Tell actors what the learner has and accepts: when that changed (at most every 20 ms), and
        every CREDIT_REPEAT_S regardless, so a lost or forged credit cannot hold actors for long."""
        # after the budget: nothing more is accepted, and actors idle until the launcher's STOP
        state = (max(self.env_steps, 1) if self.finished else self.trainer.insert_limit(), self.env_steps)
        since = time.monotonic() - self.credit_at
        if force or since > CREDIT_REPEAT_S or (state != self.credit_sent and since > 0.02):
            self.credit_sent, self.credit_at = state, time.monotonic()
            self.credit_pub.put(wire.encode(wire.Credit(insert_limit=state[0], inserted=state[1],
                                                        received=dict(self.received_steps), wall_time=time.time())))

    def metrics(self) -> dict[str, float]:
        t, ingested = self.trainer, self.ingest.stats()
        pieces = max(ingested["ingest/rollouts"], 1.0)
        values = {
            **t.metrics(), **ingested, **self.selector.metrics(),
            "learner/env_steps": self.env_steps, "learner/episodes": self.episodes,
            "learner/steps_per_s": self.env_steps / self.elapsed, "learner/updates": t.updates,
            "learner/updates_per_s": t.updates / self.elapsed, "policy/version": t.version,
            "policy/lag_mean": self.lag_sum / pieces, "policy/lag_max": self.lag_max,
            "learner/weights_published": self.weights_published,
        }
        if self.recent_returns:
            values["charts/mean_return"] = sum(self.recent_returns) / len(self.recent_returns)
            values["charts/crash_rate"] = sum(self.recent_crashes) / len(self.recent_crashes)
        return values

    def _take(self, msg, arrays) -> None:
        if self.actor_epochs.get(msg.actor_id) != msg.actor_epoch:  # a new process under this id
            self.actor_epochs[msg.actor_id] = msg.actor_epoch
            self.received_steps[msg.actor_id] = 0  # its credit counts what *it* has in flight
        self.env_steps += len(arrays["actions"])
        self.received_steps[msg.actor_id] += len(arrays["actions"])
        lag = self.trainer.version - msg.policy_version
        self.lag_sum += lag
        self.lag_max = max(self.lag_max, lag)
        if msg.terminated or msg.truncated:
            self.episodes += 1
            self.recent_returns.append(msg.episode_return)
            self.recent_crashes.append(float(msg.crashed))
        self.trainer.observe(msg, arrays)

    def _train_step(self) -> None:
        t = self.trainer
        self.publish_credit()  # before a possibly long update: actors must not run on an old credit
        version = t.version
        t.train(max_updates=64)
        if t.version != version:
            self.publish_weights()  # weights before credit, so released actors act with them
        self.publish_credit()
        if self.selector.maybe_score(t.updates, t.network):
            log.info("new best greedy score %.2f after %d updates", self.selector.best_score, t.updates)
        if self.env_steps >= self.cfg.steps:
            self._reach_budget()

    def _reach_budget(self) -> None:
        """Final weights out, the checkpoint (the best-scoring weights if selection is on), FINISHED."""
        t, sel = self.trainer, self.selector
        self.finished = True
        self.publish_weights()
        sel.maybe_score(t.updates, t.network, force=True)  # the last weights compete too
        best = sel.best_state is not None
        save_checkpoint(self.folder.checkpoint, sel.best_state if best else t.state_dict(),
                        {"algo": t.algo, "version": t.version, "updates": t.updates, "env_steps": self.env_steps,
                         "config": to_dict(self.cfg), "selected": "best" if best else "final",
                         "selected_updates": sel.best_updates if best else t.updates})
        self.status_pub.put(wire.encode(wire.Control(command=wire.Control.FINISHED, wall_time=time.time(),
                                                      reason=f"budget of {self.cfg.steps} env steps reached")))

    def loop(self) -> None:
        self.publish_weights()
        self.publish_credit(force=True)
        while not self.stop.is_set():
            for msg, arrays in self.ingest.drain(timeout=0.005):
                self._take(msg, arrays)
            if not self.finished:
                self._train_step()
            if self.finished:
                self.publish_credit()  # the repeats go on: actors learn of the end from FINISHED
            self.tick()

    def finish(self) -> dict:
        summary = self.publish_metrics(final=True)
        summary["learner/finished"] = float(self.finished)
        return summary

    def teardown(self) -> None:
        if self.env is not None:
            self.env.close()


def run_learner(cfg: RunConfig, run_dir: str | Path) -> dict:
    """Run ``cfg.algo``'s learner role until STOP; writes learner_summary.json and returns it."""
    if algorithm(cfg.algo).search:
        from learner.search import SearchLearner

        role = SearchLearner(cfg, run_dir)
    else:
        role = Learner(cfg, run_dir)
    summary = role.run()
    RunFolder(Path(run_dir)).learner_summary.write_text(json.dumps(summary, indent=2, sort_keys=True))
    return summary
