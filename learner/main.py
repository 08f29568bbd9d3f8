"""The learner role: ingest -> trainer -> versioned weights, credits, metrics, checkpoint.

It answers weight queries (late joiners get the current weights at once),
broadcasts weights whenever the trainer's version bumps, publishes credits so
actors wait instead of flooding it, and at the env-step budget writes a
checkpoint and announces FINISHED; it keeps draining until STOP so every
rollout an actor sent is counted.

    summary = run_learner(cfg, run_dir)
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from pathlib import Path

from common import keys, wire
from common.bus import Bus, stop_because
from common.config import SEARCH_ALGOS, RunConfig
from common.envs import env_spec, make_env
from common.networks import set_single_thread
from common.options import to_dict
from common.weights import save_checkpoint, to_message
from common.run_folder import RunFolder
from learner.algorithm import make_trainer
from learner.ingest import RolloutIngest
from learner.selection import BestWeights

__all__ = ["run_learner"]

log = logging.getLogger("lanebus.learner")


def run_learner(cfg: RunConfig, run_dir: str | Path, metrics_period: float = 0.5) -> dict:
    if cfg.algo in SEARCH_ALGOS:  # gradient-free search has its own loop: generations, not rollouts
        from learner.search import run_search_learner

        return run_search_learner(cfg, run_dir, metrics_period)
    set_single_thread()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    env = make_env(cfg.env, seed=cfg.seed)
    obs_shape, n_actions = env_spec(env)
    trainer = make_trainer(cfg, obs_shape, n_actions)
    selector = BestWeights(env, cfg.eval)
    ingest = RolloutIngest(obs_shape)
    stop = threading.Event()
    recent_returns: deque[float] = deque(maxlen=20)
    recent_crashes: deque[float] = deque(maxlen=20)
    counts = {"env_steps": 0, "episodes": 0, "weights_published": 0, "lag_sum": 0, "lag_max": 0}

    def on_control(_key, msg):
        if msg.command == wire.Control.STOP:
            stop.set()

    with Bus(cfg.bus, cfg.run, "learner", 0, token=False) as bus:
        weights_pub = bus.publisher(keys.weights(cfg.run))
        credit_pub = bus.publisher(keys.credit(cfg.run))
        control_pub = bus.publisher(keys.control(cfg.run))
        metrics_pub = bus.publisher(keys.metrics(cfg.run, "learner", 0))
        current = {"weights": to_message(trainer.state_dict(), trainer.version, trainer.algo, 0)}
        bus.serve(keys.weights(cfg.run), lambda: current["weights"])
        bus.subscribe(keys.control(cfg.run), "Control", on_control)
        bus.when_gone({"launcher"}, lambda role, _ident: stop_because(stop, f"the {role} left the bus; stopping"))
        bus.subscribe(keys.rollouts(cfg.run), "Rollout", ingest.on_message)
        bus.announce()  # only now: an actor that sees the learner alive may publish rollouts

        def publish_weights():
            msg = to_message(trainer.state_dict(), trainer.version, trainer.algo, trainer.updates)
            current["weights"] = msg
            weights_pub.put(wire.encode(msg))
            counts["weights_published"] += 1

        credit_state = {"sent": (-1, -1), "at": 0.0}

        def publish_credit(force: bool = False):
            """Tell actors what the learner has and accepts, when that changed (at most every 20 ms)."""
            state = (trainer.insert_limit(), counts["env_steps"])
            if force or (state != credit_state["sent"] and time.monotonic() - credit_state["at"] > 0.02):
                credit_state["sent"], credit_state["at"] = state, time.monotonic()
                credit_pub.put(wire.encode(wire.Credit(insert_limit=state[0], inserted=state[1],
                                                       wall_time=time.time())))

        start = time.monotonic()

        def metrics(final: bool = False) -> dict[str, float]:
            elapsed = max(time.monotonic() - start, 1e-9)
            ingested = ingest.stats()
            pieces = max(ingested["ingest/rollouts"], 1.0)
            values = {
                **trainer.metrics(), **ingested, **selector.metrics(),
                "learner/env_steps": counts["env_steps"], "learner/episodes": counts["episodes"],
                "learner/steps_per_s": counts["env_steps"] / elapsed, "learner/updates": trainer.updates,
                "learner/updates_per_s": trainer.updates / elapsed, "policy/version": trainer.version,
                "policy/lag_mean": counts["lag_sum"] / pieces, "policy/lag_max": counts["lag_max"],
                "learner/weights_published": counts["weights_published"], "bus/dropped": bus.drops.total,
                **{f"bus/dropped/{k}": float(v) for k, v in bus.drops.counts.items()},
            }
            if recent_returns:
                values["charts/mean_return"] = sum(recent_returns) / len(recent_returns)
                values["charts/crash_rate"] = sum(recent_crashes) / len(recent_crashes)
            if final:
                values["learner/final"] = 1.0
            metrics_pub.put(wire.encode(wire.Metrics(role="learner", id=0, wall_time=time.time(), values=values)))
            return values

        publish_weights()
        publish_credit(force=True)
        finished, last_metrics = False, 0.0
        while not stop.is_set():
            for msg, arrays in ingest.drain(timeout=0.005):
                counts["env_steps"] += len(arrays["actions"])
                lag = trainer.version - msg.policy_version
                counts["lag_sum"] += lag
                counts["lag_max"] = max(counts["lag_max"], lag)
                if msg.terminated or msg.truncated:
                    counts["episodes"] += 1
                    recent_returns.append(msg.episode_return)
                    recent_crashes.append(float(msg.crashed))
                trainer.observe(msg, arrays)
            if not finished:
                publish_credit()  # before a possibly long update: actors must not run on an old credit
                version = trainer.version
                trainer.train(max_updates=64)
                if trainer.version != version:
                    publish_weights()  # weights before credit, so released actors act with them
                publish_credit()
                if selector.maybe_score(trainer.updates, trainer.network):
                    log.info("new best greedy score %.2f after %d updates", selector.best_score, trainer.updates)
                if counts["env_steps"] >= cfg.steps:
                    finished = True
                    publish_weights()
                    selector.maybe_score(trainer.updates, trainer.network, force=True)  # the last weights compete too
                    best = selector.best_state is not None
                    save_checkpoint(RunFolder(run_dir).checkpoint, selector.best_state if best else trainer.state_dict(),
                                    {"algo": trainer.algo, "version": trainer.version, "updates": trainer.updates,
                                     "env_steps": counts["env_steps"], "config": to_dict(cfg),
                                     "selected": "best" if best else "final",
                                     "selected_updates": selector.best_updates if best else trainer.updates})
                    control_pub.put(wire.encode(wire.Control(command=wire.Control.FINISHED, wall_time=time.time(),
                                                             reason=f"budget of {cfg.steps} env steps reached")))
            if time.monotonic() - last_metrics > metrics_period:
                last_metrics = time.monotonic()
                metrics()
        summary = metrics(final=True)
        summary["learner/finished"] = float(finished)
    env.close()
    RunFolder(run_dir).learner_summary.write_text(json.dumps(summary, indent=2, sort_keys=True))
    return summary
