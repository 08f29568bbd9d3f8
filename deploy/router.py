"""``lanebus router``: a Zenoh router on its own, for runs that span hosts or follow one another.

It is the router `lanebus train` embeds, without a run: it listens on ``--bus.listen``, applies
``--bus.config-file`` (TLS, user/password, access control; see deploy/README.md) when given, and
stays up across runs until Ctrl-C or SIGTERM. `lanebus train --bus.connect ENDPOINT` then uses it
(``--bus.router external``, the default when --bus.connect is given and --bus.listen is not), and
roles started by hand on any host join a run by connecting to it. Without a config file it admits
anyone who can reach the endpoint: bind it to an interface only the run's hosts can reach.

    lanebus router --bus.listen tcp/0.0.0.0:7450
"""

from __future__ import annotations

import dataclasses
import sys
import threading

from common.bus import Bus
from common.config import BusConfig

__all__ = ["run_router"]


def run_router(bus: BusConfig, stop: threading.Event | None = None) -> None:
    """Serve until ``stop`` is set or the process is interrupted (KeyboardInterrupt)."""
    stop = stop or threading.Event()
    plain = bus if bus.config_file else dataclasses.replace(bus, auth=False)  # no run: no per-run credentials
    with Bus(plain, "router", "router", 0, mode="router", listen=bus.listen, token=False):
        how = f"config {bus.config_file}" if bus.config_file else "no auth: anyone who reaches it may join"
        print(f"lanebus router: listening on {bus.listen} ({how}); Ctrl-C stops it", file=sys.stderr, flush=True)
        while not stop.wait(1.0):
            pass
