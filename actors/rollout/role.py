"""The actor role: an :class:`~lanebus.actors.rollout.loop.Actor` wired to the bus.

Receives weights (the learner's queryable at start, broadcasts after), waits
on the learner's credit when it runs ahead, publishes rollouts and per-episode
metrics, and exits on STOP or when the launcher's liveliness goes. When the
learner leaves (it crashed; the launcher restarts it from its resume state) the
actor keeps its last weights, runs until its credit is used up and then waits,
with ``actor/learner_alive`` 0 in its metrics, for the learner to come back. Gradient-free algorithms run :class:`lanebus.actors.search.SearchActor`.

    run_actor(RunConfig(env=EnvConfig(id="CartPole-v1")), actor_id=0)
"""

from __future__ import annotations

import logging
import threading
import time

from lanebus.actors.actor_role import ActorRole, fetch_weights
from lanebus.actors.rollout.exploration import epsilon_schedule
from lanebus.actors.rollout.loop import Actor, EpisodeStats
from lanebus.actors.rollout.policies import behaviour_policy
from lanebus.common.bus import keys, wire
from lanebus.common.bus.validation import check_weights, version_ceiling
from lanebus.common.config import RunConfig, auto_actor_count
from lanebus.common.config.algorithms import algorithm, unroll
from lanebus.common.config.seeds import actor_seed
from lanebus.common.envs.factory import env_spec, make_env

__all__ = ["run_actor", "RolloutActor", "CreditedActor", "LatestWeights", "CreditGate"]

log = logging.getLogger("lanebus.actor")


class LatestWeights:
    """Keeps the newest valid Weights message seen (by version).

    Each one is checked before it is kept (common/bus/validation.py: the network's names and shapes,
    finite values, the run's algo, a version at most MAX_VERSION_STEP past the one held; the first
    broadcast counts from -1). The answer to a query (``from_query``: what a late joiner is given, at any
    version the run has reached) passes the same rule once weights are held; before, its version must be
    at most ``ceiling`` (:func:`~lanebus.common.bus.validation.version_ceiling`: what the run's budget can
    reach), so no forged far-ahead version is kept and makes every real one after it look old. A bad one
    raises WireError, which the Bus (or fetch_weights) counts. An older or equal version is ignored, from a
    query too, except that a selection request addressed to ``actor_id`` (``score_episodes`` > 0) is kept
    for :meth:`take_request`.
    """

    def __init__(self, reference: dict[str, tuple[int, ...]] | None = None, algo: str | None = None,
                 actor_id: int | None = None, ceiling: int | None = None):
        self.reference, self.algo, self.actor_id, self.ceiling = reference, algo, actor_id, ceiling
        self._msg = None
        self._request = None
        self._lock = threading.Lock()
        self.received_at = 0.0  # unix time the newest kept message arrived
        self.received = 0
        self.ignored_old = 0

    def offer(self, msg, from_query: bool = False) -> None:
        with self._lock:
            held = None if self._msg is None and from_query else (-1 if self._msg is None else int(self._msg.version))
        if self.reference is not None:
            check_weights(msg, self.reference, held, self.algo, ceiling=self.ceiling if held is None else None)
        with self._lock:
            self.received += 1
            if msg.score_episodes > 0 and self.actor_id is not None and msg.score_actor == self.actor_id:
                self._request = msg
            if self._msg is None or msg.version > self._msg.version:
                self._msg, self.received_at = msg, time.time()
            else:
                self.ignored_old += 1

    def latest(self):
        with self._lock:
            return self._msg

    def take_request(self):
        """The newest selection request for this actor not yet taken, or None."""
        with self._lock:
            request, self._request = self._request, None
            return request

    def arrived(self, msg) -> float | None:
        """Unix time ``msg`` arrived, if it is still the newest held."""
        with self._lock:
            return self.received_at if msg is self._msg else None


class CreditGate:
    """Blocks an actor while the learner has accepted all the env steps it can use for now.

    The learner's last Credit says how many steps it took in (in total, and from each actor) and
    how many it accepts. This actor's own steps still in flight (sent minus what the credit says
    arrived from it) count against the limit too, so neither a busy learner nor a credit computed
    before our last pieces arrived lets an actor run ahead. Until the first credit comes it holds the
    actor too: a learner that published weights and then stalled (stopped, swapping, descheduled)
    before its first credit would otherwise be flooded without limit.

    The actors cannot see each other's steps in flight, so each takes only its share of what the
    credit leaves: with steps in flight it waits once they reach ceil((limit - inserted) / n), n the
    run's actor count (or the actors the credit names, if more). With pieces of at most U steps the
    learner then takes in at most limit + n*U - 1 from one credit (an actor with nothing in flight
    always may start a piece); with each actor free to fill the whole rest, two actors once
    brought a 400-step collect to 416, two pieces each past it.
    """

    def __init__(self, actor_id: int, actors: int = 1):
        self.actor_id, self.actors = actor_id, max(int(actors), 1)
        self._credit = None
        self._sent = 0
        self._cond = threading.Condition()
        self.waited_s = 0.0

    def offer(self, credit) -> None:
        with self._cond:
            self._credit = credit
            self._cond.notify_all()

    def sent(self, steps: int) -> None:
        with self._cond:
            self._sent += steps

    def first(self, stop: threading.Event, timeout: float):
        """The learner's credit, waiting up to ``timeout`` s for the first one (None if none came)."""
        with self._cond:
            deadline = time.monotonic() + timeout
            while self._credit is None and not stop.is_set() and time.monotonic() < deadline:
                self._cond.wait(0.05)
            return self._credit

    def in_flight(self) -> int:
        c = self._credit
        return max(self._sent - int(c.received.get(self.actor_id, 0)), 0) if c is not None else 0

    def _blocked(self) -> bool:
        c = self._credit
        if c is None:
            return True
        if c.insert_limit <= 0:
            return False
        flight, left = self.in_flight(), int(c.insert_limit) - int(c.inserted)
        share = -(-left // max(self.actors, len(c.received)))  # ceil
        return flight >= left or (flight > 0 and flight >= share)

    def wait(self, stop: threading.Event, poll: float = 0.05) -> None:
        start = time.monotonic()
        with self._cond:
            while not stop.is_set() and self._blocked():
                self._cond.wait(poll)
        self.waited_s += time.monotonic() - start


class CreditedActor(ActorRole):
    """What every actor that publishes rollout pieces under the learner's credit shares: the credit gate,
    the rollout publisher and its counts, the per-episode metrics, and the loop that steps its
    :class:`Actor` and waits on the credit at each piece start. A subclass makes its env and policy
    (``setup``), declares ``self.rollout_pub`` (``declare``) and builds the Actor (:meth:`start_actor`)."""

    stop_when_gone = frozenset({"launcher"})  # a learner that left is restarted: wait for it
    tick_each_step = False  # publish metrics every metrics_period from the loop too (else: per episode)

    def __init__(self, cfg: RunConfig, actor_id: int, weights_timeout: float = 60.0):
        super().__init__(cfg, actor_id, weights_timeout)
        self.gate = CreditGate(actor_id, auto_actor_count(cfg.actors))
        self.actor: Actor | None = None  # made in loop()
        self.rollouts_published = self.episodes = 0

    def metrics(self) -> dict[str, float]:
        steps = self.actor.env_steps if self.actor is not None else 0
        return {"actor/rollouts_published": self.rollouts_published, "actor/episodes": self.episodes,
                "actor/env_steps": steps, "actor/steps_per_s": steps / self.elapsed,
                "actor/credit_wait_s": self.gate.waited_s}

    def _send(self, msg) -> None:
        self.gate.sent(int(msg.rewards.shape[0]))
        self.rollout_pub.put(wire.encode(msg))
        self.rollouts_published += 1

    def _on_episode(self, ep: EpisodeStats) -> None:
        self.episodes += 1
        self.publish_metrics({"charts/episodic_return": ep.episode_return, "charts/episodic_length": ep.length,
                              "charts/crashed": float(ep.crashed)})

    def start_actor(self) -> Actor:
        """The Actor that :meth:`loop` steps, sending with :meth:`_send` and reporting to :meth:`_on_episode`."""
        raise NotImplementedError

    def loop(self) -> None:
        self.actor = self.start_actor()
        while not self.stop.is_set():
            if self.actor.at_piece_start:  # pieces are atomic: a whole episode is never split by a wait
                self.gate.wait(self.stop)
                if self.stop.is_set():
                    break
            self.actor.step()
            if self.tick_each_step:
                self.tick()


class RolloutActor(CreditedActor):
    """Steps one env with the algorithm's behaviour policy and publishes its rollouts."""

    def __init__(self, cfg: RunConfig, actor_id: int, weights_timeout: float = 60.0):
        super().__init__(cfg, actor_id, weights_timeout)  # the Actor is made once the first weights are here
        self.learner_alive = False
        self.learner_left = 0  # times the learner left the bus while this actor ran

    def setup(self) -> None:
        cfg, n_actors = self.cfg, auto_actor_count(self.cfg.actors)
        seed = actor_seed(cfg.seed, self.ident)
        self.env = make_env(cfg.env, seed=seed)
        obs_shape, n_actions = env_spec(self.env)
        self.policy = behaviour_policy(cfg, obs_shape, n_actions,
                                       epsilon_schedule(self.ident, n_actors, cfg.dqn, cfg.steps // n_actors), seed)
        self.weights = LatestWeights({k: tuple(v.shape) for k, v in self.policy.net.state_dict().items()}, cfg.algo,
                                     self.ident, ceiling=version_ceiling(cfg))

    def declare(self) -> None:
        run, bus = self.cfg.run, self.bus
        bus.subscribe(keys.weights(run), "Weights", lambda _k, m: self.weights.offer(m))
        bus.subscribe(keys.credit(run), "Credit", lambda _k, m: self.gate.offer(m))
        self.rollout_pub = bus.publisher(keys.rollout(run, self.ident))
        bus.watch_alive(keys.alive(run, "learner", 0), self._on_learner_alive)

    def _on_learner_alive(self, _key: str, alive: bool) -> None:
        if self.learner_alive and not alive:
            self.learner_left += 1
            log.warning("actor %d: the learner left the bus; waiting for it to come back", self.ident)
        self.learner_alive = alive

    def metrics(self) -> dict[str, float]:
        a = self.actor
        values = super().metrics()
        values.update({"policy/version": self.policy.version, "actor/weights_received": self.weights.received,
                       "actor/weights_ignored_old": self.weights.ignored_old,
                       "actor/learner_alive": float(self.learner_alive), "actor/learner_left": self.learner_left,
                       # where this actor's time went (s): env step and reset, policy (and loading weights),
                       # pieces out
                       "actor/env_s": a.env_s if a else 0.0, "actor/policy_s": a.policy_s if a else 0.0,
                       "actor/send_s": a.send_s if a else 0.0, "actor/scorings": a.scorings if a else 0})
        if hasattr(self.policy, "epsilon"):
            values["actor/epsilon"] = float(self.policy.epsilon(self.policy.steps))
        return values

    def _on_weights(self, msg) -> None:
        """A new version now acts: how long after the learner stamped it (Weights.wall_time) it arrived and
        was applied (at this actor's next piece start). Unix clocks: exact on one host, NTP-close across hosts."""
        now, sent = time.time(), float(msg.wall_time)
        received = self.weights.arrived(msg) or now
        self.publish_metrics({"weights/version": float(msg.version), "weights/received_ms": 1e3 * (received - sent),
                              "weights/applied_ms": 1e3 * (now - sent)})

    def start_actor(self) -> Actor:
        if self.weights.latest() is None:  # a late joiner asks the learner's queryable
            fetch_weights(self.bus, keys.weights(self.cfg.run), self.stop, self.weights_timeout,
                          check=lambda m: self.weights.offer(m, from_query=True),  # kept by the check
                          arrived=self.weights.latest)  # or a broadcast came first
        credit = self.gate.first(self.stop, timeout=2.0)  # the learner repeats it every 0.5 s
        if credit is not None and hasattr(self.policy, "steps"):
            # a restarted actor, or one of a resumed run, goes on with the run's exploration schedule
            # (its share of the steps taken so far), not from epsilon_start again
            self.policy.steps = max(self.policy.steps, int(credit.inserted) // auto_actor_count(self.cfg.actors))
        return Actor(self.env, self.policy, self._send, self.weights, actor_id=self.ident,
                     unroll=unroll(self.cfg), on_episode=self._on_episode, on_weights=self._on_weights,
                     scoring=self.weights.take_request if hasattr(self.policy, "greedy") else None,
                     masked=self.cfg.env.mask_no_ops)


def run_actor(cfg: RunConfig, actor_id: int, weights_timeout: float = 60.0) -> dict:
    """Act until told to stop; returns the final counters (also published as metrics)."""
    if algorithm(cfg.algo).search:  # gradient-free search: seeds in, returns out, no rollouts
        from lanebus.actors.search import SearchActor

        return SearchActor(cfg, actor_id, weights_timeout).run()
    return RolloutActor(cfg, actor_id, weights_timeout).run()
