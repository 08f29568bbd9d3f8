"""--bus.max-message-mb on real Zenoh sessions on loopback: the router drops a message above it and passes the rest,
and a receiver counts and drops (undecoded) a payload above it that its Zenoh config let through."""

import json
import time

import pytest

from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus, BusError, check_fits, zenoh_config
from lanebus.common.config import BusConfig, ConfigError
from tests.helpers import wait_until

_wait = wait_until


def test_every_session_gets_the_bound_and_a_config_files_own_is_kept(tmp_path):
    key = "transport/link/rx/max_message_size"
    assert json.loads(zenoh_config(BusConfig()).get_json(key)) == 64_000_000
    assert json.loads(zenoh_config(BusConfig(max_message_mb=2), mode="router").get_json(key)) == 2_000_000
    own = tmp_path / "zenoh.json5"
    own.write_text('{transport: {link: {rx: {max_message_size: 12345678}}}}')
    assert json.loads(zenoh_config(BusConfig(config_file=str(own), max_message_mb=2)).get_json(key)) == 12345678
    with pytest.raises(ConfigError, match="--bus.max-message-mb 0.0 is out of range"):
        BusConfig(max_message_mb=0.0)


def test_the_router_drops_a_message_above_the_bound_and_normal_traffic_still_flows(endpoint):
    small = BusConfig(connect=endpoint, listen=endpoint, max_message_mb=1.0)
    got = []
    with Bus(small, "test", "router", 0, mode="router", listen=endpoint, token=False):
        clients = BusConfig(connect=endpoint, listen=endpoint)  # 64 MB: only the router holds the 1 MB bound
        with Bus(clients, "test", "recorder", 0, token=False) as sub:
            sub.subscribe_raw(keys.everything("test"), lambda s: got.append(len(s.payload)))
            with Bus(clients, "test", "actor", 0) as pub_bus:
                pub = pub_bus.publisher(keys.rollout("test", 0))
                for n in (1000, 2_000_000, 500_000, 10):
                    pub.put(b"x" * n)
                assert _wait(lambda: 10 in got)
                time.sleep(0.2)
        assert got == [1000, 500_000, 10]
        assert sub.drops.total == 0  # Zenoh's router dropped it: no receiver saw it


def test_a_receiver_counts_and_drops_a_payload_above_the_bound_before_decoding(router, tmp_path):
    lenient = tmp_path / "zenoh.json5"  # Zenoh itself lets 10 MB through here: the Bus's own check must hold
    lenient.write_text('{transport: {link: {rx: {max_message_size: 10000000}}}}')
    strict = BusConfig(connect=router.connect, listen=router.listen, config_file=str(lenient), max_message_mb=1.0)
    got, raw = [], []
    control = wire.encode(wire.Control(command=wire.Control.NONE, reason="x" * 2_000_000))
    with Bus(strict, "test", "actor", 1, token=False) as sub:
        sub.subscribe(keys.control("test"), "Control", lambda _k, m: got.append(len(m.reason)))
        sub.subscribe_raw(keys.rollouts("test"), lambda s: raw.append(len(s.payload)))
        with Bus(router, "test", "learner", 0) as pub_bus:
            pub_bus.serve(keys.weights("test"), lambda: b"w" * 2_000_000)
            ctl, rollouts = pub_bus.publisher(keys.control("test")), pub_bus.publisher(keys.rollout("test", 0))
            ctl.put(control)
            rollouts.put(b"r" * 2_000_000)
            ctl.put(wire.encode(wire.Control(command=wire.Control.NONE, reason="ok")))
            rollouts.put(b"r" * 10)
            assert _wait(lambda: got == [2] and raw == [10])
            assert sub.query(keys.weights("test"), "Weights", timeout=2.0) is None
        assert sub.drops.counts == {"too_big": 3}


def test_a_learner_whose_weights_no_receiver_takes_is_told_before_it_starts():
    check_fits(BusConfig(max_message_mb=1.0), 900_000, "the weights message")
    with pytest.raises(BusError, match="over --bus.max-message-mb 1 .*--bus.max-message-mb 2 or more"):
        check_fits(BusConfig(max_message_mb=1.0), 1_500_000, "the weights message")
