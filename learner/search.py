"""Gradient-free policy search on the learner: ES (Salimans et al. 2017) and hill-climbing.

The learner announces generation g as seeds (a Generation message), actors send
back one Fitness per candidate, and the learner turns the scores into a
coefficient vector c: theta_{g+1} = (1 - decay) * theta_g + sum_k c_k eps_k.
Generation g+1 carries c, so every actor rebuilds theta_{g+1} from seeds alone.
The update rules are pure functions of the scores:

    >>> centered_ranks(np.array([3.0, 1.0, 2.0]))
    array([ 0.5, -0.5,  0. ])
    >>> es_coefficients(np.array([1.0]), np.array([0.0]), lr=0.1, sigma=0.5)
    array([0.2])
    >>> hillclimb_coefficients(np.array([1.0, 5.0]), None, center=2.0, sigma=0.1)
    (array([0. , 0.1]), True)

and :func:`run_search_learner` schedules them: ``run_search_learner(cfg, run_dir)``.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from pathlib import Path

import numpy as np
import torch

from common import keys, perturbation, wire
from common.bus import Bus, stop_because
from common.config import RunConfig, auto_actor_count
from common.envs import env_spec, make_env
from common.networks import policy_network, set_single_thread
from common.options import to_dict
from common.weights import save_checkpoint, to_message
from common.run_folder import RunFolder

__all__ = ["centered_ranks", "es_coefficients", "hillclimb_coefficients", "FitnessInbox", "run_search_learner"]

log = logging.getLogger("lanebus.learner")


def centered_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks of ``x`` scaled to [-0.5, 0.5]; tied values share their mean rank (equal scores, equal weight)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    if x.size < 2:
        return np.zeros_like(x)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(x.size)
    ranks[order] = np.arange(x.size, dtype=np.float64)
    for value in np.unique(x):  # ties: the mean of the ranks they span
        tied = x == value
        ranks[tied] = ranks[tied].mean()
    return ranks / (x.size - 1) - 0.5


def es_coefficients(f_plus: np.ndarray, f_minus: np.ndarray | None, lr: float, sigma: float) -> np.ndarray:
    """ES step alpha/(n*sigma) * w_k along eps_k, from centered ranks of all scores together.

    Antithetic (``f_minus`` given): w_k = rank(F+_k) - rank(F-_k); else w_k = rank(F_k).
    NaN marks a score that never arrived: that k gets 0 and n counts the complete ones.
    """
    f_plus = np.asarray(f_plus, dtype=np.float64)
    ok = ~np.isnan(f_plus)
    if f_minus is not None:
        f_minus = np.asarray(f_minus, dtype=np.float64)
        ok &= ~np.isnan(f_minus)
    coefficients = np.zeros(f_plus.size)
    n = int(ok.sum())
    if n == 0:
        return coefficients
    if f_minus is None:
        w = centered_ranks(f_plus[ok])
    else:
        r = centered_ranks(np.concatenate([f_plus[ok], f_minus[ok]]))
        w = r[:n] - r[n:]
    coefficients[ok] = lr / (n * sigma) * w
    return coefficients


def hillclimb_coefficients(f_plus: np.ndarray, f_minus: np.ndarray | None, center: float,
                           sigma: float) -> tuple[np.ndarray, bool]:
    """Keep the best candidate iff it beats the incumbent: one entry +-sigma at the winner, else all 0.

    Ties go to the incumbent (a move must earn its place), and among candidates to the lowest k, + before -.
    Returns (coefficients, accepted); a missing (NaN) incumbent score means no move.
    """
    f_plus = np.asarray(f_plus, dtype=np.float64)
    coefficients = np.zeros(f_plus.size)
    scores = [(f, k, 1) for k, f in enumerate(f_plus)]
    if f_minus is not None:
        scores += [(f, k, -1) for k, f in enumerate(np.asarray(f_minus, dtype=np.float64))]
    scores = [s for s in scores if not math.isnan(s[0])]
    if not scores or math.isnan(center):
        return coefficients, False
    best, k, sign = max(scores, key=lambda s: (s[0], -s[1], s[2]))
    if best <= center:
        return coefficients, False
    coefficients[k] = sign * sigma
    return coefficients, True


class FitnessInbox:
    """Checks every Fitness against the open generation and keeps the first score of each candidate.

    Zenoh calls :meth:`on_message` on its own thread (via Bus.subscribe, which counts the
    WireErrors it raises); the learner loop reads :meth:`scores` and waits on :meth:`wait`.

        inbox.open(gen)
        bus.subscribe(keys.all_fitness(run), "Fitness", inbox.on_message)
    """

    def __init__(self):
        self._cond = threading.Condition()
        self.gen = None
        self._scores: dict[tuple[int, int], wire.Fitness] = {}
        self._next_seq: dict[int, int] = {}
        self.counts = {"stale": 0, "duplicate": 0, "seq_gaps": 0, "out_of_order": 0, "received": 0,
                       "env_steps": 0}

    def open(self, gen) -> None:
        """Accept scores for ``gen`` from now on (None: accept none, e.g. after the budget)."""
        with self._cond:
            self.gen, self._scores = gen, {}

    def on_message(self, key: str, msg) -> None:
        if key.rsplit("/", 1)[-1] != str(msg.actor_id):
            raise wire.WireError("actor_mismatch", f"actor_id {msg.actor_id} published on {key}")
        if msg.sign not in (-1, 0, 1) or not math.isfinite(msg.episode_return):
            raise wire.WireError("bad_fitness", f"sign {msg.sign}, return {msg.episode_return}")
        with self._cond:
            expected = self._next_seq.get(msg.actor_id, 0)
            if msg.seq > expected:
                self.counts["seq_gaps"] += msg.seq - expected
            elif msg.seq < expected:
                self.counts["out_of_order"] += 1
            self._next_seq[msg.actor_id] = max(expected, msg.seq + 1)
            self.counts["received"] += 1
            self.counts["env_steps"] += msg.env_steps  # spent, even when the score comes too late to use
            gen = self.gen
            if gen is None or msg.generation != gen.generation:
                self.counts["stale"] += 1
                return
            item = (0, 0) if msg.sign == 0 else (int(msg.perturbation), int(msg.sign))
            if item not in perturbation.items(gen):
                raise wire.WireError("bad_fitness", f"candidate {item} is not in generation {gen.generation}")
            if perturbation.owner(gen, *item) != msg.actor_id:
                raise wire.WireError("fitness_mismatch", f"actor {msg.actor_id} scored candidate {item} of "
                                                         f"actor {perturbation.owner(gen, *item)}")
            if item in self._scores:
                self.counts["duplicate"] += 1
                return
            self._scores[item] = msg
            self._cond.notify_all()

    def restarted(self, actor_id: int) -> None:
        """A new process took the actor's id: its sequence numbers start again from 0."""
        with self._cond:
            self._next_seq.pop(actor_id, None)

    def scores(self) -> dict[tuple[int, int], wire.Fitness]:
        with self._cond:
            return dict(self._scores)

    def wait(self, timeout: float) -> None:
        with self._cond:
            self._cond.wait(timeout)

    def stats(self) -> dict[str, int]:
        with self._cond:
            return dict(self.counts)


def _score_arrays(gen, scores: dict) -> tuple[np.ndarray, np.ndarray | None, float]:
    """F+, F- (None unless antithetic) and the centre's score, NaN where a score is missing."""
    def column(sign):
        return np.array([scores[(k, sign)].episode_return if (k, sign) in scores else np.nan
                         for k in range(gen.population)])

    center = scores[(0, 0)].episode_return if (0, 0) in scores else math.nan
    return column(1), column(-1) if gen.antithetic else None, center


def run_search_learner(cfg: RunConfig, run_dir: str | Path, metrics_period: float = 0.5) -> dict:
    """Announce generations, collect scores, move theta, until the env-step budget; then drain until STOP."""

    set_single_thread()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    sc, hillclimb = cfg.search, cfg.algo == "hillclimb"
    env = make_env(cfg.env, seed=cfg.seed)
    obs_shape, n_actions = env_spec(env)
    env.close()
    torch.manual_seed(cfg.seed)
    net = policy_network(obs_shape, n_actions, sc.hidden)
    theta = perturbation.flatten(net)
    n_actors = auto_actor_count(cfg.actors)
    inbox, stop = FitnessInbox(), threading.Event()
    alive: set[int] = set()
    seen: set[int] = set()
    counts = {"generations": 0, "accepted": 0, "missing": 0, "short_generations": 0, "timeouts": 0}
    last: dict[str, float] = {}

    def on_control(_key, msg):
        if msg.command == wire.Control.STOP:
            stop.set()

    def on_alive(key, is_alive):
        role, ident = keys.alive_role(key)
        if role == "actor":
            if is_alive and ident in seen:
                inbox.restarted(ident)
            (alive.add if is_alive else alive.discard)(ident)
            seen.add(ident)

    def weights_message(version: int) -> wire.Weights:
        perturbation.load_flat(net, theta)
        return to_message(net.state_dict(), version, cfg.algo, counts["generations"])

    with Bus(cfg.bus, cfg.run, "learner", 0, token=False) as bus:
        weights_pub = bus.publisher(keys.weights(cfg.run))
        generation_pub = bus.publisher(keys.generation(cfg.run))
        control_pub = bus.publisher(keys.control(cfg.run))
        metrics_pub = bus.publisher(keys.metrics(cfg.run, "learner", 0))
        current = {"weights": weights_message(0), "generation": None}
        bus.serve(keys.weights(cfg.run), lambda: current["weights"])
        bus.serve(keys.generation(cfg.run), lambda: current["generation"])  # late joiners: where we are
        bus.subscribe(keys.control(cfg.run), "Control", on_control)
        bus.subscribe(keys.all_fitness(cfg.run), "Fitness", inbox.on_message)
        bus.watch_alive(keys.all_alive(cfg.run), on_alive)
        bus.when_gone({"launcher"}, lambda role, _ident: stop_because(stop, f"the {role} left the bus; stopping"))
        bus.announce()  # only now: an actor that sees the learner alive finds its queryables and subscriptions
        weights_pub.put(wire.encode(current["weights"]))
        start = time.monotonic()

        def metrics(final: bool = False) -> dict[str, float]:
            elapsed = max(time.monotonic() - start, 1e-9)
            got = inbox.stats()
            values = {
                **last, "learner/env_steps": got["env_steps"],
                "learner/episodes": got["received"] * sc.episodes_per_candidate,
                "learner/steps_per_s": got["env_steps"] / elapsed, "learner/updates": counts["generations"],
                "learner/updates_per_s": counts["generations"] / elapsed, "policy/version": counts["generations"],
                "search/fitness_received": got["received"], "search/stale_fitness": got["stale"],
                "search/duplicate_fitness": got["duplicate"], "search/seq_gaps": got["seq_gaps"],
                "search/out_of_order": got["out_of_order"], "search/missing_fitness": counts["missing"],
                "search/short_generations": counts["short_generations"], "search/timeouts": counts["timeouts"],
                "search/theta_norm": float(theta.norm()), "search/actors_alive": len(alive),
                "bus/dropped": bus.drops.total, **{f"bus/dropped/{k}": float(v) for k, v in bus.drops.counts.items()},
            }
            if hillclimb:
                values["search/accepted"] = counts["accepted"]
            if final:
                values["learner/final"] = 1.0
            metrics_pub.put(wire.encode(wire.Metrics(role="learner", id=0, wall_time=time.time(), values=values)))
            return values

        def announce(g: int, prev_seed: int, prev_coefficients, prev_decay: float) -> wire.Generation:
            gen = wire.Generation(
                generation=g, base_seed=perturbation.generation_seed(cfg.seed, g, sc.population),
                population=sc.population, sigma=sc.sigma, antithetic=sc.antithetic, actors=n_actors,
                episodes_per_candidate=sc.episodes_per_candidate, evaluate_center=hillclimb, prev_base_seed=prev_seed,
                prev_coefficients=list(prev_coefficients), prev_decay=prev_decay, wall_time=time.time())
            current["weights"] = weights_message(g)  # before the announcement: a joiner must find theta_g
            current["generation"] = gen
            inbox.open(gen)
            generation_pub.put(wire.encode(gen))
            return gen

        def waiting_for(actor: int) -> bool:
            """Alive, or not seen yet while the run may still be starting up."""
            return actor in alive or (actor not in seen and time.monotonic() - start < sc.generation_timeout)

        def close(gen, scores: dict) -> tuple[list[float], float]:
            """The coefficients and decay of the move out of ``gen``, as float32 values; records its metrics."""
            f_plus, f_minus, center = _score_arrays(gen, scores)
            returns = [m.episode_return for m in scores.values()]
            last.update({"charts/mean_return": float(np.mean(returns)), "charts/max_return": float(np.max(returns)),
                         "charts/crash_rate": float(np.mean([m.crashed for m in scores.values()])),
                         "search/generation_s": time.monotonic() - opened})
            if hillclimb:
                coefficients, accepted = hillclimb_coefficients(f_plus, f_minus, center, sc.sigma)
                counts["accepted"] += int(accepted)
                last["search/center_return"] = center
                decay = 0.0
            else:
                coefficients, decay = es_coefficients(f_plus, f_minus, sc.lr, sc.sigma), sc.lr * sc.weight_decay
            # the wire holds float32: the learner moves by exactly what the actors will read
            return np.asarray(coefficients, np.float32).tolist(), float(np.float32(decay))

        def note_short(gen, scores: dict, outstanding: set[int], timed_out: bool) -> None:
            counts["missing"] += len(perturbation.items(gen)) - len(scores)
            counts["short_generations"] += 1
            counts["timeouts"] += int(timed_out)
            if timed_out or not outstanding <= absent_logged:
                log.warning("learner: generation %d closes without the scores of actor(s) %s (%s); further short "
                            "generations are counted only", gen.generation, sorted(outstanding),
                            f"none within {sc.generation_timeout:.0f} s" if timed_out else "not on the bus")
                absent_logged.update(outstanding)

        def finish(version: int) -> None:
            """The budget is spent: the final theta goes out (the archive ends with it), checkpoint, FINISHED."""
            inbox.open(None)
            current["weights"] = weights_message(version)  # also loads theta into net
            weights_pub.put(wire.encode(current["weights"]))
            save_checkpoint(RunFolder(run_dir).checkpoint, net.state_dict(),
                            {"algo": cfg.algo, "version": version, "updates": version,
                             "env_steps": inbox.stats()["env_steps"], "config": to_dict(cfg)})
            control_pub.put(wire.encode(wire.Control(
                command=wire.Control.FINISHED, wall_time=time.time(),
                reason=f"budget of {cfg.steps} env steps reached after {version} generations")))

        gen, opened = announce(0, 0, [], 0.0), time.monotonic()
        finished, last_metrics, absent_logged = False, 0.0, set()
        while not stop.is_set():
            if finished:
                stop.wait(0.05)
            else:
                scores = inbox.scores()
                outstanding = {perturbation.owner(gen, *i) for i in perturbation.items(gen) if i not in scores}
                timed_out = time.monotonic() - opened > sc.generation_timeout
                if outstanding and not scores and timed_out:  # nothing to learn from: say so, ask again
                    log.warning("learner: no scores for generation %d in %.0f s (actors alive: %s); announcing "
                                "it again", gen.generation, sc.generation_timeout, sorted(alive))
                    counts["timeouts"] += 1
                    gen = announce(gen.generation, gen.prev_base_seed, gen.prev_coefficients, gen.prev_decay)
                    opened = time.monotonic()
                elif not outstanding or (scores and (timed_out or not any(map(waiting_for, outstanding)))):
                    if outstanding:  # an actor left or hangs: move on with the scores we have
                        note_short(gen, scores, outstanding, timed_out)
                    coefficients, decay = close(gen, scores)
                    theta = perturbation.advance(theta, gen.base_seed, coefficients, decay)
                    counts["generations"] = gen.generation + 1
                    if inbox.stats()["env_steps"] >= cfg.steps:
                        finished = True
                        finish(counts["generations"])
                    else:
                        gen = announce(gen.generation + 1, gen.base_seed, coefficients, decay)
                        opened = time.monotonic()
                else:
                    inbox.wait(0.01)
            if time.monotonic() - last_metrics > metrics_period:
                last_metrics = time.monotonic()
                metrics()
        summary = metrics(final=True)
        summary["learner/finished"] = float(finished)
    RunFolder(run_dir).learner_summary.write_text(json.dumps(summary, indent=2, sort_keys=True))
    return summary
