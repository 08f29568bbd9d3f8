"""The monitor's options and its only contact with the bus.

:class:`MonitorConfig` is ``lanebus monitor``'s flags (``--run``, ``--refresh``, ``--window``, ``--bus.*``);
:func:`monitor_credential` picks what the monitor presents: the run's read-only monitor user, or nothing.

:class:`MonitorFeed` is a Zenoh session that declares no liveliness token, no publisher and no queryable,
under an observer's Zenoh id (common/bus/observers.py: a monitor that falls behind loses its own copies and
never holds up the run), presenting the run's read-only monitor user (or nothing), with one subscriber on
``lanebus/*/**`` and one liveliness subscriber on ``lanebus/*/alive/**`` (one run's, with ``--run``), both
feeding a :class:`~lanebus.deploy.observe.monitor_state.MonitorState`.

    with MonitorFeed(MonitorConfig(), state) as feed:
        feed.maintain()
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Callable

from lanebus.common.bus import keys
from lanebus.common.bus.credentials import Credential, RunCredentials
from lanebus.common.bus.session import Bus, BusError
from lanebus.common.config import BusConfig
from lanebus.common.config.options import ConfigError, check_ranges, from_dict, option, overrides_from_args
from lanebus.deploy.observe.monitor_state import MonitorState

__all__ = ["MonitorConfig", "MonitorFeed", "check_run_flag", "monitor_config", "monitor_credential", "RETRY_S"]

log = logging.getLogger("lanebus.monitor")


@dataclass(frozen=True)
class MonitorConfig:
    run: str = option("", "follow only this run (empty: whichever run is on the bus; a run that starts later "
                          "takes over, and the header names the one shown)")
    refresh: float = option(2.0, "frames drawn per second", above=0, at_most=30)
    window: int = option(20, "episodes in each running mean of return and crash rate", at_least=1)
    bus: BusConfig = option(BusConfig(), "Zenoh wiring")

    def __post_init__(self):
        check_ranges(self)
        check_run_flag(self.run)


def check_run_flag(run: str) -> None:
    """ConfigError naming --run unless it is empty (every run) or a valid run name."""
    if run:
        try:
            keys.validate_run_name(run)
        except ValueError as exc:
            raise ConfigError(f"--run: {exc}") from None


def monitor_config(args) -> MonitorConfig:
    """The monitor flags of the command line (ConfigError names a bad one)."""
    return from_dict(MonitorConfig, overrides_from_args(args))


def monitor_credential(bus: BusConfig) -> tuple[BusConfig, Credential | None]:
    """What the monitor presents: the run's read-only monitor user if this user started the run on
    ``bus.connect``; otherwise nothing (never a role's credentials, even in a role's environment).
    ``--bus.config-file`` or ``--bus.auth false``: lanebus adds no credentials at all."""
    if bus.config_file or not bus.auth:
        return bus, None
    found = RunCredentials.find_monitor(bus.connect)
    if found is not None:
        return bus, found[0]
    return replace(bus, auth=False), None  # auth=False: zenoh_config adds nobody's credentials


RETRY_S = 2.0  # how often the feed tries again to reach a router that is not there (yet)


class MonitorFeed:
    """The bus side of the monitor: a session that declares no token, no publisher and no queryable (and whose
    monitor user the run's router would refuse one anyway), with a subscriber on every run's messages (or
    ``cfg.run``'s) and on their liveliness tokens, feeding ``state``. ``listeners`` get every raw sample
    too, ``(key, payload)``: another consumer of the same stream (a bridge to another viewer) hangs on there.

    :meth:`maintain` keeps a session open across runs: it tries again every RETRY_S s while no router answers
    (the monitor started before the run, whose launcher is the router), and opens a new session when the
    credentials for the endpoint change (a new run there: ``lanebus train`` makes new passwords per run). A
    router that goes and comes back without new credentials is reconnected to by Zenoh itself."""

    def __init__(self, cfg: MonitorConfig, state: MonitorState):
        self.cfg, self.state = cfg, state
        self.listeners: list[Callable[[str, bytes], None]] = []
        self.bus: Bus | None = None
        self.error = ""  # why there is no session now ('' while there is one)
        self.sessions = 0
        self._used: tuple[BusConfig, Credential | None] | None = None
        self._next_try = 0.0

    def open(self) -> "MonitorFeed":
        """Open the session now; BusError if the router cannot be reached or refuses it."""
        self._open(monitor_credential(self.cfg.bus))
        return self

    def _open(self, wanted: tuple[BusConfig, Credential | None]) -> None:
        bus_cfg, credential = wanted
        run = self.cfg.run
        # token=False and nothing declared but subscribers: the monitor puts nothing into the run
        bus = Bus(bus_cfg, run or "monitor", "monitor", token=False, credentials=credential, observer=True)
        self.state.started = self.state.clock()
        bus.subscribe_raw(keys.everything(run) if run else keys.every_run(), self._on_sample)
        bus.watch_alive(keys.all_alive(run) if run else keys.every_run_alive(), self._on_alive)
        self.bus, self._used, self.error = bus, wanted, ""
        self.sessions += 1

    def maintain(self, now: float | None = None) -> bool:
        """(Re)open the session if it is due (see the class); True while one is open."""
        now = time.monotonic() if now is None else now
        wanted = monitor_credential(self.cfg.bus)
        if self.bus is not None and wanted != self._used:
            log.info("monitor: the credentials for %s changed (a new run); opening a new session",
                     self.cfg.bus.connect)
            self.close()
            self._next_try = 0.0
        if self.bus is None and now >= self._next_try:
            try:
                self._open(wanted)
            except BusError as exc:
                self.error = str(exc)
                self._next_try = now + RETRY_S
        return self.bus is not None

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            data = sample.payload.to_bytes()
        except Exception as exc:  # noqa: BLE001
            self.state.drops.drop("unreadable", key, repr(exc))
            return
        self.state.on_sample(key, data)
        for listener in self.listeners:
            try:
                listener(key, data)
            except Exception:  # noqa: BLE001 -- a listener's failure must not stop Zenoh's delivery thread
                log.exception("monitor listener failed on %s", key)

    def _on_alive(self, key: str, alive: bool) -> None:
        try:
            self.state.on_alive(key, alive)
        except Exception:  # noqa: BLE001
            log.exception("monitor: liveliness event on %s failed", key)

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()
            self.bus, self._used = None, None
            self.state.session_closed()

    def __enter__(self) -> "MonitorFeed":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()
