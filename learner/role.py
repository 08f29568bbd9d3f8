"""The learner role: ingest -> trainer -> versioned weights, credits, metrics, checkpoint.

It answers weight queries (late joiners get the current weights at once),
broadcasts weights whenever the trainer's version bumps, publishes credits so
actors wait instead of flooding it, and at the env-step budget writes a
checkpoint and announces FINISHED; it keeps draining until STOP so every
rollout an actor sent is counted. Gradient-free algorithms run
:class:`lanebus.learner.search.role.SearchLearner` instead (generations, not rollouts).

    summary = run_learner(cfg, run_dir)
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter, deque
from pathlib import Path

from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus import keys, wire
from lanebus.common.bus.role import Role
from lanebus.common.bus.session import check_fits
from lanebus.common.bus.validation import RolloutLimits, max_episode_steps
from lanebus.common.bus.weights import save_checkpoint, to_message
from lanebus.common.config import RunConfig
from lanebus.common.config.algorithms import algorithm, unroll
from lanebus.common.config.options import to_dict
from lanebus.common.envs.factory import env_spec, make_env
from lanebus.learner.catch_up import CatchUp
from lanebus.learner.ingest import RolloutIngest
from lanebus.learner.resume import ResumeError, ResumeState
from lanebus.learner.selection import ActorScores, BestWeights, scored_by
from lanebus.learner.trainers import make_trainer

__all__ = ["Learner", "run_learner", "check_resume_state"]

log = logging.getLogger("lanebus.learner")

CREDIT_REPEAT_S = 0.5  # a credit goes out at least this often, changed or not
CREDIT_EVERY_S = 0.02  # a changed credit goes out at most this often
TRAIN_CHUNK = 64  # updates per trip round the loop: pieces, credits and STOP are seen between chunks
IDLE_WAIT_S = 0.05  # the loop's longest wait for a piece while nothing else is due (STOP is heard within it)


def credit_due(sent: tuple[int, int], state: tuple[int, int], since: float) -> bool:
    """Whether a credit (insert_limit, inserted) = ``state`` goes out ``since`` s after ``sent`` went out:
    a changed one after CREDIT_EVERY_S, any one after CREDIT_REPEAT_S.

    (A lazier rule, holding a changed credit up to 100 ms while every actor had room, sent a third as
    many credits in lane-switch runs; it was taken out again because the distributed CartPole DQN runs
    of the test suite ended short in three CI runs in a row while it was in, and in none of nine before.)

        >>> credit_due((1000, 100), (1008, 108), 0.05), credit_due((1000, 100), (1000, 100), 0.05)
        (True, False)
    """
    return since > CREDIT_REPEAT_S or (state != sent and since > CREDIT_EVERY_S)


class Learner(Role):
    role = "learner"

    def __init__(self, cfg: RunConfig, run_dir: str | Path, resume: bool = False):
        super().__init__(cfg, 0)
        self.folder = RunFolder(Path(run_dir))
        self.resume = resume
        self.saved_at = 0.0
        self.resumes_saved = 0
        self.catch_up: CatchUp | None = None  # set while a resumed learner reads what it missed
        self.env_steps = self.episodes = self.weights_published = self.select_steps = 0
        self.lag_sum = self.lag_max = 0
        self.recent_returns: deque[float] = deque(maxlen=20)
        self.recent_crashes: deque[float] = deque(maxlen=20)
        self.finished = False
        self.env = None  # made in setup()
        self.actor_epochs: dict[int, int] = {}
        self.received_steps: Counter[int] = Counter()  # env steps taken in, per actor id
        self.credit_sent, self.credit_at = (-1, -1), 0.0
        self.restarts = 0  # times this run's learner came back from its resume state
        self.caught_up: dict[str, float] = {}
        # learner/steps_per_s counts from the first piece this process took in to the latest: the actors'
        # start-up before it and the idle wait for STOP after the budget are not training time
        self._rate_from: tuple[float, int] | None = None  # (monotonic time, env steps) at the first piece
        self._rate_to = 0.0

    def setup(self) -> None:
        self.folder.root.mkdir(parents=True, exist_ok=True)
        self.env = make_env(self.cfg.env, seed=self.cfg.seed)
        obs_shape, n_actions = env_spec(self.env)
        self.trainer = make_trainer(self.cfg, obs_shape, n_actions)
        self.selector = BestWeights(self.env, self.cfg.eval, masked=self.cfg.env.mask_no_ops)
        by = scored_by(self.cfg.eval, algorithm(self.cfg.algo).acting, max_episode_steps(self.env),
                       self.cfg.dqn.updates_per_step)
        self.scores = ActorScores(self.cfg.eval, self.selector) if by == "actors" and self.trainer.network is not None else None
        limits = RolloutLimits.for_run(self.cfg, obs_shape, n_actions, max_episode_steps(self.env), unroll(self.cfg))
        self.ingest = RolloutIngest(limits, current_version=lambda: self.trainer.version)
        if self.resume:
            self._load_resume_state()
        self.current_weights = self._weights_message() if self.trainer.network is not None else None
        if self.current_weights is not None:  # before the bus opens: weights no receiver takes are a config error
            check_fits(self.cfg.bus, self.current_weights.ByteSize(), "the weights message")

    def declare(self) -> None:
        run, bus = self.cfg.run, self.bus
        self.weights_pub = bus.publisher(keys.weights(run))
        self.credit_pub = bus.publisher(keys.credit(run))
        self.status_pub = bus.publisher(keys.status(run))
        if self.trainer.network is not None:  # collecting: no weights
            bus.serve(keys.weights(run), lambda: self.current_weights)
        bus.subscribe(keys.rollouts(run), "Rollout", self._on_rollout)

    def _on_rollout(self, key: str, msg) -> None:
        catch_up = self.catch_up
        if catch_up is None or not catch_up.hold(key, msg):
            self.ingest.on_message(key, msg)

    # --- coming back: the resume state and the archive ----------------------------------------------
    def save_resume_state(self) -> None:
        """Everything a restarted learner needs, written atomically (learner/resume.py)."""
        state = ResumeState()
        state.add_torch_rng()
        self.trainer.save_state(state)
        sel = self.selector
        if sel.best_state is not None:
            state.add_tensors("best", sel.best_state)
        state.meta["selector"] = {"best_score": sel.best_score if sel.best_state is not None else None,
                                  "best_updates": sel.best_updates, "next": sel._next, "scores": sel.scores}
        state.meta["learner"] = {
            "env_steps": self.env_steps, "episodes": self.episodes, "weights_published": self.weights_published,
            "lag_sum": self.lag_sum, "lag_max": self.lag_max, "recent_returns": list(self.recent_returns),
            "recent_crashes": list(self.recent_crashes),
            "actor_epochs": {str(a): e for a, e in self.actor_epochs.items()},
            "received_steps": {str(a): n for a, n in self.received_steps.items()},
            "restarts": self.restarts, "select_steps": self.select_steps}
        state.meta["ingest"] = self.ingest.state()
        state.save(self.folder.resume)
        self.saved_at = time.monotonic()
        self.resumes_saved += 1

    def _load_resume_state(self) -> None:
        state = ResumeState.load(self.folder.resume)
        state.load_torch_rng()
        self.trainer.load_state(state)
        s, sel = state.meta["selector"], self.selector
        if s["best_score"] is not None:
            sel.best_state, sel.best_score = state.group("best"), float(s["best_score"])
        sel.best_updates, sel._next, sel.scores = int(s["best_updates"]), int(s["next"]), int(s["scores"])
        m = state.meta["learner"]
        self.env_steps, self.episodes, self.weights_published = m["env_steps"], m["episodes"], m["weights_published"]
        self.lag_sum, self.lag_max = m["lag_sum"], m["lag_max"]
        self.select_steps = int(m.get("select_steps", 0))
        self.recent_returns.extend(m["recent_returns"])
        self.recent_crashes.extend(m["recent_crashes"])
        self.actor_epochs = {int(a): e for a, e in m["actor_epochs"].items()}
        self.received_steps = Counter({int(a): n for a, n in m["received_steps"].items()})
        self.restarts = m["restarts"] + 1  # this process is one more
        self.ingest.load_state(state.meta["ingest"])
        self.catch_up = CatchUp(self.ingest, self.trainer, self.folder.root)
        log.info("resumed at %d env steps, %d updates, version %d", self.env_steps, self.trainer.updates,
                 self.trainer.version)

    def _catch_up(self) -> None:
        """Read the run's archive: refill replay with what the previous process had, take in what it missed,
        then let the rollouts held meanwhile through; versions go on above any the archive holds."""
        catch_up = self.catch_up
        time.sleep(catch_up.flush_wait_s)  # the recorder flushes every second: what came before we subscribed is on disk
        newest = catch_up.read(self.stop)
        self.trainer.version = max(self.trainer.version, newest) + 1  # actors ignore weights older than theirs
        for msg, arrays in self.ingest.drain(limit=10**9):
            self._take(msg, arrays)
        catch_up.release()
        self.catch_up = None
        self._rate_from = None  # the archive's pieces came in a burst: the rate counts live ones
        self.caught_up = catch_up.stats()
        log.info("caught up from the archive: %s", self.caught_up)

    def _weights_message(self):
        t = self.trainer
        return to_message(t.state_dict(), t.version, t.algo, t.updates)

    def publish_weights(self, request: dict[str, int] | None = None) -> None:
        """The current weights out; ``request``: the Weights fields of a selection request they carry."""
        if self.trainer.network is None:
            return
        self.current_weights = self._weights_message()
        for field, value in (request or {}).items():
            setattr(self.current_weights, field, value)
        self.weights_pub.put(wire.encode(self.current_weights))
        self.weights_published += 1

    def publish_credit(self, force: bool = False) -> None:
        """Tell actors what the learner has and accepts: when that changed (:func:`credit_due`), and every
        CREDIT_REPEAT_S regardless, so a lost or forged credit cannot hold actors for long."""
        state = self._credit_state()
        since = time.monotonic() - self.credit_at
        if force or credit_due(self.credit_sent, state, since):
            self.credit_sent, self.credit_at = state, time.monotonic()
            self.credit_pub.put(wire.encode(wire.Credit(insert_limit=state[0], inserted=state[1],
                                                        received=dict(self.received_steps), wall_time=time.time())))

    def _credit_state(self) -> tuple[int, int]:
        """(insert_limit, inserted) as the next credit would say them."""
        # after the budget: nothing more is accepted, and actors idle until the launcher's STOP
        return (max(self.env_steps, 1) if self.finished else self.trainer.insert_limit(), self.env_steps)

    def _wait_s(self, busy: bool) -> float:
        """How long the loop may wait for the next piece: not at all while updates are still due
        (``busy``), until a changed credit may go out, else until the credit's repeat, at most IDLE_WAIT_S.

        Updates fall due only as pieces come in, so between pieces the learner sleeps instead of waking
        every few ms: on a machine whose cores the actors fill, each wake-up preempts an actor.
        """
        if busy:
            return 0.0
        since = time.monotonic() - self.credit_at
        if self._credit_state() != self.credit_sent:
            return max(CREDIT_EVERY_S - since, 0.0) + 0.001
        return min(IDLE_WAIT_S, max(CREDIT_REPEAT_S - since, 0.0) + 0.001)

    def metrics(self) -> dict[str, float]:
        t, ingested = self.trainer, self.ingest.stats()
        pieces = max(ingested["ingest/rollouts"], 1.0)
        values = {
            **t.metrics(), **ingested, **self.selector.metrics(), **self.caught_up,
            **(self.scores.metrics() if self.scores is not None else {}),
            "learner/restarts": self.restarts, "learner/resume_states": self.resumes_saved,
            "learner/env_steps": self.env_steps, "learner/episodes": self.episodes, "select/env_steps": self.select_steps,
            "learner/steps_per_s": self.steps_per_s(), "learner/updates": t.updates,
            "learner/updates_per_s": t.updates / self.elapsed, "policy/version": t.version,
            "policy/lag_mean": self.lag_sum / pieces, "policy/lag_max": self.lag_max,
            "learner/weights_published": self.weights_published,
        }
        if self.recent_returns:
            values["charts/mean_return"] = sum(self.recent_returns) / len(self.recent_returns)
            values["charts/crash_rate"] = sum(self.recent_crashes) / len(self.recent_crashes)
        return values

    def steps_per_s(self) -> float:
        """Env steps taken in per second, from the first piece this process took in to the latest."""
        if self._rate_from is None or self._rate_to <= self._rate_from[0]:
            return 0.0
        return (self.env_steps - self._rate_from[1]) / (self._rate_to - self._rate_from[0])

    def _take(self, msg, arrays) -> None:
        if self.actor_epochs.get(msg.actor_id) != msg.actor_epoch:  # a new process under this id
            self.actor_epochs[msg.actor_id] = msg.actor_epoch
            self.received_steps[msg.actor_id] = 0  # its credit counts what *it* has in flight
        self.received_steps[msg.actor_id] += len(arrays["actions"])
        if msg.score_episode:  # a selection episode: scored, archived, never trained on nor counted in --steps
            self.select_steps += len(arrays["actions"])
            if self.scores is not None and self.scores.observe(msg):
                log.info("new best greedy score %.2f (weights after %d updates, played by actor %d)",
                         self.selector.best_score, self.selector.best_updates, msg.actor_id)
            return
        self.env_steps += len(arrays["actions"])
        self._rate_to = time.monotonic()
        if self._rate_from is None:
            self._rate_from = (self._rate_to, self.env_steps)
        lag = self.trainer.version - msg.policy_version
        self.lag_sum += lag
        self.lag_max = max(self.lag_max, lag)
        if msg.terminated or msg.truncated:
            self.episodes += 1
            self.recent_returns.append(msg.episode_return)
            self.recent_crashes.append(float(msg.crashed))
        self.trainer.observe(msg, arrays)

    def _train_step(self) -> bool:
        """Credit, a chunk of the updates due, weights and credit out; True if more updates may be due."""
        t = self.trainer
        self.publish_credit()  # before a possibly long update: actors must not run on an old credit
        version = t.version
        done = t.train(max_updates=TRAIN_CHUNK)
        if t.version != version:  # weights before credit, so released actors act with them
            self.publish_weights(self.scores.request(t.updates, t.version, t.state_dict(), list(self.actor_epochs))
                                 if self.scores is not None else None)
        self.publish_credit()
        if t.network is not None and self.scores is None and self.selector.maybe_score(t.updates, t.network):
            log.info("new best greedy score %.2f after %d updates", self.selector.best_score, t.updates)
        if self.env_steps >= self.cfg.steps:
            self._reach_budget()
        return done >= TRAIN_CHUNK

    def _reach_budget(self) -> None:
        """Final weights out, the checkpoint (the best-scoring weights if selection is on), FINISHED."""
        t = self.trainer
        self.finished = True
        self.publish_weights()
        if t.network is not None:
            self._save_checkpoint()
        self.save_resume_state()  # a resumed finished run knows it is done
        self.status_pub.put(wire.encode(wire.Control(command=wire.Control.FINISHED, wall_time=time.time(),
                                                      reason=f"budget of {self.cfg.steps} env steps reached")))

    def _save_checkpoint(self) -> None:
        t, sel = self.trainer, self.selector
        if self.scores is not None and self.scores.close(t.network):  # an open request's weights, played here
            log.info("new best greedy score %.2f after %d updates (an open request, played by the learner)",
                     sel.best_score, sel.best_updates)
        sel.maybe_score(t.updates, t.network, force=True)  # the last weights compete too
        best = sel.best_state is not None
        save_checkpoint(self.folder.checkpoint, sel.best_state if best else t.state_dict(),
                        {"algo": t.algo, "version": t.version, "updates": t.updates, "env_steps": self.env_steps,
                         "config": to_dict(self.cfg), "selected": "best" if best else "final",
                         "selected_updates": sel.best_updates if best else t.updates})

    def loop(self) -> None:
        if self.catch_up is not None:
            self._catch_up()
        self.publish_weights()
        self.publish_credit(force=True)
        self.save_resume_state()
        wait = 0.0
        while not self.stop.is_set():
            for msg, arrays in self.ingest.drain(timeout=wait):
                self._take(msg, arrays)
            busy = False
            if not self.finished:
                busy = self._train_step()
            if self.finished:
                self.publish_credit()  # the repeats go on: actors learn of the end from FINISHED
            elif self.cfg.resume_every > 0 and time.monotonic() - self.saved_at > self.cfg.resume_every:
                self.save_resume_state()
            self.tick()
            wait = self._wait_s(busy)

    def finish(self) -> dict:
        if not self.finished and self.catch_up is None:
            self.save_resume_state()  # stopped before the budget: `train --resume` goes on from here
        summary = self.publish_metrics(final=True)
        summary["learner/finished"] = float(self.finished)
        return summary

    def teardown(self) -> None:
        if self.env is not None:
            self.env.close()


def check_resume_state(cfg: RunConfig, run_dir: str | Path) -> None:
    """ResumeError, one line, if the resume state of ``run_dir`` does not load into the trainer ``cfg`` builds
    (another env's observations or actions, other hidden sizes, another algo): `train --resume` asks this
    before it writes anything into the run folder."""
    env = make_env(cfg.env, seed=cfg.seed)
    try:
        obs_shape, n_actions = env_spec(env)
    finally:
        env.close()
    try:
        make_trainer(cfg, obs_shape, n_actions).load_state(ResumeState.load(RunFolder(Path(run_dir)).resume))
    except ResumeError as exc:
        lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
        raise ResumeError(" ".join(lines[:2]) + (" ..." if len(lines) > 2 else "")) from None
    except KeyError as exc:  # a state of another trainer's kind
        raise ResumeError(f"the resume state has no {exc} for {cfg.algo}") from None


def run_learner(cfg: RunConfig, run_dir: str | Path, resume: bool = False) -> dict:
    """Run ``cfg.algo``'s learner role until STOP; writes learner_summary.json and returns it.

    ``resume``: start from the run folder's resume state and catch up from its archive."""
    if algorithm(cfg.algo).search and not cfg.collect.policy:
        from lanebus.learner.search.role import SearchLearner

        if resume:
            raise ValueError(f"algo={cfg.algo!r}: gradient-free search learners cannot resume yet (a generation's "
                             "scores are not in a resume state); start a new run")
        role = SearchLearner(cfg, run_dir)
    else:
        role = Learner(cfg, run_dir, resume=resume)
    summary = role.run()
    RunFolder(Path(run_dir)).learner_summary.write_text(json.dumps(summary, indent=2, sort_keys=True))
    return summary
