"""``lanebus monitor``'s model: what a run looks like, built only from the messages it puts on the bus.

:class:`MonitorState` is fed raw samples (``on_sample(key, payload)``: it decodes them itself), decoded
messages (``on_message(key, msg)``) and liveliness events (``on_alive(key, alive)``), and keeps, per run
(:class:`RunView`) and per process (:class:`Process`, one per role and id): whether its liveliness token is
there and since when, how often it left and came back, its newest metrics, windowed rates, a running mean of
the last ``window`` episode returns and crashes, its rollouts' policy version and process epochs
(``Rollout.actor_epoch``), and for the run the messages and bytes per family, the learner's FINISHED, a STOP,
and the curve of episode return against the run's env steps. It does no I/O and needs no terminal
(``deploy/observe/monitor_view.py`` draws it); a message that does not decode, sits on a key that is not a lanebus
key, or does not agree with its key is counted by kind (``dropped``) and never used.

:class:`MonitorFeed` is the monitor's only contact with the bus: a Zenoh session that declares no liveliness
token, no publisher and no queryable, under an observer's Zenoh id (common/bus/observers.py: a monitor that falls
behind loses its own copies and never holds up the run), presenting the run's read-only monitor user (or nothing), with one
subscriber on ``lanebus/*/**`` and one liveliness subscriber on ``lanebus/*/alive/**`` (one run's, with
``--run``). A replay (``lanebus replay``) publishes archived bytes on the same keys, so the monitor shows it as
it showed the live run, minus the liveliness tokens, which are not archived.

    state = MonitorState()
    state.on_alive("lanebus/demo/alive/actor/0", True)
    state.on_sample("lanebus/demo/metrics/actor/0", payload)
    state.current().actors()[0].mean_return
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field, replace
from typing import Callable

from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus, BusError, DropCounter
from lanebus.common.config import BusConfig
from lanebus.common.bus.credentials import Credential, RunCredentials
from lanebus.common.config.options import ConfigError, check_ranges, from_dict, option, overrides_from_args

__all__ = ["MonitorConfig", "MonitorState", "RunView", "Process", "MonitorFeed", "monitor_config", "RETRY_S",
           "monitor_credential", "QUIET_S"]

log = logging.getLogger("lanebus.monitor")

QUIET_S = 10.0        # a run with no token up and no message for this long has ended
INITIAL_S = 1.0       # tokens seen this soon after the monitor started were there before it
RATE_WINDOW_S = 10.0  # rates are over the last this many seconds of the messages' own wall time
MAX_RUNS = 32         # runs remembered at once (the least recently heard one goes first)
MAX_PROCESSES = 256   # processes (role, id) per run: a flood of made-up ids is counted, not kept
MAX_CURVE = 4096      # points of the return curve; past it every other point goes
# the families the monitor decodes; the others (weights: ~0.3 MB each) are only counted
DECODED = frozenset({"metrics", "rollout", "fitness", "status", "control", "generation", "credit"})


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


class _Series:
    """(time, value) samples over the last ``window`` seconds; ``rate()`` is their slope."""

    def __init__(self, window: float = RATE_WINDOW_S):
        self.window = window
        self.samples: deque[tuple[float, float]] = deque()

    def add(self, t: float, value: float) -> None:
        if not (math.isfinite(t) and math.isfinite(value)):
            return
        if self.samples and t < self.samples[-1][0]:  # the clock went back (another process, a bad stamp)
            self.samples.clear()
        self.samples.append((t, value))
        while len(self.samples) > 2 and t - self.samples[1][0] >= self.window:
            self.samples.popleft()

    def rate(self) -> float | None:
        if len(self.samples) < 2:
            return None
        (t0, v0), (t1, v1) = self.samples[0], self.samples[-1]
        return (v1 - v0) / (t1 - t0) if t1 - t0 >= 0.5 else None


@dataclass
class Process:
    """One process slot of a run, ``role``/``ident``, as its token and its messages show it."""

    role: str
    ident: int
    window: int = 20
    alive: bool = False
    token_seen: bool = False
    since: float | None = None        # monotonic time its token (last) appeared
    before_monitor: bool = False      # the token was already there when the monitor started: since is a bound
    left_at: float | None = None      # monotonic time its token went
    comebacks: int = 0                # its token left and came back
    unseen: bool = False              # the monitor's own session closed while the token was up: unknown since
    epochs: list[int] = field(default_factory=list)  # distinct Rollout.actor_epoch, in the order seen
    counter_resets: int = 0           # its env-step count went back (a new process under the id)
    steps_base: float = 0.0           # env steps of its earlier processes
    episodes_base: float = 0.0        # episodes of its earlier processes
    values: dict[str, float] = field(default_factory=dict)  # its newest metrics
    has_metrics: bool = False
    heard_at: float | None = None     # monotonic time of its last message
    messages: int = 0
    rollouts: int = 0
    fitness: int = 0
    rollout_version: int | None = None
    episodes_seen: int = 0
    final: bool = False               # its metrics said <role>/final
    returns: deque = field(init=False)
    crashes: deque = field(init=False)
    steps: _Series = field(default_factory=_Series, init=False)
    updates: _Series = field(default_factory=_Series, init=False)

    def __post_init__(self):
        self.returns = deque(maxlen=self.window)
        self.crashes = deque(maxlen=self.window)

    @property
    def name(self) -> str:
        return f"{self.role}/{self.ident}"

    def value(self, name: str) -> float | None:
        return self.values.get(name)

    @property
    def restarts(self) -> int:
        """Times a new process took this slot: its token came back, its rollouts' epoch changed, its counters
        went back to 0, or (the learner) it says so itself; each sign counts the same event, so the most."""
        said = int(self.values.get(f"{self.role}/restarts", 0))
        return max(self.comebacks, max(len(self.epochs) - 1, 0), self.counter_resets, said)

    @property
    def env_steps(self) -> float:
        """Env steps of every process of this slot (a restarted actor counts from 0 again)."""
        return self.steps_base + self.values.get("actor/env_steps", 0.0)

    @property
    def episodes(self) -> float:
        return self.episodes_base + self.values.get("actor/episodes", 0.0)

    @property
    def steps_per_s(self) -> float | None:
        """Env steps per second over the last RATE_WINDOW_S s, else the process's own average."""
        recent = self.steps.rate()
        return recent if recent is not None else self.values.get("actor/steps_per_s")

    @property
    def updates_per_s(self) -> float | None:
        recent = self.updates.rate()
        return recent if recent is not None else self.values.get("learner/updates_per_s")

    @property
    def mean_return(self) -> float | None:
        return sum(self.returns) / len(self.returns) if self.returns else None

    @property
    def crash_rate(self) -> float | None:
        return sum(self.crashes) / len(self.crashes) if self.crashes else None

    def dropped(self) -> dict[str, float]:
        """Its own ``bus/dropped/<reason>`` counts: the messages it refused, by reason."""
        prefix = "bus/dropped/"
        return {k[len(prefix):]: v for k, v in self.values.items() if k.startswith(prefix) and v}


@dataclass
class RunView:
    """Everything the monitor knows of one run."""

    name: str
    first_heard: float
    last_heard: float
    window: int = 20
    processes: dict[tuple[str, int], Process] = field(default_factory=dict)
    messages: Counter = field(default_factory=Counter)   # per family
    bytes: Counter = field(default_factory=Counter)      # per family
    dropped: Counter = field(default_factory=Counter)    # what the monitor itself refused, by kind
    finished: str = ""                                   # the learner's FINISHED reason
    stopped: str = ""                                    # a STOP seen on control: for whom and why
    generation: int | None = None
    credit: tuple[int, int] | None = None                # (insert_limit, inserted)
    curve: list[tuple[float, float]] = field(default_factory=list)  # (run env steps, episode return)
    returns: deque = field(init=False)                   # the run's last ``window`` returns, every actor
    crashes: deque = field(init=False)
    episodes: int = 0

    def __post_init__(self):
        self.returns = deque(maxlen=self.window)
        self.crashes = deque(maxlen=self.window)

    def process(self, role: str, ident: int) -> Process:
        p = self.processes.get((role, ident))
        if p is None:
            if len(self.processes) >= MAX_PROCESSES:
                raise wire.WireError("too_many_processes", f"run {self.name} already has {MAX_PROCESSES}")
            p = self.processes[(role, ident)] = Process(role, ident, self.window)
        return p

    def of_role(self, role: str) -> list[Process]:
        return [p for _, p in sorted(self.processes.items()) if p.role == role]

    def actors(self) -> list[Process]:
        """The actors that publish metrics or hold a token (not ids seen only on rollout keys)."""
        return [p for p in self.of_role("actor") if p.has_metrics or p.token_seen]

    def unconfirmed_actor_ids(self) -> int:
        """Actor ids seen only on rollout or fitness keys: no metrics, no token (forged or garbage, mostly)."""
        return sum(1 for p in self.of_role("actor") if not (p.has_metrics or p.token_seen))

    def one(self, role: str) -> Process | None:
        found = [p for p in self.of_role(role) if p.has_metrics or p.token_seen]
        return found[0] if found else None

    def shown_processes(self) -> list[Process]:
        order = {"launcher": 0, "recorder": 1, "learner": 2, "actor": 3}
        return sorted((p for p in self.processes.values() if p.has_metrics or p.token_seen),
                      key=lambda p: (order.get(p.role, 4), p.role, p.ident))

    @property
    def env_steps(self) -> float:
        return sum(p.env_steps for p in self.of_role("actor"))

    def newest_version(self) -> float | None:
        """The newest policy version any process reports (the learner's metrics come less often than an
        actor's, which may already act with a newer one): what an actor's lag is counted from."""
        found = [p.values["policy/version"] for p in self.shown_processes() if "policy/version" in p.values]
        return max(found) if found else None

    @property
    def mean_return(self) -> float | None:
        return sum(self.returns) / len(self.returns) if self.returns else None

    def any_alive(self) -> bool:
        return any(p.alive for p in self.processes.values())

    def tokens_seen(self) -> bool:
        return any(p.token_seen for p in self.processes.values())

    def ended(self, now: float) -> bool:
        """No token up, and either the tokens it had went or nothing came for QUIET_S (a replay has no tokens)."""
        if self.any_alive():
            return False
        return self.tokens_seen() or now - self.last_heard >= QUIET_S

    def phase(self, now: float) -> str:
        """'running', 'finished' (budget reached, roles still up), 'stopping' (a STOP for every role went out),
        or 'ended' (every token gone; a replay: nothing heard for QUIET_S)."""
        if self.ended(now):
            return "ended"
        if self.stopped and self.stopped.startswith("all"):
            return "stopping"
        return "finished" if self.finished else "running"

    def rejected(self) -> dict[str, dict[str, float]]:
        """reason -> {process name: count}: every role's ``bus/dropped/<reason>`` (what it refused and never
        used; the recorder archives what it refuses raw, and counts it as ``recorder/rejected``)."""
        out: dict[str, dict[str, float]] = {}
        for p in self.shown_processes():
            for reason, n in p.dropped().items():
                out.setdefault(reason, {})[p.name] = n
        return dict(sorted(out.items()))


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
                if family not in DECODED:
                    return
                if msg is None:
                    msg = wire.decode(type_name, payload)
                elif type(msg).DESCRIPTOR.name != type_name:
                    raise wire.WireError("wrong_type", f"a {type(msg).DESCRIPTOR.name} on {key}")
                self._take(view, key, family, msg, now)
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

    def _take(self, view: RunView, key: str, family: str, msg, now: float) -> None:
        if family == "metrics":
            self._metrics(view, key, msg, now)
        elif family in ("rollout", "fitness"):
            ident = keys.key_actor_id(key)
            if ident is None or ident != msg.actor_id:
                raise wire.WireError("actor_mismatch", f"actor {msg.actor_id}'s {family} on {key}")
            p = view.process("actor", ident)
            p.heard_at, p.messages = now, p.messages + 1
            if family == "fitness":
                p.fitness += 1
                return
            p.rollouts += 1
            epoch = int(msg.actor_epoch)
            if epoch and epoch not in p.epochs:  # a late piece of an earlier process is not a restart
                p.epochs.append(epoch)
            if not p.epochs or epoch == p.epochs[-1]:
                p.rollout_version = int(msg.policy_version)
        elif family == "status":
            if msg.command == wire.Control.FINISHED:
                view.finished = msg.reason or "FINISHED"
        elif family == "control":
            if msg.command == wire.Control.STOP:
                view.stopped = f"{msg.role or 'all'}: {msg.reason}" if msg.reason else (msg.role or "all")
        elif family == "generation":
            view.generation = int(msg.generation)
        elif family == "credit":
            view.credit = (int(msg.insert_limit), int(msg.inserted))

    def _metrics(self, view: RunView, key: str, msg, now: float) -> None:
        role, ident = keys.metrics_source(key)
        if msg.role != role or msg.id != ident:
            raise wire.WireError("role_mismatch", f"metrics of {msg.role}/{msg.id} published on {key}")
        values = {k: float(v) for k, v in msg.values.items() if math.isfinite(v)}  # NaN: not measured yet
        p = view.process(role, ident)
        p.heard_at, p.messages, p.has_metrics = now, p.messages + 1, True
        before, after = p.values.get("actor/env_steps"), values.get("actor/env_steps")
        if before is not None and after is not None and after < before:  # a new process under this id
            p.counter_resets += 1
            p.steps_base += before
            p.episodes_base += p.values.get("actor/episodes", 0.0)
        p.values = values
        t = float(msg.wall_time) if msg.wall_time else now
        if "actor/env_steps" in values:
            p.steps.add(t, p.env_steps)
        if "learner/updates" in values:
            p.updates.add(t, values["learner/updates"])
        if values.get(f"{role}/final"):
            p.final = True
        ret = values.get("charts/episodic_return")
        if ret is not None:
            p.returns.append(ret)
            view.returns.append(ret)
            p.episodes_seen += 1
            view.episodes += 1
            crashed = values.get("charts/crashed")
            if crashed is not None:
                p.crashes.append(crashed)
                view.crashes.append(crashed)
            view.curve.append((view.env_steps, ret))
            if len(view.curve) > MAX_CURVE:
                view.curve[:] = view.curve[::2]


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
