"""Weights an actor must refuse, broadcast or answered to its query: crafted arrays are counted, never a crash of a
late joiner; a query's answer passes the broadcast version rule once weights are held, and before that a version
the run's budget can reach; crafted weights, credits and control on a real bus are counted while the actor goes on."""

import itertools
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from lanebus.actors.actor_role import fetch_weights
from lanebus.actors.rollout.role import LatestWeights, RolloutActor
from lanebus.actors.search import SearchActor
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus, DropCounter
from lanebus.common.bus.validation import MAX_VERSION_STEP, version_ceiling
from lanebus.common.bus.weights import to_message
from lanebus.common.config import DQNConfig, EnvConfig, RunConfig
from tests.helpers import crafted_arrays

REFERENCE = {"w": (3,)}
CEILING = 50_000


def _weights(version: int, array: wire.Array | None = None) -> wire.Weights:
    array = array if array is not None else wire.from_numpy(np.ones(3, np.float32))
    return wire.decode("Weights", wire.encode(wire.Weights(version=version, algo="dqn",
                                                           tensors=[wire.Tensor(name="w", array=array)])))


@pytest.mark.parametrize("name", sorted(crafted_arrays()))
def test_crafted_weights_are_a_wire_error_broadcast_or_answered(name):
    held = LatestWeights(REFERENCE, "dqn", 0, ceiling=CEILING)
    for from_query in (False, True):
        with pytest.raises(wire.WireError):
            held.offer(_weights(1, wire.Array(**crafted_arrays()[name])), from_query=from_query)
    assert held.latest() is None


def test_a_querys_answer_follows_the_version_rule_of_broadcasts():
    held = LatestWeights(REFERENCE, "dqn", 0, ceiling=CEILING)
    with pytest.raises(wire.WireError, match="reaches at most") as exc:
        held.offer(_weights(CEILING + 1), from_query=True)  # holding nothing: what the run can reach
    assert exc.value.kind == "bad_version" and held.latest() is None
    held.offer(_weights(30_000), from_query=True)  # a late joiner of a long run: far past -1, within the ceiling
    assert held.latest().version == 30_000
    held.offer(_weights(29_000), from_query=True)  # older than held: ignored, as an old broadcast is
    assert held.latest().version == 30_000 and held.ignored_old == 1
    with pytest.raises(wire.WireError, match="cannot follow 30000"):
        held.offer(_weights(30_000 + MAX_VERSION_STEP + 1), from_query=True)
    held.offer(_weights(30_001), from_query=True)
    assert held.latest().version == 30_001


class _AnsweringBus:
    """What fetch_weights needs of a Bus: its answers in turn, then the last one again."""

    def __init__(self, *answers):
        self.answers, self.drops, self.role, self.ident = iter(answers), DropCounter("actor/0"), "actor", 0
        self.last = None

    def query(self, key, type_name, timeout):
        self.last = next(self.answers, self.last)
        return self.last


def test_a_late_joiner_counts_bad_answers_and_takes_the_first_good_one():
    held = LatestWeights(REFERENCE, "dqn", 0, ceiling=CEILING)
    bad = [_weights(1, wire.Array(**a)) for a in crafted_arrays().values()]
    bus = _AnsweringBus(*bad, _weights(2**40), _weights(7))
    got = fetch_weights(bus, "k", threading.Event(), within=10.0, check=lambda m: held.offer(m, from_query=True),
                        first_pause=0.001, max_pause=0.001)
    assert got.version == 7 and held.latest().version == 7
    assert bus.drops.counts == {"bad_shape": 5, "bad_dtype": 2, "bad_version": 1}


def test_a_check_that_raises_a_plain_value_error_is_counted_not_fatal():
    def check(_msg):
        raise ValueError("not a WireError")

    bus = _AnsweringBus(_weights(1))
    assert fetch_weights(bus, "k", threading.Event(), within=0.05, required=False, check=check,
                         first_pause=0.001) is None
    assert bus.drops.counts["bad_value"] >= 1


def test_a_search_actors_answer_keeps_to_the_version_rule():
    cfg = RunConfig(algo="es", steps=1000)
    actor = SimpleNamespace(reference=REFERENCE, cfg=cfg)
    w = lambda v: wire.Weights(version=v, algo="es", tensors=_weights(v).tensors)  # noqa: E731
    SearchActor._check_answer(actor, w(5), None)
    SearchActor._check_answer(actor, w(5), 5)
    for version, held, kind in [(4, 5, "old_version"), (5 + MAX_VERSION_STEP + 1, 5, "bad_version"),
                                (version_ceiling(cfg) + 1, None, "bad_version")]:
        with pytest.raises(wire.WireError) as exc:
            SearchActor._check_answer(actor, w(version), held)
        assert exc.value.kind == kind


RUN = "crafted"


def test_a_late_joiner_on_a_real_bus_survives_crafted_answers_weights_credits_and_control(router):
    cfg = RunConfig(run=RUN, actors=1, env=EnvConfig(id="CartPole-v1"), dqn=DQNConfig(hidden=(16,)), bus=router)
    probe = RolloutActor(cfg, 0)
    probe.setup()
    good = to_message(probe.policy.net.state_dict(), version=3, algo="dqn")
    probe.teardown()
    bad = wire.Weights()
    bad.CopyFrom(good)
    bad.tensors[0].array.CopyFrom(wire.Array(**crafted_arrays()["65_dims"]))
    far = wire.Weights()
    far.CopyFrom(good)
    far.version = version_ceiling(cfg) + 1
    answers = itertools.chain([bad, far], itertools.repeat(good))
    with Bus(router, RUN, "learner", 0, token=False) as learner:
        pieces = []
        learner.subscribe(keys.rollout(RUN, 0), "Rollout", lambda _k, m: pieces.append(m))
        learner.serve(keys.weights(RUN), lambda: next(answers))
        learner.announce()
        actor, summary = RolloutActor(cfg, 0), {}
        thread = threading.Thread(target=lambda: summary.update(actor.run()), daemon=True)
        thread.start()
        weights_pub, credit_pub = learner.publisher(keys.weights(RUN)), learner.publisher(keys.credit(RUN))
        control_pub = learner.publisher(keys.control(RUN))
        deadline = time.monotonic() + 60
        while not pieces and time.monotonic() < deadline:
            weights_pub.put(wire.encode(bad))
            credit_pub.put(b"\xff\xfe not a credit")
            control_pub.put(b"\xff\xfe not a control")
            credit_pub.put(wire.encode(wire.Credit(insert_limit=100, inserted=0, wall_time=time.time())))
            time.sleep(0.2)
        assert pieces, "the actor never acted"
        control_pub.put(wire.encode(wire.Control(command=wire.Control.STOP, reason="test over")))
        thread.join(30)
        assert not thread.is_alive()
    assert {m.policy_version for m in pieces} == {3}
    assert summary["bus/dropped/bad_shape"] >= 2  # the first answer, and each crafted broadcast
    assert summary["bus/dropped/bad_version"] >= 1
    assert summary["bus/dropped/undecodable"] >= 2  # the credit and the control
