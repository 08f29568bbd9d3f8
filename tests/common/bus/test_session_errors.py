"""A role that cannot reach its router, or cannot listen, says so in one line that names the endpoint and
what to try, without Zenoh's Rust source locations."""

import pytest

from lanebus.common.bus.session import Bus, BusError
from lanebus.common.config import BusConfig


def test_an_unreachable_router_and_a_taken_port_are_named_plainly(endpoint):
    with pytest.raises(BusError) as exc:
        Bus(BusConfig(connect=endpoint, auth=False), "r", "actor", 0)
    said = str(exc.value)
    assert said.startswith(f"could not reach the lanebus router at {endpoint}: ") and ".rs:" not in said
    assert "is `lanebus train` (or `lanebus router`) running there?" in said
    with Bus(BusConfig(connect=endpoint, listen=endpoint, auth=False), "r", "launcher", 0, mode="router",
             listen=endpoint):
        with pytest.raises(BusError) as exc:
            Bus(BusConfig(connect=endpoint, listen=endpoint, auth=False), "r", "launcher", 0, mode="router",
                listen=endpoint)
    said = str(exc.value)
    assert said.startswith(f"could not listen on {endpoint}: ") and ".rs:" not in said
    assert "is another run using it? pass --bus.listen tcp/127.0.0.1:<port>" in said
