"""Shared fixtures: free loopback ports and a real Zenoh router per test (multicast off)."""

from __future__ import annotations

import socket

import pytest

from common.bus import Bus
from common.config import BusConfig


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(endpoint):
    """A router on its own free port; yields the BusConfig that clients use to reach it."""
    bus_cfg = BusConfig(connect=endpoint, listen=endpoint)
    with Bus(bus_cfg, run="test", role="router", ident=0, mode="router", listen=endpoint, token=False):
        yield bus_cfg
