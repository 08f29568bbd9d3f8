"""What the monitor knows of a run: :class:`RunView` (one run) and :class:`Process` (one role and id in it).

A :class:`Process` holds what its liveliness token and its messages show: whether the token is there and
since when, how often it left and came back, its newest metrics, windowed rates, a running mean of the last
``window`` episode returns and crashes, its rollouts' policy version and process epochs. A :class:`RunView`
holds its processes and, for the run, the messages and bytes per family, the learner's FINISHED, a STOP,
and the curve of episode return against the run's env steps. Both are plain data with the views the
dashboard reads; :class:`lanebus.deploy.observe.monitor_state.MonitorState` fills them.

    view = RunView("demo", first_heard=0.0, last_heard=0.0)
    view.process("actor", 0).mean_return
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field

from lanebus.common.bus import wire

__all__ = ["Process", "RunView", "QUIET_S", "RATE_WINDOW_S", "MAX_PROCESSES"]

QUIET_S = 10.0        # a run with no token up and no message for this long has ended
RATE_WINDOW_S = 10.0  # rates are over the last this many seconds of the messages' own wall time
MAX_PROCESSES = 256   # processes (role, id) per run: a flood of made-up ids is counted, not kept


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
