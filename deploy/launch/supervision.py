"""Watching a run from the launcher: what it sees on the bus (``_Watch``: liveliness, metrics, FINISHED), waiting
for roles to come up or leave, restarting a crashed one (``_Supervisor``), naming the one that failed, and the
progress bar while the learner works towards the step budget (``show_progress``)."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from lanebus.common.bus import keys, wire
from lanebus.deploy.launch.processes import RunFailed, _Role

__all__ = ["show_progress"]


class _Watch:
    """What the launcher sees of the run: liveliness, the learner's metrics, FINISHED."""

    def __init__(self):
        self.alive: set[tuple[str, int]] = set()
        self.learner: dict[str, float] = {}
        self.finished = threading.Event()
        self.cond = threading.Condition()
        self.checkpoint: Path | None = None
        self.budget: int | None = None  # `collect`: FINISHED counts once the learner's metrics reach it
        self.claimed = False
        self.others: dict[str, dict[str, float]] = {}  # the last metrics of every other role
        self.ignored_finished = 0

    def on_alive(self, key: str, alive: bool) -> None:
        with self.cond:
            (self.alive.add if alive else self.alive.discard)(keys.alive_role(key))
            self.cond.notify_all()

    def on_metrics(self, key: str, msg) -> None:
        """Keep each role's newest metrics. A value that is not a finite number (NaN: "not measured yet", as a
        learner publishes before its first episode or scoring) is left out; a message whose key and role
        disagree, or with a value of 2**53 or more, is refused (WireError, counted by the Bus): the
        progress bar and the summary do arithmetic on them."""
        if key != keys.metrics(key.split("/")[1], msg.role, msg.id):
            raise wire.WireError("role_mismatch", f"metrics of {msg.role}/{msg.id} published on {key}")
        values = {k: v for k, v in msg.values.items() if math.isfinite(v)}
        if not all(abs(v) < 2**53 for v in values.values()):
            raise wire.WireError("too_large", f"metrics of {msg.role}/{msg.id} hold a value of 2**53 or more")
        if msg.role == "learner":
            self.learner = values
            if self.claimed and values.get("learner/env_steps", 0) >= self.budget:
                self.finished.set()
        else:
            self.others[f"{msg.role}/{msg.id}"] = values

    def on_control(self, _key: str, msg) -> None:
        """FINISHED counts only once the learner's checkpoint is there (it is written first): a FINISHED
        published by anyone else is ignored and counted."""
        if msg.command == wire.Control.FINISHED:
            if self.budget is not None:  # collecting: no checkpoint; the learner's count must be at the budget
                self.claimed = True  # its metrics may come a moment later: on_metrics looks again
                done = self.learner.get("learner/env_steps", 0) >= self.budget
            else:
                done = self.checkpoint is not None and self.checkpoint.exists()
            if done:
                self.finished.set()
            else:
                self.ignored_finished += 1


def _wait_alive(watch: _Watch, who: list[tuple[str, int]], roles: list[_Role], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    with watch.cond:
        while not set(who) <= watch.alive:
            for r in roles:
                if r.proc.poll() is not None:
                    raise RunFailed(f"{r.name} exited with code {r.proc.returncode} while starting\n{r.tail()}")
            if time.monotonic() > deadline:
                missing = sorted(set(who) - watch.alive)
                raise RunFailed(f"{missing} did not come up on the bus within {timeout:.0f} s")
            watch.cond.wait(0.1)


def _wait_gone(watch: _Watch, role: str, timeout: float) -> bool:
    """Wait until no liveliness token of ``role`` is on the bus (remote ones included); False if one stayed."""
    deadline = time.monotonic() + timeout
    with watch.cond:
        while any(r == role for r, _ in watch.alive):
            if time.monotonic() > deadline:
                return False
            watch.cond.wait(0.1)
    return True


@dataclass
class _Slot:
    """A supervised role: how to start it again, and the process now in it."""

    name: str
    kind: str          # "actor", "learner" or "recorder": whose restart budget applies
    verb: str          # the `lanebus` verb that runs it
    extra: list[str]   # its arguments; a restart adds ``restart_extra``
    role: "_Role"
    restart_extra: tuple[str, ...] = ()


class _Supervisor:
    """Restarts a crashed actor, learner or recorder (any exit before the run finished), waiting 1, 2, 4 ...
    up to 30 s between one role's restarts, at most ``budgets[kind]`` restarts per role: an actor comes back
    as a new process under its id; the learner from its resume state (``--resume``), catching up from the
    archive; the recorder into the next archive piece. A role past its budget ends the run with the
    failing role named. Every restart is logged and kept (summary.json's ``restarts``)."""

    def __init__(self, budgets: dict[str, int], start, out, t0: float, slots: list[_Slot]):
        self.budgets, self.start, self.out, self.t0 = budgets, start, out, t0
        self.slots = {s.name: s for s in slots}
        self.restarts: dict[str, list[dict]] = {}
        self.pending: dict[str, float] = {}  # slot name -> when to start it again

    def role(self, name: str) -> "_Role":
        return self.slots[name].role

    def check(self, roles: list) -> None:
        for slot in self.slots.values():
            proc = slot.role.proc
            if proc.poll() is None or slot.name in self.pending:
                continue
            past = self.restarts.setdefault(slot.name, [])
            budget = self.budgets.get(slot.kind, 0)
            if len(past) >= budget:
                flag = f"--{slot.kind}-restarts {budget}"
                raise RunFailed((f"{slot.name} failed {len(past) + 1} times ({flag})\n" if past else "")
                                + _which_failed(roles, settle_s=0.0 if past else 2.0, culprit=slot.role))
            delay = min(2.0 ** len(past), 30.0)
            past.append({"exit_code": proc.returncode, "at_s": round(time.monotonic() - self.t0, 1),
                         "restart_after_s": delay})
            self.out(f"\nlanebus: {slot.name} exited with code {proc.returncode}; restarting it in {delay:.0f} s "
                     f"(restart {len(past)} of {budget})")
            self.pending[slot.name] = time.monotonic() + delay
        for name, when in list(self.pending.items()):
            if time.monotonic() >= when:
                slot = self.slots[name]
                slot.role.end()
                roles.remove(slot.role)
                slot.role = self.start(slot.name, slot.verb, slot.extra + list(slot.restart_extra))
                del self.pending[name]


def _which_failed(roles: list[_Role], settle_s: float = 2.0, culprit: _Role | None = None) -> str:
    """Name the role that failed, not the first one seen gone: when the learner crashes, the actors
    notice it left and exit cleanly, often before the launcher looks. A role with a non-zero exit code
    is blamed first (learner, recorder, then actors); the others' states follow."""
    deadline = time.monotonic() + settle_s
    while time.monotonic() < deadline and any(r.proc.poll() is None for r in roles):
        time.sleep(0.1)
    exited = [r for r in roles if r.proc.poll() is not None]
    if culprit is None or culprit.proc.returncode == 0:
        culprit = next((r for r in exited if r.proc.returncode != 0), culprit or exited[0])
    others = ", ".join(f"{r.name} {'exited with code ' + str(r.proc.returncode) if r.proc.poll() is not None else 'running'}"
                       for r in roles if r is not culprit)
    return (f"{culprit.name} exited with code {culprit.proc.returncode} before the run finished"
            f"{' (then: ' + others + ')' if others else ''}\n{culprit.tail()}")


def show_progress(watch: _Watch, supervisor: _Supervisor, roles: list[_Role], steps: int, quiet: bool,
                  desc: str, resumed: bool) -> None:
    """Until the run finishes: the learner's env steps against ``steps`` as a progress bar (with its episodes,
    return, steps/s, updates and policy version), a crashed role restarted every 0.25 s. A resumed run's bar
    counts steps/s and time left from the resumed learner's first steps."""
    with tqdm(total=steps, unit="step", disable=quiet, dynamic_ncols=True, desc=desc) as bar:
        rebased = False
        while not watch.finished.wait(0.25):
            supervisor.check(roles)
            m = watch.learner
            if resumed and not rebased and m.get("learner/env_steps", 0) > 0:
                rebased = True  # steps/s and time left count from the resumed learner's first steps
                if not quiet:  # (a disabled tqdm has no counters to reset)
                    bar.reset()
                    bar.initial = min(int(m["learner/env_steps"]), steps)
            bar.n = min(int(m.get("learner/env_steps", 0)), steps)
            bar.set_postfix({"episodes": int(m.get("learner/episodes", 0)),
                             "return": f"{m.get('charts/mean_return', float('nan')):.2f}",
                             "steps/s": f"{m.get('learner/steps_per_s', 0):.0f}",
                             "updates": int(m.get("learner/updates", 0)),
                             "version": int(m.get("policy/version", 0))}, refresh=False)
            bar.refresh()
        bar.n = steps
        bar.refresh()
