"""``lanebus train``: a whole local run, each role its own OS process, talking only over Zenoh.

The launcher embeds the run's Zenoh router (listening on ``bus.listen``),
starts the recorder, then the learner, then the actors (waiting for each
one's liveliness token), shows a progress bar from the learner's metrics,
and when the learner reaches the budget stops everyone in order (actors,
learner, recorder) and evaluates the checkpoint on fixed seeds.

    summary = train(RunConfig(steps=2000))
    print(summary["run_dir"], summary["eval"])
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

from actors.evaluate import evaluate_run, format_eval
from common import keys, wire
from common.bus import Bus
from common.config import DEFAULT_ENDPOINT, BusConfig, RunConfig, auto_actor_count, check_actor_count
from common.credentials import ROLE_CREDENTIALS_ENV, RunCredentials
from common.options import dumps_json
from common.run_folder import RunFolder

__all__ = ["train", "RunFailed", "format_eval", "format_summary"]


class RunFailed(RuntimeError):
    """A role process died or never came up; the message holds the tail of its log."""


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the launcher dies, however it dies (Linux).

    A killed launcher takes the run's router with it, and Zenoh clients do not hear that
    their peers' liveliness tokens are gone; without this the roles would run on as orphans.
    SIGTERM lets each role finish cleanly (the recorder finishes its archive).
    """
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class _Role:
    def __init__(self, name: str, argv: list[str], log_path: Path, env: dict | None = None):
        self.name, self.log_path = name, log_path
        self._log = open(log_path, "ab")  # a restarted role appends to its log
        self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                     preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    def failed(self) -> bool:
        return self.proc.poll() not in (None, 0)

    def tail(self, lines: int = 25) -> str:
        self._log.flush()
        text = self.log_path.read_text(errors="replace").splitlines()[-lines:]
        return f"--- last lines of {self.log_path} ---\n" + "\n".join(text)

    def wait(self, timeout: float) -> bool:
        try:
            self.proc.wait(timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def end(self, timeout: float = 10.0) -> None:
        """Ask the process (ours, by pid) to end; kill it if it does not."""
        if self.proc.poll() is None:
            self.proc.terminate()
            if not self.wait(timeout):
                self.proc.kill()
                self.proc.wait()
        self._log.close()


class _Watch:
    """What the launcher sees of the run: liveliness, the learner's metrics, FINISHED."""

    def __init__(self):
        self.alive: set[tuple[str, int]] = set()
        self.learner: dict[str, float] = {}
        self.finished = threading.Event()
        self.cond = threading.Condition()
        self.checkpoint: Path | None = None
        self.others: dict[str, dict[str, float]] = {}  # the last metrics of every other role
        self.ignored_finished = 0

    def on_alive(self, key: str, alive: bool) -> None:
        with self.cond:
            (self.alive.add if alive else self.alive.discard)(keys.alive_role(key))
            self.cond.notify_all()

    def on_metrics(self, key: str, msg) -> None:
        """Keep each role's newest metrics. NaN means "not measured yet" (a learner publishes it before its
        first episode or scoring) and is left out; a message whose key and role disagree, or with an
        infinite value or one of 2**53 or more, is refused (WireError, counted by the Bus): the progress
        bar and the summary do arithmetic on them."""
        if key != keys.metrics(key.split("/")[1], msg.role, msg.id):
            raise wire.WireError("role_mismatch", f"metrics of {msg.role}/{msg.id} published on {key}")
        values = {k: v for k, v in msg.values.items() if not math.isnan(v)}
        if not all(abs(v) < 2**53 for v in values.values()):
            raise wire.WireError("not_finite", f"metrics of {msg.role}/{msg.id} hold an infinite or huge value")
        if msg.role == "learner":
            self.learner = values
        else:
            self.others[f"{msg.role}/{msg.id}"] = values

    def on_control(self, _key: str, msg) -> None:
        """FINISHED counts only once the learner's checkpoint is there (it is written first): a FINISHED
        published by anyone else is ignored and counted."""
        if msg.command == wire.Control.FINISHED:
            if self.checkpoint is not None and self.checkpoint.exists():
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


class _Supervisor:
    """Restarts a crashed actor (any exit before the run finished), waiting 1, 2, 4 ... up to 30 s between
    an actor's restarts, at most ``budget`` restarts per actor; a learner or recorder that exits, or an
    actor past its budget, ends the run with the failing role named. Every restart is logged and kept."""

    def __init__(self, budget: int, start, out, t0: float):
        self.budget, self.start, self.out, self.t0 = budget, start, out, t0
        self.restarts: dict[str, list[dict]] = {}
        self.pending: dict[int, float] = {}  # actor index -> when to start it again

    def check(self, actors: list, roles: list) -> None:
        if any(r.proc.poll() is not None for r in roles if r not in actors):
            raise RunFailed(_which_failed(roles))
        for i, a in enumerate(actors):
            if a.proc.poll() is None or i in self.pending:
                continue
            past = self.restarts.setdefault(a.name, [])
            if len(past) >= self.budget:
                raise RunFailed(f"{a.name} failed {len(past) + 1} times (--actor-restarts {self.budget})\n"
                                + _which_failed(roles, settle_s=0.0))
            delay = min(2.0 ** len(past), 30.0)
            past.append({"exit_code": a.proc.returncode, "at_s": round(time.monotonic() - self.t0, 1),
                         "restart_after_s": delay})
            self.out(f"\nlanebus: {a.name} exited with code {a.proc.returncode}; restarting it in {delay:.0f} s "
                     f"(restart {len(past)} of {self.budget})")
            self.pending[i] = time.monotonic() + delay
        for i, when in list(self.pending.items()):
            if time.monotonic() >= when:
                old = actors[i]
                old.end()
                roles.remove(old)
                actors[i] = self.start(old.name, "actor", ["--id", str(i)])
                del self.pending[i]


def _which_failed(roles: list[_Role], settle_s: float = 2.0) -> str:
    """Name the role that failed, not the first one seen gone: when the learner crashes, the actors
    notice it left and exit cleanly, often before the launcher looks. A role with a non-zero exit code
    is blamed first (learner, recorder, then actors); the others' states follow."""
    deadline = time.monotonic() + settle_s
    while time.monotonic() < deadline and any(r.proc.poll() is None for r in roles):
        time.sleep(0.1)
    exited = [r for r in roles if r.proc.poll() is not None]
    culprit = next((r for r in exited if r.proc.returncode != 0), exited[0])
    others = ", ".join(f"{r.name} {'exited with code ' + str(r.proc.returncode) if r.proc.poll() is not None else 'running'}"
                       for r in roles if r is not culprit)
    return (f"{culprit.name} exited with code {culprit.proc.returncode} before the run finished"
            f"{' (then: ' + others + ')' if others else ''}\n{culprit.tail()}")


def roles_endpoint(bus: BusConfig) -> BusConfig:
    """The roles `train` starts connect to its own router: ``--bus.listen`` alone moves both, unless it
    binds every interface (0.0.0.0, [::]), where the roles keep ``--bus.connect``."""
    wildcard = any(h in bus.listen for h in ("/0.0.0.0:", "/[::]:"))
    if bus.connect == DEFAULT_ENDPOINT and bus.listen != DEFAULT_ENDPOINT and not wildcard:
        return dataclasses.replace(bus, connect=bus.listen)
    return bus


def train(cfg: RunConfig, quiet: bool = False, start_timeout: float = 120.0) -> dict:
    """Run learner, actors and recorder to the step budget, then evaluate; returns the summary."""
    cfg = dataclasses.replace(cfg, actors=auto_actor_count(cfg.actors), bus=roles_endpoint(cfg.bus))
    check_actor_count(cfg)
    role_cmd = [sys.executable, "-m", "deploy.cli"]
    watch = _Watch()
    roles: list[_Role] = []
    out = (lambda *a, **k: None) if quiet else (lambda *a, **k: print(*a, **k, flush=True))

    def start(name: str, role: str, extra: list[str]) -> _Role:
        env = {**os.environ, ROLE_CREDENTIALS_ENV: str(creds.role_file)} if creds is not None else None
        r = _Role(name, role_cmd + [role, "--config", str(folder.config)] + extra, folder.log(name), env)
        roles.append(r)
        return r

    # the router admits only clients with this run's credentials (common/credentials.py)
    creds = RunCredentials.create(cfg.bus.listen, cfg.run) if cfg.bus.auth and not cfg.bus.config_file else None
    try:
        with Bus(cfg.bus, cfg.run, "launcher", 0, mode="router", listen=cfg.bus.listen, credentials=creds) as bus:
            folder = RunFolder.create(cfg.out, cfg.run)  # only once the router is up: a failed start leaves no folder
            run_dir = folder.root
            folder.config.write_text(dumps_json(cfg))
            watch.checkpoint = folder.checkpoint
            bus.watch_alive(keys.all_alive(cfg.run), watch.on_alive)
            bus.subscribe(keys.all_metrics(cfg.run), "Metrics", watch.on_metrics)
            bus.subscribe(keys.status(cfg.run), "Control", watch.on_control)
            control = bus.publisher(keys.control(cfg.run))
            out(f"lanebus: run {cfg.run!r} in {run_dir}; router on {cfg.bus.listen}; {cfg.actors} actor(s)")
            try:
                recorder = start("recorder", "record", ["--archive", str(folder.archive)])
                _wait_alive(watch, [("recorder", 0)], roles, start_timeout)
                learner = start("learner", "learner", ["--run-dir", str(run_dir)])
                _wait_alive(watch, [("learner", 0)], roles, start_timeout)
                actors = [start(f"actor-{i}", "actor", ["--id", str(i)]) for i in range(cfg.actors)]
                _wait_alive(watch, [("actor", i) for i in range(cfg.actors)], roles, start_timeout)
                t0 = time.monotonic()
                supervisor = _Supervisor(cfg.actor_restarts, start, out, t0)
                with tqdm(total=cfg.steps, unit="step", disable=quiet, dynamic_ncols=True, desc="train") as bar:
                    while not watch.finished.wait(0.25):
                        supervisor.check(actors, roles)
                        m = watch.learner
                        bar.n = min(int(m.get("learner/env_steps", 0)), cfg.steps)
                        bar.set_postfix({"episodes": int(m.get("learner/episodes", 0)),
                                         "return": f"{m.get('charts/mean_return', float('nan')):.2f}",
                                         "steps/s": f"{m.get('learner/steps_per_s', 0):.0f}",
                                         "updates": int(m.get("learner/updates", 0)),
                                         "version": int(m.get("policy/version", 0))}, refresh=False)
                        bar.refresh()
                    bar.n = cfg.steps
                    bar.refresh()
                train_s = time.monotonic() - t0
                control.put(wire.encode(wire.Control(command=wire.Control.STOP, role="actor", wall_time=time.time(),
                                                     reason="budget reached")))  # actors first: the learner
                for a in actors:                                                  # still counts what they sent
                    if not a.wait(30.0):
                        a.end()
                control.put(wire.encode(wire.Control(command=wire.Control.STOP, reason="run complete",
                                                     wall_time=time.time())))
                if not learner.wait(60.0) or learner.failed():
                    raise RunFailed(f"learner did not stop cleanly\n{learner.tail()}")
                if not recorder.wait(60.0) or recorder.failed():
                    raise RunFailed(f"recorder did not stop cleanly\n{recorder.tail()}")
            except BaseException:
                try:
                    control.put(wire.encode(wire.Control(command=wire.Control.STOP, reason="launcher aborted",
                                                         wall_time=time.time())))
                    time.sleep(1.0)
                finally:
                    for r in reversed(roles):
                        r.end()
                raise
            for r in roles:
                r.end()
        learner_summary = json.loads(folder.learner_summary.read_text())
        recorder_summary = json.loads(folder.recorder_summary.read_text())
        results = evaluate_run(cfg, folder.checkpoint, progress=not quiet)
        summary = {"run_dir": str(run_dir), "train_seconds": train_s, "learner": learner_summary,
                   "eval": [r.as_dict() for r in results], "checkpoint": str(folder.checkpoint),
                   "archive": str(folder.archive), "rejected": _rejected(learner_summary, watch.others, recorder_summary),
                   "archive_check": _archive_check(cfg.run, learner_summary, recorder_summary),
                   "ignored_finished": watch.ignored_finished, "roles": watch.others, "restarts": supervisor.restarts}
        folder.summary.write_text(json.dumps(summary, indent=2))
        out(format_summary(summary))
        return summary
    finally:
        if creds is not None:
            creds.remove()


def _rejected(learner: dict, others: dict[str, dict], recorder: dict) -> dict[str, dict[str, int]]:
    """Messages each role refused, by reason: its bus/dropped/<reason> counters; the recorder's undecodable ones."""
    out = {}
    for who, values in [("learner/0", learner)] + sorted(others.items()):
        reasons = {k.split("/", 2)[2]: int(v) for k, v in values.items() if k.startswith("bus/dropped/") and v}
        if reasons:
            out[who] = reasons
    archived = {}
    for per_reason in recorder.get("rejected", {}).values():
        for reason, n in per_reason.items():
            archived[reason] = archived.get(reason, 0) + n
    if archived:
        out["recorder/0 (archived raw)"] = archived
    return out


def _archive_check(run: str, learner: dict, recorder: dict) -> dict:
    """Whether the archive holds every rollout (or fitness score) the learner took in, per actor."""
    counts, missing = recorder.get("counts", {}), {}
    for name, value in learner.items():
        if name.startswith("ingest/rollouts/"):
            key = keys.rollout(run, int(name.rsplit("/", 1)[1]))
            if counts.get(key, 0) < value:
                missing[key] = int(value - counts.get(key, 0))
    fitness = sum(v for k, v in counts.items() if k.startswith(keys.all_fitness(run)[:-1])
                  and not k.endswith(keys.REJECTED_SUFFIX))
    if fitness < learner.get("search/fitness_received", 0):
        missing["fitness"] = int(learner["search/fitness_received"] - fitness)
    return {"complete": not missing, "missing": missing, "seq_gaps": recorder.get("seq_gaps", {}),
            "messages": sum(counts.values())}


def format_summary(summary: dict) -> str:
    check = summary.get("archive_check", {})
    held = ("it holds every rollout the learner received" if check.get("complete")
            else f"it is MISSING messages the learner received: {check.get('missing')}")
    lines = [format_eval(summary["eval"]),
             f"trained in {summary['train_seconds']:.0f} s; checkpoint: {summary['checkpoint']}",
             f"archive: {summary['archive']}  ({check.get('messages', 0)} messages; {held}; "
             f"lanebus inspect {summary['archive']})"]
    if summary.get("rejected"):
        lines.append("rejected messages (counted, never used): " + "; ".join(
            f"{who}: " + ", ".join(f"{k} {v}" for k, v in reasons.items())
            for who, reasons in summary["rejected"].items()))
    return "\n".join(lines)
