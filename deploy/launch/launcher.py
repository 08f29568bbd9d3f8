"""``lanebus train``: a run and its coordinator, each role its own OS process, talking only over Zenoh.

The launcher embeds the run's Zenoh router (listening on ``bus.listen``) or uses the one at
``bus.connect``, serves the run's config and hands out actor ids (deploy/launch/coordinator.py), starts
the roles of ``--roles`` here (the recorder, then the learner, then the actors, waiting for each
one's liveliness token; a recorder started elsewhere is waited for instead), shows a progress bar
from the learner's metrics, and when the learner reaches the budget stops everyone in order
(actors, wherever they run, then learner and recorder) and evaluates the checkpoint on fixed seeds.

    summary = train(RunConfig(steps=2000))
    summary = train(RunConfig(steps=2000, actor_ids=4), host=HostConfig(roles="learner,recorder"))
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
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from lanebus.actors.evaluation.evaluate import evaluate_run, format_eval
from lanebus.common.bus import keys, wire
from lanebus.common.config.algorithms import algorithm
from lanebus.common.bus.session import Bus, within
from lanebus.common.config import DEFAULT_ENDPOINT, BusConfig, HostConfig, RunConfig, auto_actor_count, check_actor_count
from lanebus.common.bus.credentials import ROLE_CREDENTIALS_ENV, RunCredentials
from lanebus.common.config.options import dumps_json
from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus.validation import accepted_actor_ids
from lanebus.deploy.launch.coordinator import ActorIds, Coordinator
from lanebus.deploy.launch.placement import CorePlan, default_actor_count, pin, plan_cores
from lanebus.deploy.launch.zenoh_configs import role_config_file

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


def external_router(bus: BusConfig) -> bool:
    """Whether `train` uses a router already running at ``bus.connect`` instead of embedding one."""
    if bus.router != "auto":
        return bus.router == "external"
    return bus.listen == DEFAULT_ENDPOINT and bus.connect != DEFAULT_ENDPOINT


def roles_endpoint(bus: BusConfig) -> BusConfig:
    """The roles `train` starts connect to its own router: ``--bus.listen`` alone moves both, unless it
    binds every interface (0.0.0.0, [::]), where the roles keep ``--bus.connect``."""
    wildcard = any(h in bus.listen for h in ("/0.0.0.0:", "/[::]:"))
    if bus.connect == DEFAULT_ENDPOINT and bus.listen != DEFAULT_ENDPOINT and not wildcard:
        return dataclasses.replace(bus, connect=bus.listen)
    return bus


def resumable(run_dir: str | Path) -> RunFolder:
    """The run folder ``train --resume`` continues; RunFailed naming what is missing."""
    folder = RunFolder(Path(run_dir))
    for need, what in [(folder.config, "its config.json"), (folder.resume, "a resume state (resume.safetensors)")]:
        if not need.is_file():
            raise RunFailed(f"--resume {run_dir}: the folder has no {what}; is it a lanebus run folder of a "
                            "rollout algorithm (dqn, reinforce, ppo)?")
    return folder


def _local_actors(cfg: RunConfig, host: HostConfig) -> tuple[RunConfig, int]:
    """The run's actor count (written to config.json: the exploration schedule's share, a search run's
    partition) and how many of them start here: --actors (0: one per core, or per core --cores leaves the
    actors) with actors in --roles; else none here, and the run counts --actors, else --actor-ids."""
    if "actors" in host.role_set:
        n = cfg.actors or (default_actor_count(host.core_list) if host.core_list else auto_actor_count())
        return dataclasses.replace(cfg, actors=n), n
    return dataclasses.replace(cfg, actors=cfg.actors or cfg.actor_ids or auto_actor_count()), 0


def _wait_gone(watch: _Watch, role: str, timeout: float) -> bool:
    """Wait until no liveliness token of ``role`` is on the bus (remote ones included); False if one stayed."""
    deadline = time.monotonic() + timeout
    with watch.cond:
        while any(r == role for r, _ in watch.alive):
            if time.monotonic() > deadline:
                return False
            watch.cond.wait(0.1)
    return True


def train(cfg: RunConfig, quiet: bool = False, start_timeout: float = 120.0, resume: str | Path | None = None,
          host: HostConfig | None = None) -> dict:
    """Run learner, actors and recorder to the step budget, then evaluate; returns the summary.

    ``resume``: a run folder to continue (its learner from its resume state, its archive into new pieces).
    ``host``: the roles started here (the others join from any host through the coordinator) and their cores."""
    host = host or HostConfig()
    cfg, n_local = _local_actors(dataclasses.replace(cfg, bus=roles_endpoint(cfg.bus)), host)
    local = host.role_set
    if n_local:
        check_actor_count(cfg)
    cores: CorePlan | None = plan_cores(host.core_list, n_local) if host.core_list else None
    if cores is not None:
        pin(host.core_list)  # the launcher and its evaluation pool stay on the run's cores
    if resume is not None:
        resumable(resume)
        if algorithm(cfg.algo).search:
            raise RunFailed(f"--resume: algo={cfg.algo!r} is gradient-free search, which cannot resume yet")
        from lanebus.learner.role import check_resume_state
        from lanebus.learner.resume import ResumeError

        try:  # before the folder is touched: a flag that changes the network would leave config.json wrong
            check_resume_state(cfg, resume)
        except ResumeError as exc:
            raise RunFailed(f"--resume {resume}: {exc}; flags that change the env, the algo or the network cannot "
                            "apply to a saved state (resume with the run's own settings)") from None
    role_cmd = [sys.executable, "-m", "lanebus.deploy.cli"]
    watch = _Watch()
    roles: list[_Role] = []
    out = (lambda *a, **k: None) if quiet else (lambda *a, **k: print(*a, **k, flush=True))

    def start(name: str, role: str, extra: list[str]) -> _Role:
        # each role presents its own identity, so the router lets it say only its part (common/bus/access.py)
        identity = {"record": "recorder"}.get(role, role)
        env = {**os.environ, ROLE_CREDENTIALS_ENV: str(creds.file(identity))} if creds is not None else None
        own = role_config_file(cfg.bus.config_file, identity) if cfg.bus.config_file else ""
        if own != cfg.bus.config_file:  # its own identity's client file, beside the coordinator's
            if not Path(own).is_file():
                raise RunFailed(f"--bus.config-file {cfg.bus.config_file}: the {identity} this run starts presents "
                                f"its own identity's file, {own}, which is not there (deploy/README.md)")
            extra = ["--bus.config-file", own, *extra]
        if cores is not None:  # every start of a role, restarts included, on the same cores
            on = cores.learner if role == "learner" else cores.recorder if role == "record" else \
                cores.actors[int(extra[extra.index("--id") + 1])]
            extra = extra + ["--cores", ",".join(map(str, on))]
        r = _Role(name, role_cmd + [role, "--config", str(folder.config)] + extra, folder.log(name), env)
        roles.append(r)
        return r

    # the router admits only clients with this run's credentials (common/bus/credentials.py)
    # an external router's own config decides who may join: no per-run credentials then
    external = external_router(cfg.bus)
    creds = (RunCredentials.create(cfg.bus.listen, cfg.run)
             if cfg.bus.auth and not cfg.bus.config_file and not external else None)
    try:
        with (Bus(cfg.bus, cfg.run, "launcher", 0, mode="client") if external else
              Bus(cfg.bus, cfg.run, "launcher", 0, mode="router", listen=cfg.bus.listen, credentials=creds)) as bus:
            # only once the router is up: a failed start leaves no folder
            folder = RunFolder(Path(resume)) if resume is not None else RunFolder.create(cfg.out, cfg.run)
            run_dir = folder.root
            folder.config.write_text(dumps_json(cfg))
            coordinator = Coordinator(bus, cfg.run, folder.config.read_bytes())  # roles by hand fetch it
            watch.checkpoint = folder.checkpoint
            collecting = bool(cfg.collect.policy)
            watch.budget = cfg.steps if collecting else None
            bus.watch_alive(keys.all_alive(cfg.run), watch.on_alive)
            bus.subscribe(keys.all_metrics(cfg.run), "Metrics", watch.on_metrics)
            bus.subscribe(keys.status(cfg.run), "Control", watch.on_control)
            control = bus.publisher(keys.control(cfg.run))
            where = f"the router at {cfg.bus.connect}" if external else f"router on {cfg.bus.listen}"
            ids = accepted_actor_ids(cfg)
            out(f"lanebus: run {cfg.run!r} in {run_dir}; {where}; {n_local} actor(s) here"
                + (f", actor ids {n_local}..{ids - 1} for actors that join" if ids > n_local else ""))
            if cores is not None:
                out(f"lanebus: cores {host.cores}: {cores.note}")
            joining = f"--bus.connect {cfg.bus.connect} --run {cfg.run}"
            try:
                slots = []
                recorder_args = ["--archive", str(folder.archive)]
                if "recorder" in local:
                    recorder = start("recorder", "record", recorder_args)
                    slots.append(_Slot("recorder", "recorder", "record", recorder_args, recorder))
                else:  # nothing may be published before someone archives it
                    out(f"lanebus: waiting up to {host.wait_s:.0f} s for a recorder: lanebus record {joining} "
                        "--archive PATH")
                try:
                    _wait_alive(watch, [("recorder", 0)], roles, start_timeout if "recorder" in local else host.wait_s)
                except RunFailed:
                    if "recorder" in local:
                        raise
                    raise RunFailed(f"no recorder joined run {cfg.run!r} within {host.wait_s:.0f} s (--wait-s); "
                                    f"start one: lanebus record {joining} --archive PATH") from None
                learner_args = ["--run-dir", str(run_dir)]
                learner = start("learner", "learner", learner_args + (["--resume"] if resume is not None else []))
                slots.append(_Slot("learner", "learner", "learner", learner_args, learner, ("--resume",)))
                _wait_alive(watch, [("learner", 0)], roles, start_timeout)
                coordinator.open_join(ActorIds(first=n_local, limit=ids))
                actors = [start(f"actor-{i}", "actor", ["--id", str(i)]) for i in range(n_local)]
                _wait_alive(watch, [("actor", i) for i in range(n_local)], roles, start_timeout)
                if ids > n_local:
                    out(f"lanebus: actors join with: lanebus actor {joining} (any host; each gets a free id)")
                t0 = time.monotonic()
                search = algorithm(cfg.algo).search and not collecting  # a search learner has no resume state yet
                supervisor = _Supervisor(
                    {"actor": cfg.actor_restarts, "learner": 0 if search else cfg.learner_restarts, "recorder": 3},
                    start, out, t0,
                    slots + [_Slot(a.name, "actor", "actor", ["--id", str(i)], a) for i, a in enumerate(actors)])
                with tqdm(total=cfg.steps, unit="step", disable=quiet, dynamic_ncols=True,
                          desc="collect" if collecting else "train") as bar:
                    rebased = False
                    while not watch.finished.wait(0.25):
                        supervisor.check(roles)
                        m = watch.learner
                        if resume is not None and not rebased and m.get("learner/env_steps", 0) > 0:
                            rebased = True  # steps/s and time left count from the resumed learner's first steps
                            if not quiet:  # (a disabled tqdm has no counters to reset)
                                bar.reset()
                                bar.initial = min(int(m["learner/env_steps"]), cfg.steps)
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
                learner = supervisor.role("learner")
                here = [learner] + ([supervisor.role("recorder")] if "recorder" in local else [])
                actors = [supervisor.role(a.name) for a in actors]
                control.put(wire.encode(wire.Control(command=wire.Control.STOP, role="actor", wall_time=time.time(),
                                                     reason="budget reached")))  # actors first: the learner
                for a in actors:                                                  # still counts what they sent
                    if not a.wait(30.0):
                        a.end()
                if not _wait_gone(watch, "actor", 30.0):  # actors on other hosts: their tokens go when they end
                    out("\nlanebus: an actor elsewhere did not leave within 30 s of STOP; stopping the run anyway")
                stop = wire.encode(wire.Control(command=wire.Control.STOP, reason="run complete", wall_time=time.time()))
                control.put(stop)
                for r in here:  # STOP again every 5 s: a role restarted just now may not have heard it
                    for _ in range(12):
                        if r.wait(5.0):
                            break
                        control.put(stop)
                    if r.proc.poll() is None or r.failed():
                        raise RunFailed(f"{r.name} did not stop cleanly\n{r.tail()}")
                if "recorder" not in local and not _wait_gone(watch, "recorder", 60.0):
                    out("\nlanebus: the recorder elsewhere did not finish within 60 s of STOP")
            except BaseException:
                try:
                    # at most 2 s: a put waits while any subscriber's link is full (a stalled role's, up to the
                    # lease), and not even a dropping put passes a queue a blocked put holds; the roles here are
                    # ended by signal after it either way
                    if within(2.0, control.put, wire.encode(wire.Control(command=wire.Control.STOP,
                                                                         reason="launcher aborted", wall_time=time.time())),
                              name="stop-put"):
                        time.sleep(1.0)  # the roles' own way out first: they finish their files
                finally:
                    _end_all(roles)
                    _close_bounded(bus, out)
                raise
            _end_all(roles)
            _close_bounded(bus, out)
        learner_summary = json.loads(folder.learner_summary.read_text())
        recorder_summary = json.loads(folder.recorder_summary.read_text()) if "recorder" in local else None
        results = [] if collecting else evaluate_run(cfg, folder.checkpoint, progress=not quiet)
        summary = {"run_dir": str(run_dir), "train_seconds": train_s, "learner": learner_summary,
                   "eval": [r.as_dict() for r in results], "checkpoint": None if collecting else str(folder.checkpoint),
                   "collected": {"policy": cfg.collect.policy, "epsilon": cfg.collect.epsilon,
                                 "env_steps": learner_summary.get("learner/env_steps", 0),
                                 "episodes": learner_summary.get("learner/episodes", 0),
                                 "mean_return": learner_summary.get("charts/mean_return")} if collecting else None,
                   "archive": str(folder.archive) if recorder_summary is not None else None,
                   "rejected": _rejected(learner_summary, watch.others, recorder_summary or {}),
                   "archive_check": (_archive_check(cfg.run, learner_summary, recorder_summary)
                                     if recorder_summary is not None else _remote_archive(watch.others)),
                   "ignored_finished": watch.ignored_finished, "roles": watch.others, "restarts": supervisor.restarts}
        folder.summary.write_text(json.dumps(summary, indent=2))
        out(format_summary(summary))
        return summary
    finally:
        if creds is not None:
            creds.remove()


def _end_all(roles: list[_Role], grace: float = 10.0) -> None:
    """End every role process still running, all at once: SIGTERM to each, then SIGKILL to those still there
    ``grace`` s later (one after another, a stuck role would hold up the next for its own grace)."""
    running = [r for r in roles if r.proc.poll() is None]
    for r in running:
        r.proc.terminate()
    deadline = time.monotonic() + grace
    for r in running:
        r.wait(max(deadline - time.monotonic(), 0.0))
    for r in roles:
        r.end(timeout=0.0)  # kills what is left, closes every log


CLOSE_TIMEOUT_S = 10.0  # the launcher's wait for its Zenoh session (the run's router) to close, once every role ended


def _close_bounded(bus: Bus, out) -> None:
    """Close the launcher's session, waiting at most CLOSE_TIMEOUT_S: a router's close can wait up to the lease
    for each link of a client that went away without closing (common/bus/session.py). Every role has ended by now,
    so nothing is lost; the process then ends with ``os._exit`` (deploy/cli/commands.py ``console_main``)."""
    if not bus.close(timeout=CLOSE_TIMEOUT_S):
        out(f"\nlanebus: the run's Zenoh session did not close within {CLOSE_TIMEOUT_S:.0f} s of the roles "
            "ending; going on without it")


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
            "messages": sum(counts.values()), "pieces": len(recorder.get("pieces", [])) or 1,
            "weights_skipped": sum(recorder.get("skipped", {}).values())}


def _remote_archive(others: dict[str, dict]) -> dict:
    """The archive check of a run whose recorder ran on another host: not done here; the recorder's last metrics."""
    rec = others.get("recorder/0", {})
    return {"complete": None, "remote": True, "messages": int(rec.get("recorder/messages", 0)),
            "seq_gaps_total": int(rec.get("recorder/seq_gaps", 0)), "pieces": int(rec.get("recorder/pieces", 1)),
            "weights_skipped": int(rec.get("recorder/weights_skipped", 0)), "missing": {}, "seq_gaps": {}}


def format_summary(summary: dict) -> str:
    check = summary.get("archive_check", {})
    held = ("it holds every rollout the learner received" if check.get("complete")
            else f"it is MISSING messages the learner received: {check.get('missing')}")
    c = summary.get("collected")
    lines = ([f"collected {c['env_steps']:.0f} env steps ({c['episodes']:.0f} episodes) of {c['policy']!r} in "
              f"{summary['train_seconds']:.0f} s"] if c else
             [format_eval(summary["eval"]),
              f"trained in {summary['train_seconds']:.0f} s; checkpoint: {summary['checkpoint']}"])
    if check.get("remote"):
        lines.append(f"archive: written by the recorder on another host ({check['messages']} messages and "
                     f"{check['seq_gaps_total']} sequence gaps by its last metrics); not checked here against "
                     "the learner's counts: compare with its recorder_summary.json there")
    else:
        lines.append(f"archive: {summary['archive']}  ({check.get('messages', 0)} messages; {held}; "
                     f"lanebus inspect {summary['archive']})")
    if check.get("pieces", 1) > 1 and not check.get("remote"):  # split or restarted: archive_index.py reads it whole
        lines.append(f"archive in {check['pieces']} pieces, listed in "
                     f"{RunFolder(Path(summary['archive']).parent).archive_index}")
    if check.get("weights_skipped"):
        lines.append(f"{check['weights_skipped']} weights broadcasts not archived (--record.weights-every)")
    if summary.get("rejected"):
        lines.append("rejected messages (counted, never used): " + "; ".join(
            f"{who}: " + ", ".join(f"{k} {v}" for k, v in reasons.items())
            for who, reasons in summary["rejected"].items()))
    return "\n".join(lines)
