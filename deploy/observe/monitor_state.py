"""The monitor's state: every run heard on the bus, fed sample by sample, and which one is shown.

:class:`MonitorState` is fed raw samples (``on_sample(key, payload)``: it decodes them itself), decoded
messages (``on_message(key, msg)``) and liveliness events (``on_alive(key, alive)``); it keeps a
:class:`~lanebus.deploy.observe.monitor_model.RunView` per run (at most MAX_RUNS, the least recently heard
going first), follows each process's token, and hands each message to
``deploy/observe/monitor_decode.py``. A message that does not decode, sits on a key that is not a lanebus
key, or does not agree with its key is counted by kind (``drops``, and the run's ``dropped``) and never used.

    state = MonitorState()
    state.on_alive("lanebus/demo/alive/actor/0", True)
    state.on_sample("lanebus/demo/metrics/actor/0", payload)
    state.current().actors()[0].mean_return
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import DropCounter
from lanebus.deploy.observe.monitor_decode import take_sample
from lanebus.deploy.observe.monitor_model import QUIET_S, RunView

__all__ = ["MonitorState", "INITIAL_S", "MAX_RUNS"]

log = logging.getLogger("lanebus.monitor")

INITIAL_S = 1.0       # tokens seen this soon after the monitor started were there before it
MAX_RUNS = 32         # runs remembered at once (the least recently heard one goes first)


class MonitorState:
    """Every run heard on the bus, and which one is shown. Thread-safe: Zenoh calls ``on_*`` from its
    threads; a view reads under ``lock``."""

    def __init__(self, run: str = "", window: int = 20, clock: Callable[[], float] = time.monotonic):
        self.pinned, self.window, self.clock = run, window, clock
        self.runs: dict[str, RunView] = {}
        self.lock = threading.RLock()
        self.started = clock()
        self.drops = DropCounter("monitor")      # every message the monitor refused, by kind (logged once each)
        self.other_runs = 0                      # messages of runs other than the pinned one, ignored
        self.samples = 0

    # -- what is shown ---------------------------------------------------------------------------
    def current(self, now: float | None = None) -> RunView | None:
        """The pinned run; else the newest run (first heard last) among those still up or heard from in the
        last QUIET_S s, or, when none is, the one heard from last."""
        now = self.clock() if now is None else now
        with self.lock:
            if self.pinned:
                return self.runs.get(self.pinned)
            if not self.runs:
                return None
            active = [r for r in self.runs.values() if r.any_alive() or now - r.last_heard < QUIET_S]
            if active:
                return max(active, key=lambda r: (r.first_heard, r.name))
            return max(self.runs.values(), key=lambda r: (r.last_heard, r.name))

    # -- what comes in -----------------------------------------------------------------------------
    def on_sample(self, key: str, payload: bytes, now: float | None = None) -> None:
        """A raw sample as it crossed the bus: counted, and decoded if the monitor uses its family."""
        self._handle(key, payload, None, now)

    def on_message(self, key: str, msg, now: float | None = None) -> None:
        """A message already decoded (tests; anything that reads messages from elsewhere)."""
        self._handle(key, None, msg, now)

    def on_alive(self, key: str, alive: bool, now: float | None = None, initial: bool | None = None) -> None:
        """A liveliness token appeared (``alive``) or went. ``initial``: it was there before the monitor
        started (default: it came within INITIAL_S of the start, as Zenoh sends the present tokens first)."""
        now = self.clock() if now is None else now
        with self.lock:
            try:
                run = keys.run_of(key)
                role, ident = keys.alive_role(key)
                view = self._run(run, now)
                if view is None:
                    return
                p = view.process(role, ident)
            except wire.WireError as exc:
                self.drops.drop(exc.kind, key, str(exc))
                return
            except ValueError as exc:
                self.drops.drop("bad_key", key, str(exc))
                return
            view.last_heard = max(view.last_heard, now)
            if alive:
                if p.token_seen and not p.alive and not p.unseen:
                    p.comebacks += 1
                if not p.alive:
                    p.alive, p.since, p.left_at = True, now, None
                    p.before_monitor = (now - self.started < INITIAL_S) if initial is None else initial
                p.token_seen, p.unseen = True, False
            elif p.alive:
                p.alive, p.left_at = False, now

    def session_closed(self, now: float | None = None) -> None:
        """The monitor closed its own session: no token is known to be up any more (the next session's
        first tokens are the ones still there, and are no restarts)."""
        now = self.clock() if now is None else now
        with self.lock:
            for run in self.runs.values():
                for p in run.processes.values():
                    if p.alive:
                        p.alive, p.left_at, p.unseen = False, now, True

    # -- the work ------------------------------------------------------------------------------------
    def _run(self, run: str, now: float) -> RunView | None:
        if self.pinned and run != self.pinned:
            self.other_runs += 1
            return None
        view = self.runs.get(run)
        if view is None:
            if len(self.runs) >= MAX_RUNS:
                oldest = min(self.runs.values(), key=lambda r: r.last_heard)
                del self.runs[oldest.name]
            view = self.runs[run] = RunView(run, now, now, self.window)
        return view

    def _handle(self, key: str, payload: bytes | None, msg, now: float | None) -> None:
        now = self.clock() if now is None else now
        with self.lock:
            self.samples += 1
            view = None
            try:
                run, family, type_name = keys.run_of(key), keys.family(key), keys.message_type(key)
            except ValueError as exc:
                self.drops.drop("bad_key", key, str(exc))
                return
            try:
                view = self._run(run, now)
                if view is None:
                    return
                view.last_heard = now
                view.messages[family] += 1
                view.bytes[family] += len(payload) if payload is not None else msg.ByteSize()
                take_sample(view, key, family, type_name, payload, msg, now)
            except wire.WireError as exc:
                self._drop(view, exc.kind, key, str(exc))
            except ValueError as exc:
                self._drop(view, "bad_key_or_value", key, str(exc))
            except Exception as exc:  # noqa: BLE001 -- a bad message must never stop the monitor
                log.exception("monitor: handling %s failed", key)
                self._drop(view, "handler_error", key, repr(exc))

    def _drop(self, view: RunView | None, kind: str, key: str, detail: str) -> None:
        self.drops.drop(kind, key, detail)
        if view is not None:
            view.dropped[kind] += 1
