"""The learner role of gradient-free policy search (hill-climbing, ES): generations out, scores in.

The learner announces generation g as seeds (a Generation message), actors send
back one Fitness per candidate, and the algorithm's rule (learner/search/rules.py)
turns the scores into coefficients c: theta_{g+1} = (1 - decay) * theta_g + sum_k c_k eps_k.
Generation g+1 carries c, so every actor rebuilds theta_{g+1} from seeds alone.
A generation closes when every score is in, or when the actors still owing
scores have left the bus or ``search.generation_timeout`` passed.

    summary = SearchLearner(cfg, run_dir).run()
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import torch

from lanebus.common import perturbation
from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus import keys, wire
from lanebus.common.bus.role import Role
from lanebus.common.bus.session import check_fits
from lanebus.common.bus.validation import accepted_actor_ids, max_episode_steps
from lanebus.common.bus.weights import save_checkpoint, to_message
from lanebus.common.config import RunConfig, auto_actor_count
from lanebus.common.config.algorithms import algorithm
from lanebus.common.config.options import to_dict
from lanebus.common.envs.factory import env_spec, make_env
from lanebus.common.networks import policy_network
from lanebus.learner.search.fitness_inbox import FitnessInbox
from lanebus.learner.trainers import search_rule_class

__all__ = ["SearchLearner", "score_arrays"]

log = logging.getLogger("lanebus.learner")


def score_arrays(gen, scores: dict) -> tuple[np.ndarray, np.ndarray | None, float]:
    """F+, F- (None unless antithetic) and the centre's score, NaN where a score is missing."""
    def column(sign):
        return np.array([scores[(k, sign)].episode_return if (k, sign) in scores else np.nan
                         for k in range(gen.population)])

    center = scores[(0, 0)].episode_return if (0, 0) in scores else math.nan
    return column(1), column(-1) if gen.antithetic else None, center


class SearchLearner(Role):
    role = "learner"

    def __init__(self, cfg: RunConfig, run_dir: str | Path):
        super().__init__(cfg, 0)
        self.folder = RunFolder(Path(run_dir))
        self.sc = cfg.search
        self.rule = search_rule_class(cfg.algo)(cfg.search)
        self.alive: set[int] = set()
        self.seen: set[int] = set()
        self.absent_logged: set[int] = set()
        self.generations = self.missing = self.short_generations = self.timeouts = 0
        self.last: dict[str, float] = {}
        self.finished = False
        self.gen = None
        self.opened = 0.0
        self.current_generation = None

    def setup(self) -> None:
        self.folder.root.mkdir(parents=True, exist_ok=True)
        env = make_env(self.cfg.env, seed=self.cfg.seed)
        obs_shape, n_actions = env_spec(env)
        episode_steps = max_episode_steps(env)
        env.close()
        torch.manual_seed(self.cfg.seed)
        self.net = policy_network(obs_shape, n_actions, self.sc.hidden)
        self.theta = perturbation.flatten(self.net)
        self.n_actors = auto_actor_count(self.cfg.actors)
        self.inbox = FitnessInbox(accepted_actor_ids(self.cfg), self.sc.episodes_per_candidate * episode_steps)
        self.current_weights = self._weights_message(0)
        check_fits(self.cfg.bus, self.current_weights.ByteSize(), "the weights message")

    def declare(self) -> None:
        run, bus = self.cfg.run, self.bus
        self.weights_pub = bus.publisher(keys.weights(run))
        self.generation_pub = bus.publisher(keys.generation(run))
        self.status_pub = bus.publisher(keys.status(run))
        bus.serve(keys.weights(run), lambda: self.current_weights)
        bus.serve(keys.generation(run), lambda: self.current_generation)  # late joiners: where we are
        bus.subscribe(keys.all_fitness(run), "Fitness", self.inbox.on_message)
        bus.watch_alive(keys.all_alive(run), self._on_alive)

    def _on_alive(self, key: str, is_alive: bool) -> None:
        role, ident = keys.alive_role(key)
        if role == "actor":
            if is_alive and ident in self.seen:
                self.inbox.restarted(ident)
            (self.alive.add if is_alive else self.alive.discard)(ident)
            self.seen.add(ident)

    def _weights_message(self, version: int) -> wire.Weights:
        perturbation.load_flat(self.net, self.theta)
        return to_message(self.net.state_dict(), version, self.cfg.algo, self.generations)

    def metrics(self) -> dict[str, float]:
        got = self.inbox.stats()
        return {
            **self.last, **self.rule.metrics(), "learner/env_steps": got["env_steps"],
            "learner/episodes": got["received"] * self.sc.episodes_per_candidate,
            "learner/steps_per_s": got["env_steps"] / self.elapsed, "learner/updates": self.generations,
            "learner/updates_per_s": self.generations / self.elapsed, "policy/version": self.generations,
            "search/fitness_received": got["received"], "search/stale_fitness": got["stale"],
            "search/duplicate_fitness": got["duplicate"], "search/seq_gaps": got["seq_gaps"],
            "search/out_of_order": got["out_of_order"], "search/missing_fitness": self.missing,
            "search/short_generations": self.short_generations, "search/timeouts": self.timeouts,
            "search/theta_norm": float(self.theta.norm()), "search/actors_alive": len(self.alive),
        }

    def announce_generation(self, g: int, prev_seed: int, prev_coefficients, prev_decay: float) -> None:
        sc = self.sc
        gen = wire.Generation(
            generation=g, base_seed=perturbation.generation_seed(self.cfg.seed, g, sc.population),
            population=sc.population, sigma=sc.sigma, antithetic=sc.antithetic, actors=self.n_actors,
            episodes_per_candidate=sc.episodes_per_candidate, evaluate_center=algorithm(self.cfg.algo).scores_center,
            prev_base_seed=prev_seed, prev_coefficients=list(prev_coefficients), prev_decay=prev_decay,
            wall_time=time.time())
        self.current_weights = self._weights_message(g)  # before the announcement: a joiner must find theta_g
        self.current_generation = self.gen = gen
        self.inbox.open(gen)
        self.generation_pub.put(wire.encode(gen))
        self.opened = time.monotonic()

    def _waiting_for(self, actor: int) -> bool:
        """Alive, or not seen yet while the run may still be starting up."""
        return actor in self.alive or (actor not in self.seen and self.elapsed < self.sc.generation_timeout)

    def _close(self, scores: dict) -> tuple[list[float], float]:
        """The coefficients and decay of the move out of the open generation, as float32 values."""
        f_plus, f_minus, center = score_arrays(self.gen, scores)
        returns = [m.episode_return for m in scores.values()]
        self.last.update({"charts/mean_return": float(np.mean(returns)), "charts/max_return": float(np.max(returns)),
                          "charts/crash_rate": float(np.mean([m.crashed for m in scores.values()])),
                          "search/generation_s": time.monotonic() - self.opened})
        coefficients, decay = self.rule.step(f_plus, f_minus, center)
        # the wire holds float32: the learner moves by exactly what the actors will read
        return np.asarray(coefficients, np.float32).tolist(), float(np.float32(decay))

    def _note_short(self, scores: dict, outstanding: set[int], timed_out: bool) -> None:
        self.missing += len(perturbation.items(self.gen)) - len(scores)
        self.short_generations += 1
        self.timeouts += int(timed_out)
        if timed_out or not outstanding <= self.absent_logged:
            log.warning("learner: generation %d closes without the scores of actor(s) %s (%s); further short "
                        "generations are counted only", self.gen.generation, sorted(outstanding),
                        f"none within {self.sc.generation_timeout:.0f} s" if timed_out else "not on the bus")
            self.absent_logged.update(outstanding)

    def _reach_budget(self) -> None:
        """The budget is spent: the final theta goes out (the archive ends with it), checkpoint, FINISHED."""
        self.finished = True
        version = self.generations
        self.inbox.open(None)
        self.current_weights = self._weights_message(version)  # also loads theta into net
        self.weights_pub.put(wire.encode(self.current_weights))
        save_checkpoint(self.folder.checkpoint, self.net.state_dict(),
                        {"algo": self.cfg.algo, "version": version, "updates": version,
                         "env_steps": self.inbox.stats()["env_steps"], "config": to_dict(self.cfg)})
        self.status_pub.put(wire.encode(wire.Control(
            command=wire.Control.FINISHED, wall_time=time.time(),
            reason=f"budget of {self.cfg.steps} env steps reached after {version} generations")))

    def _advance(self) -> None:
        """Close the open generation when it is complete (or cannot complete), or re-announce a silent one."""
        gen, scores = self.gen, self.inbox.scores()
        outstanding = {perturbation.owner(gen, *i) for i in perturbation.items(gen) if i not in scores}
        timed_out = time.monotonic() - self.opened > self.sc.generation_timeout
        if outstanding and not scores and timed_out:  # nothing to learn from: say so, ask again
            log.warning("learner: no scores for generation %d in %.0f s (actors alive: %s); announcing it again",
                        gen.generation, self.sc.generation_timeout, sorted(self.alive))
            self.timeouts += 1
            self.announce_generation(gen.generation, gen.prev_base_seed, gen.prev_coefficients, gen.prev_decay)
        elif not outstanding or (scores and (timed_out or not any(map(self._waiting_for, outstanding)))):
            if outstanding:  # an actor left or hangs: move on with the scores we have
                self._note_short(scores, outstanding, timed_out)
            coefficients, decay = self._close(scores)
            self.theta = perturbation.advance(self.theta, gen.base_seed, coefficients, decay)
            self.generations = gen.generation + 1
            if self.inbox.stats()["env_steps"] >= self.cfg.steps:
                self._reach_budget()
            else:
                self.announce_generation(gen.generation + 1, gen.base_seed, coefficients, decay)
        else:
            self.inbox.wait(0.01)

    def loop(self) -> None:
        self.weights_pub.put(wire.encode(self.current_weights))
        self.announce_generation(0, 0, [], 0.0)
        while not self.stop.is_set():
            if self.finished:
                self.stop.wait(0.05)
            else:
                self._advance()
            self.tick()

    def finish(self) -> dict:
        summary = self.publish_metrics(final=True)
        summary["learner/finished"] = float(self.finished)
        return summary
