"""Shared fixtures: free loopback ports and a real Zenoh router per test (multicast off)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(autouse=True, scope="session")
def _own_credentials_dir(tmp_path_factory):
    """The suite's runs write and find their bus credentials in a folder of their own, never the user's
    (``$LANEBUS_CREDENTIALS_DIR``; subprocesses inherit it); tests that need one of their own set it again."""
    before = os.environ.get("LANEBUS_CREDENTIALS_DIR")
    os.environ["LANEBUS_CREDENTIALS_DIR"] = str(tmp_path_factory.mktemp("credentials"))
    yield
    if before is None:
        os.environ.pop("LANEBUS_CREDENTIALS_DIR", None)
    else:
        os.environ["LANEBUS_CREDENTIALS_DIR"] = before


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(endpoint):
    """A router on its own free port; yields the BusConfig that clients use to reach it."""
    bus_cfg = BusConfig(connect=endpoint, listen=endpoint)
    with Bus(bus_cfg, run="test", role="router", ident=0, mode="router", listen=endpoint, token=False):
        yield bus_cfg


def join_run_as_role(bus_cfg: BusConfig, run: str, role: str, ident: int = 0, token: bool = True,
                     timeout: float = 60.0) -> Bus:
    """A Bus into a run that `train()` is starting, as the run's ``role`` identity (what that role gets; a role
    lanebus has no identity for, e.g. "intruder", gets the replay user's: an insider who may put experience and
    metrics, never the learner's keys or control): waits until the launcher has written them and its router is up."""
    from lanebus.common.bus.session import BusError
    from lanebus.common.bus.credentials import RUN_IDENTITIES, RunCredentials

    deadline = time.monotonic() + timeout
    while True:
        creds = RunCredentials.load(bus_cfg.connect, role if role in RUN_IDENTITIES else "replay")  # train() writes it first
        try:
            if creds is None:
                raise BusError(f"no run on {bus_cfg.connect} yet")
            return Bus(bus_cfg, run, role, ident, token=token, credentials=creds)
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def credentials_of_a_dead_launcher(endpoint: str, run: str = "local") -> None:
    """A real process writes a run's credential files for ``endpoint`` and dies without removing them, as a
    launcher killed with SIGKILL does (into ``$LANEBUS_CREDENTIALS_DIR``)."""
    code = f"import os; from lanebus.common.bus.credentials import RunCredentials; RunCredentials.create({endpoint!r}, {run!r}); os._exit(0)"
    subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1], check=True, timeout=60)
