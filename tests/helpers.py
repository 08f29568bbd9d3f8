"""What many tests share: the repository's root, free loopback ports, joining a run as one of its roles, and the
credential files of a launcher that died."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig

ROOT = Path(__file__).resolve().parents[1]  # the repository's root


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def join_run_as_role(bus_cfg: BusConfig, run: str, role: str, ident: int = 0, token: bool = True,
                     timeout: float = 60.0) -> Bus:
    """A Bus into a run that `train()` is starting, as the run's ``role`` identity (what that role gets; a role
    lanebus has no identity for, e.g. "intruder", gets the replay user's: an insider who may put experience and
    metrics, never the learner's keys or control): waits until the launcher has written them and its router is up."""
    from lanebus.common.bus.credentials import RUN_IDENTITIES, RunCredentials
    from lanebus.common.bus.session import BusError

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
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=60)
