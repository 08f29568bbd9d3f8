"""Real Zenoh sessions on loopback: malformed input is counted, late joiners get weights, liveliness."""

import threading
import time

import numpy as np
import pytest

from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import RunCredentials
from lanebus.common.bus.observers import OBSERVER_ZIDS
from lanebus.common.bus.session import Bus, BusError
from lanebus.common.config import BusConfig
from tests.helpers import credentials_of_a_dead_launcher, wait_until

_wait = wait_until


def test_malformed_messages_are_counted_and_dropped_never_fatal(router):
    got = []
    with Bus(router, "test", "learner", 0) as sub:
        sub.subscribe(keys.rollouts("test"), "Rollout", lambda k, m: got.append(wire.check_rollout(m)))
        pub_bus = Bus(router, "test", "actor", 0)  # opened after the subscription: it knows of it at once
        pub = pub_bus.publisher(keys.rollout("test", 0))
        good = wire.Rollout(observations=wire.from_numpy(np.zeros((2, 3), np.float32)),
                            actions=wire.from_numpy(np.zeros(1, np.int64)),
                            rewards=wire.from_numpy(np.zeros(1, np.float32)),
                            log_probs=wire.from_numpy(np.zeros(1, np.float32)))
        bad_shape = wire.Rollout()
        bad_shape.CopyFrom(good)
        bad_shape.observations.CopyFrom(wire.from_numpy(np.zeros((5, 3), np.float32)))
        pub.put(b"\xff\xfe garbage")
        pub.put(wire.encode(bad_shape))
        pub.put(wire.encode(good))
        assert _wait(lambda: len(got) == 1 and sub.drops.total == 2)
        assert sub.drops.counts == {"undecodable": 1, "bad_rollout": 1}
        pub_bus.close()


def test_a_late_joiner_gets_the_current_weights_from_the_queryable(router):
    current = wire.Weights(version=7, algo="dqn",
                           tensors=[wire.Tensor(name="w", array=wire.from_numpy(np.ones(3, np.float32)))])
    with Bus(router, "test", "learner", 0) as learner:
        learner.serve(keys.weights("test"), lambda: current)
        time.sleep(0.2)
        with Bus(router, "test", "actor", 5) as late:
            answer = late.query(keys.weights("test"), "Weights", timeout=2.0)
    assert answer is not None and answer.version == 7
    assert np.array_equal(wire.to_numpy(answer.tensors[0].array), np.ones(3, np.float32))


def test_liveliness_shows_arrivals_and_departures(router):
    seen: dict = {}
    changed = threading.Event()

    def on_alive(key, alive):
        seen[keys.alive_role(key)] = alive
        changed.set()

    with Bus(router, "test", "monitor", 0, token=False) as watcher:
        watcher.watch_alive(keys.all_alive("test"), on_alive)
        actor = Bus(router, "test", "actor", 2)
        assert _wait(lambda: seen.get(("actor", 2)) is True)
        actor.close()
        assert _wait(lambda: seen.get(("actor", 2)) is False, timeout=3.0)


def test_a_plain_subscriber_on_the_run_sees_data_but_not_liveliness(router):
    got = []
    with Bus(router, "test", "recorder", 0, token=False) as rec:
        rec.subscribe_raw(keys.everything("test"), lambda s: got.append(str(s.key_expr)))
        with Bus(router, "test", "actor", 1) as actor:
            actor.publisher(keys.metrics("test", "actor", 1)).put(
                wire.encode(wire.Metrics(role="actor", id=1, values={"x": 1.0})))
            assert _wait(lambda: len(got) == 1)
        time.sleep(0.3)
    assert got == [keys.metrics("test", "actor", 1)]


def test_a_killed_runs_leftover_credentials_are_not_presented_to_the_next_router_on_its_port(
        endpoint, tmp_path, monkeypatch):
    # a CI run failed so: a launcher killed with SIGKILL had left its files for a port, a later test's router
    # on that port (no auth) got the dead run's password from every client and refused them all
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    credentials_of_a_dead_launcher(endpoint)
    assert list((tmp_path / "creds").glob("*.monitor.json")) and RunCredentials.find(endpoint) is None
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    with Bus(cfg, "test", "router", 0, mode="router", listen=endpoint, token=False):
        with Bus(cfg, "test", "learner", 0) as learner:
            assert learner.session.info.routers_zid()


def test_eight_observers_watch_one_router_and_a_ninth_is_told_why_it_cannot(router):
    """Observers (the monitor, the Foxglove bridge) take the reserved Zenoh ids of common/bus/observers.py, one each."""
    observers = [Bus(router, "test", "monitor", i, token=False, observer=True) for i in range(len(OBSERVER_ZIDS))]
    try:
        assert sorted(str(b.session.zid()) for b in observers) == sorted(OBSERVER_ZIDS)
        with pytest.raises(BusError, match=f"{len(OBSERVER_ZIDS)} observers watch it already"):
            Bus(router, "test", "monitor", 99, token=False, observer=True)
        observers.pop().close()  # one leaves: its id is free again
        observers.append(Bus(router, "test", "monitor", 8, token=False, observer=True))
    finally:
        for b in observers:
            b.close()
