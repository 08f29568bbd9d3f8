"""``lanebus router``: a Zenoh router on its own, for runs that span hosts or follow one another.

It is the router `lanebus train` embeds, without a run: it listens on ``--bus.listen``, applies
``--bus.config-file`` (TLS, user/password, access control; see docs/deploying.md) when given, and
stays up across runs until Ctrl-C or SIGTERM. `lanebus train --bus.connect ENDPOINT` then uses it
(``--bus.router external``, the default when --bus.connect is given and --bus.listen is not), and
roles started by hand on any host join a run by connecting to it. Without a config file it admits
anyone who can reach the endpoint: bind it to an interface only the run's hosts can reach.

    lanebus router --bus.listen tcp/0.0.0.0:7450
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading

from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig

__all__ = ["run_router"]


def run_router(bus: BusConfig, stop: threading.Event | None = None) -> None:
    """Serve until ``stop`` is set; Ctrl-C or SIGTERM ends the process at once (exit code 130).

    An interrupted router does not close its session: Zenoh would wait for the links of clients that
    went away without closing theirs (roles end with ``os._exit``) for up to the lease, 60 s. The
    process ends and the OS closes its sockets; its clients see the router gone."""
    stop = stop or threading.Event()
    # Ctrl-C must stop it even where SIGINT came ignored (a shell's background job, nohup): Python then
    # installs no handler of its own
    signal.signal(signal.SIGINT, signal.default_int_handler)
    plain = bus if bus.config_file else dataclasses.replace(bus, auth=False)  # no run: no per-run credentials
    router = Bus(plain, "router", "router", 0, mode="router", listen=bus.listen, token=False)
    how = f"config {bus.config_file}" if bus.config_file else "no auth: anyone who reaches it may join"
    print(f"lanebus router: listening on {bus.listen} ({how}); Ctrl-C stops it", file=sys.stderr, flush=True)
    try:
        while not stop.wait(1.0):
            pass
    except KeyboardInterrupt:
        print("lanebus router: stopped", file=sys.stderr, flush=True)
        os._exit(130)
    router.close()
