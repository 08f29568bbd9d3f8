"""A real actor on a real Zenoh router, against a learner that stalls at the start (stopped, swapping,
descheduled, flooded): the actor waits for the first credit instead of flooding the learner and then takes
exactly what the credit admits; and it acts on broadcast weights when the learner is too busy to answer its
query for them."""

import threading
import time

import pytest

from lanebus.actors.rollout.role import RolloutActor
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.common.bus.weights import to_message
from lanebus.common.config import DQNConfig, EnvConfig, RunConfig

RUN = "start"
LIMIT = 300


def _config(router) -> RunConfig:
    return RunConfig(run=RUN, actors=1, env=EnvConfig(id="CartPole-v1"), dqn=DQNConfig(hidden=(16,)), bus=router)


def _weights(cfg: RunConfig):
    """Version 1 of the network the actor builds."""
    probe = RolloutActor(cfg, 0)
    probe.setup()
    try:
        return to_message(probe.policy.net.state_dict(), version=1, algo="dqn")
    finally:
        probe.teardown()


def _credit(limit: int) -> bytes:
    return wire.encode(wire.Credit(insert_limit=limit, inserted=0, received={}, wall_time=time.time()))


@pytest.fixture
def learner(router):
    """A hand-made learner on the bus, with the actor's rollouts it received as ``learner.pieces``."""
    with Bus(router, RUN, "learner", 0, token=False) as bus:
        bus.pieces = []
        bus.subscribe(keys.rollout(RUN, 0), "Rollout", lambda _k, m: bus.pieces.append(m))
        bus.announce()
        yield bus


class _ActorThread:
    def __init__(self, cfg: RunConfig, learner: Bus, **kwargs):
        self.actor, self.summary, self.learner = RolloutActor(cfg, 0, **kwargs), {}, learner
        self.thread = threading.Thread(target=lambda: self.summary.update(self.actor.run()), daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        stop = wire.Control(command=wire.Control.STOP, reason="test over", wall_time=time.time())
        self.learner.publisher(keys.control(RUN)).put(wire.encode(stop))
        self.thread.join(30)
        assert not self.thread.is_alive(), "the actor did not stop on STOP"


def _until(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.05)
    return predicate()


def test_an_actor_waits_for_the_first_credit_and_then_keeps_to_it(router, learner):
    cfg = _config(router)
    weights, asked = _weights(cfg), threading.Event()
    learner.serve(keys.weights(RUN), lambda: asked.set() or weights)
    credit_pub = learner.publisher(keys.credit(RUN))
    steps = lambda: sum(int(m.rewards.shape[0]) for m in learner.pieces)  # noqa: E731
    with _ActorThread(cfg, learner) as a:
        assert asked.wait(60), "the actor never asked for weights"
        time.sleep(4.0)  # past the actor's 2 s look for a first credit, and then some
        assert learner.pieces == [], f"the actor ran {steps()} steps with no credit from the learner"
        for _ in range(20):  # the learner repeats its credit; this one never counts what arrived
            credit_pub.put(_credit(LIMIT))
            time.sleep(0.15)
        assert _until(lambda: steps() >= LIMIT, 10), f"only {steps()} of {LIMIT} steps came"
        time.sleep(1.0)
        assert LIMIT <= steps() < LIMIT + cfg.dqn.unroll  # pieces are atomic: the last may cross by one unroll
    assert a.summary["actor/rollouts_published"] == len(learner.pieces)
    assert a.summary["actor/credit_wait_s"] >= 4.0


def test_broadcast_weights_start_an_actor_whose_query_goes_unanswered(router, learner):
    cfg = _config(router)
    weights, asked = _weights(cfg), threading.Event()
    learner.serve(keys.weights(RUN), lambda: asked.set())  # declared, never answers: a learner too busy
    weights_pub, credit_pub = learner.publisher(keys.weights(RUN)), learner.publisher(keys.credit(RUN))
    with _ActorThread(cfg, learner, weights_timeout=30.0) as a:
        assert asked.wait(60), "the actor never asked for weights"
        started = time.monotonic()
        weights_pub.put(wire.encode(weights))
        credit_pub.put(_credit(LIMIT))
        assert _until(lambda: learner.pieces, 10), "the actor did not act on the broadcast weights"
        assert time.monotonic() - started < 10  # not after the 30 s wait for an answer
        assert {m.policy_version for m in learner.pieces} == {1}
    assert a.summary["actor/weights_received"] >= 1
