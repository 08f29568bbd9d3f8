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

This module holds ``train`` and its steps, in the order they run (pre-flight, the bus, the run folder and
coordinator, the ordered start, supervision, the ordered stop or the abort, the summary); starting and ending
the role processes is deploy/launch/processes.py, watching and restarting them deploy/launch/supervision.py,
the summary deploy/launch/summary.py.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from lanebus.actors.evaluation.evaluate import evaluate_run
from lanebus.actors.evaluation.table import format_eval
from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import EndpointInUse, RunCredentials
from lanebus.common.bus.session import Bus, within
from lanebus.common.bus.validation import accepted_actor_ids
from lanebus.common.config import (
    DEFAULT_ENDPOINT,
    BusConfig,
    HostConfig,
    RunConfig,
    auto_actor_count,
    check_actor_count,
)
from lanebus.common.config.algorithms import algorithm
from lanebus.common.config.options import dumps_json
from lanebus.deploy.launch.coordinator import ActorIds, Coordinator
from lanebus.deploy.launch.placement import CorePlan, default_actor_count, pin, plan_cores
from lanebus.deploy.launch.processes import RoleStarter, RunFailed, _end_all, _Role
from lanebus.deploy.launch.summary import format_summary, run_summary
from lanebus.deploy.launch.supervision import _Slot, _Supervisor, _wait_alive, _wait_gone, _Watch, show_progress

__all__ = ["train", "RunFailed", "format_eval", "format_summary"]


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


@dataclass
class _Run:
    """What the steps of one ``train`` share: the run's config, this host's part of it, its role processes
    here, what the launcher sees of the run; the folder, the role starter and the control publisher once the
    router is up."""

    cfg: RunConfig
    host: HostConfig
    quiet: bool
    start_timeout: float
    resume: str | Path | None
    n_local: int                     # actors started here
    cores: CorePlan | None           # --cores: which cores each process here gets
    creds: RunCredentials | None     # the run's own users, for the router it embeds
    external: bool                   # a router already running at bus.connect
    watch: _Watch = field(default_factory=_Watch)
    roles: list[_Role] = field(default_factory=list)
    folder: RunFolder | None = None
    start: RoleStarter | None = None
    control: object = None
    ids: int = 0                     # actor ids the run accepts, those here and those that join

    @property
    def local(self) -> set[str]:
        return self.host.role_set

    @property
    def collecting(self) -> bool:
        return bool(self.cfg.collect.policy)

    def out(self, *a, **k) -> None:
        if not self.quiet:
            print(*a, **k, flush=True)


def train(cfg: RunConfig, quiet: bool = False, start_timeout: float = 120.0, resume: str | Path | None = None,
          host: HostConfig | None = None) -> dict:
    """Run learner, actors and recorder to the step budget, then evaluate; returns the summary.

    ``resume``: a run folder to continue (its learner from its resume state, its archive into new pieces).
    ``host``: the roles started here (the others join from any host through the coordinator) and their cores."""
    run = _preflight(cfg, quiet, start_timeout, resume, host or HostConfig())
    try:
        with _launcher_bus(run) as bus:
            coordinator = _open_run(run, bus)  # roles by hand fetch the run's config from it
            try:
                slots = _start_in_order(run, coordinator)
                supervisor, train_s = _supervise(run, slots)
                _stop_in_order(run, supervisor)
            except BaseException:
                _abort(run, bus)
                raise
            _end_all(run.roles)
            _close_bounded(bus, run.out)
        return _summarize(run, train_s, supervisor)
    finally:
        if run.creds is not None:
            run.creds.remove()


def _preflight(cfg: RunConfig, quiet: bool, start_timeout: float, resume: str | Path | None,
               host: HostConfig) -> _Run:
    """What is checked and settled before anything is made: the actors here and their cores (the launcher and
    its evaluation pool pinned to the run's), a resumed run's state; then the run's credentials."""
    cfg, n_local = _local_actors(dataclasses.replace(cfg, bus=roles_endpoint(cfg.bus)), host)
    if n_local:
        check_actor_count(cfg)
    cores: CorePlan | None = plan_cores(host.core_list, n_local) if host.core_list else None
    if cores is not None:
        pin(host.core_list)  # the launcher and its evaluation pool stay on the run's cores
    if resume is not None:
        _check_resume(cfg, resume)
    # the router admits only clients with this run's credentials (common/bus/credentials.py)
    # an external router's own config decides who may join: no per-run credentials then
    external = external_router(cfg.bus)
    try:
        creds = (RunCredentials.create(cfg.bus.listen, cfg.run)
                 if cfg.bus.auth and not cfg.bus.config_file and not external else None)
    except EndpointInUse as exc:  # before anything binds: the run already there goes on untouched
        raise RunFailed(str(exc)) from None
    return _Run(cfg, host, quiet, start_timeout, resume, n_local, cores, creds, external)


def _check_resume(cfg: RunConfig, resume: str | Path) -> None:
    """``--resume``: a run folder with a resume state that fits ``cfg``; RunFailed saying why not."""
    resumable(resume)
    if algorithm(cfg.algo).search:
        raise RunFailed(f"--resume: algo={cfg.algo!r} is gradient-free search, which cannot resume yet")
    from lanebus.learner.resume import ResumeError
    from lanebus.learner.role import check_resume_state

    try:  # before the folder is touched: a flag that changes the network would leave config.json wrong
        check_resume_state(cfg, resume)
    except ResumeError as exc:
        raise RunFailed(f"--resume {resume}: {exc}; flags that change the env, the algo or the network cannot "
                        "apply to a saved state (resume with the run's own settings)") from None


def _launcher_bus(run: _Run) -> Bus:
    """The launcher's session: a client of the external router, else the run's own router on bus.listen."""
    cfg = run.cfg
    if run.external:
        return Bus(cfg.bus, cfg.run, "launcher", 0, mode="client")
    return Bus(cfg.bus, cfg.run, "launcher", 0, mode="router", listen=cfg.bus.listen, credentials=run.creds)


def _open_run(run: _Run, bus: Bus) -> Coordinator:
    """The run folder and its config.json (only once the router is up: a failed start leaves no folder), the
    coordinator serving that config, what the launcher watches on the bus, and the run's first lines."""
    cfg, watch = run.cfg, run.watch
    folder = RunFolder(Path(run.resume)) if run.resume is not None else RunFolder.create(cfg.out, cfg.run)
    folder.config.write_text(dumps_json(cfg))
    coordinator = Coordinator(bus, cfg.run, folder.config.read_bytes())  # roles by hand fetch it
    run.folder, run.start = folder, RoleStarter(cfg, folder, run.creds, run.cores, run.roles)
    watch.checkpoint = folder.checkpoint
    watch.budget = cfg.steps if run.collecting else None
    bus.watch_alive(keys.all_alive(cfg.run), watch.on_alive)
    bus.subscribe(keys.all_metrics(cfg.run), "Metrics", watch.on_metrics)
    bus.subscribe(keys.status(cfg.run), "Control", watch.on_control)
    run.control = bus.publisher(keys.control(cfg.run))
    where = f"the router at {cfg.bus.connect}" if run.external else f"router on {cfg.bus.listen}"
    run.ids = ids = accepted_actor_ids(cfg)
    run.out(f"lanebus: run {cfg.run!r} in {folder.root}; {where}; {run.n_local} actor(s) here"
            + (f", actor ids {run.n_local}..{ids - 1} for actors that join" if ids > run.n_local else ""))
    if run.cores is not None:
        run.out(f"lanebus: cores {run.host.cores}: {run.cores.note}")
    return coordinator


def _start_in_order(run: _Run, coordinator: Coordinator) -> list[_Slot]:
    """The recorder first, waited for on the bus (nothing may be published before it archives it); then the
    learner and the actors here together, so their imports overlap: an actor asks for the learner's weights
    until they come and publishes nothing before the learner's credit. Actors elsewhere may join once the
    learner is up. Returns the supervised roles."""
    n_local = run.n_local
    joining = f"--bus.connect {run.cfg.bus.connect} --run {run.cfg.run}"
    slots = _start_recorder(run, joining)
    learner_args = ["--run-dir", str(run.folder.root)]
    learner = run.start("learner", "learner", learner_args + (["--resume"] if run.resume is not None else []))
    slots.append(_Slot("learner", "learner", "learner", learner_args, learner, ("--resume",)))
    actors = [run.start(f"actor-{i}", "actor", ["--id", str(i)]) for i in range(n_local)]
    _wait_alive(run.watch, [("learner", 0)], run.roles, run.start_timeout)
    coordinator.open_join(ActorIds(first=n_local, limit=run.ids))
    _wait_alive(run.watch, [("actor", i) for i in range(n_local)], run.roles, run.start_timeout)
    if run.ids > n_local:
        run.out(f"lanebus: actors join with: lanebus actor {joining} (any host; each gets a free id)")
    return slots + [_Slot(a.name, "actor", "actor", ["--id", str(i)], a) for i, a in enumerate(actors)]


def _start_recorder(run: _Run, joining: str) -> list[_Slot]:
    """The recorder here, or one started elsewhere waited for: nothing may be published before someone
    archives it."""
    here, wait_s = "recorder" in run.local, run.host.wait_s
    slots = []
    recorder_args = ["--archive", str(run.folder.archive)]
    if here:
        recorder = run.start("recorder", "record", recorder_args)
        slots.append(_Slot("recorder", "recorder", "record", recorder_args, recorder))
    else:
        run.out(f"lanebus: waiting up to {wait_s:.0f} s for a recorder: lanebus record {joining} --archive PATH")
    try:
        _wait_alive(run.watch, [("recorder", 0)], run.roles, run.start_timeout if here else wait_s)
    except RunFailed:
        if here:
            raise
        raise RunFailed(f"no recorder joined run {run.cfg.run!r} within {wait_s:.0f} s (--wait-s); "
                        f"start one: lanebus record {joining} --archive PATH") from None
    return slots


def _supervise(run: _Run, slots: list[_Slot]) -> tuple[_Supervisor, float]:
    """Until the learner reaches the budget: the progress bar, crashed roles restarted within their budgets.
    Returns the supervisor (its restarts) and the seconds it took."""
    cfg = run.cfg
    t0 = time.monotonic()
    search = algorithm(cfg.algo).search and not run.collecting  # a search learner has no resume state yet
    supervisor = _Supervisor(
        {"actor": cfg.actor_restarts, "learner": 0 if search else cfg.learner_restarts, "recorder": 3},
        run.start, run.out, t0, slots)
    show_progress(run.watch, supervisor, run.roles, cfg.steps, run.quiet,
                  desc="collect" if run.collecting else "train", resumed=run.resume is not None)
    return supervisor, time.monotonic() - t0


def _stop_in_order(run: _Run, supervisor: _Supervisor) -> None:
    """Actors first, wherever they run (the learner still counts what they sent), then the learner and the
    recorder here; RunFailed if one of those does not stop cleanly."""
    watch, control = run.watch, run.control
    learner = supervisor.role("learner")
    here = [learner] + ([supervisor.role("recorder")] if "recorder" in run.local else [])
    actors = [supervisor.role(f"actor-{i}") for i in range(run.n_local)]
    control.put(wire.encode(wire.Control(command=wire.Control.STOP, role="actor", wall_time=time.time(),
                                         reason="budget reached")))
    for a in actors:
        if not a.wait(30.0):
            a.end()
    if not _wait_gone(watch, "actor", 30.0):  # actors on other hosts: their tokens go when they end
        run.out("\nlanebus: an actor elsewhere did not leave within 30 s of STOP; stopping the run anyway")
    stop = wire.encode(wire.Control(command=wire.Control.STOP, reason="run complete", wall_time=time.time()))
    control.put(stop)
    for r in here:  # STOP again every 5 s: a role restarted just now may not have heard it
        for _ in range(12):
            if r.wait(5.0):
                break
            control.put(stop)
        if r.proc.poll() is None or r.failed():
            raise RunFailed(f"{r.name} did not stop cleanly\n{r.tail()}")
    if "recorder" not in run.local and not _wait_gone(watch, "recorder", 60.0):
        run.out("\nlanebus: the recorder elsewhere did not finish within 60 s of STOP")


def _abort(run: _Run, bus: Bus) -> None:
    """The run failed or was interrupted: STOP to every role, then every role here ended by signal."""
    try:
        # at most 2 s: a put waits while any subscriber's link is full (a stalled role's, up to the
        # lease), and not even a dropping put passes a queue a blocked put holds; the roles here are
        # ended by signal after it either way
        if within(2.0, run.control.put, wire.encode(wire.Control(command=wire.Control.STOP,
                                                                 reason="launcher aborted", wall_time=time.time())),
                  name="stop-put"):
            time.sleep(1.0)  # the roles' own way out first: they finish their files
    finally:
        _end_all(run.roles)
        _close_bounded(bus, run.out)


def _summarize(run: _Run, train_s: float, supervisor: _Supervisor) -> dict:
    """The learner's and recorder's summaries, the checkpoint's evaluation (none when collecting), into
    summary.json and the lines printed at the end."""
    folder = run.folder
    learner_summary = json.loads(folder.learner_summary.read_text())
    recorder_summary = json.loads(folder.recorder_summary.read_text()) if "recorder" in run.local else None
    results = [] if run.collecting else evaluate_run(run.cfg, folder.checkpoint, progress=not run.quiet)
    summary = run_summary(run.cfg, folder, train_s, learner_summary, recorder_summary, results, run.watch,
                          supervisor.restarts)
    folder.summary.write_text(json.dumps(summary, indent=2))
    run.out(format_summary(summary))
    return summary


CLOSE_TIMEOUT_S = 10.0  # the launcher's wait for its Zenoh session (the run's router) to close, once every role ended


def _close_bounded(bus: Bus, out) -> None:
    """Close the launcher's session, waiting at most CLOSE_TIMEOUT_S: a router's close can wait up to the lease
    for each link of a client that went away without closing (common/bus/session.py). Every role has ended by now,
    so nothing is lost; the process then ends with ``os._exit`` (deploy/cli/commands.py ``console_main``)."""
    if not bus.close(timeout=CLOSE_TIMEOUT_S):
        out(f"\nlanebus: the run's Zenoh session did not close within {CLOSE_TIMEOUT_S:.0f} s of the roles "
            "ending; going on without it")
