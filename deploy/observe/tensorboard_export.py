"""``lanebus tensorboard``: TensorBoard event files of runs, from their archives or live from the bus.

Each run gets a folder of its own under ``--logdir``: ``DIR/<run folder name>/`` for an archive (a run
folder, an archive index or an .mcap file, every piece of it read as one stream; a loose .mcap file by its
name less the suffix), ``DIR/<run>/`` live. What goes in, at which step and under which tag:
deploy/observe/tensorboard_events.py. From an archive, a run folder's ``summary.json`` adds the evaluation and
the archive's config the hyperparameters.

Live, the session is the monitor's (deploy/observe/monitor_feed.py: an observer that declares subscribers only
and presents the run's read-only monitor user, found the same way; it waits for a router that is not up yet):
each Metrics message is written and flushed as it arrives, until Ctrl-C or the run ends (every token gone, as
the monitor's ``ended``, and ENDED_GRACE_S more for its last messages).

    export_archives(["runs/demo-20261214-120000"], "runs/tb")     # then: tensorboard --logdir runs/tb
    export_live(LiveConfig(run="demo"), "runs/tb-live")           # until the run ends
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from lanebus.common.archive.pieces import archive_base, archive_pieces
from lanebus.common.archive.run_folder import ARCHIVE_NAME, SUMMARY_NAME
from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import RunCredentials
from lanebus.common.config import BusConfig
from lanebus.common.config.options import ConfigError, add_arguments, from_dict, option, overrides_from_args
from lanebus.deploy.observe.monitor_feed import MonitorConfig, MonitorFeed, check_run_flag
from lanebus.deploy.observe.monitor_state import MonitorState
from lanebus.deploy.observe.plot import archived_metrics, run_config
from lanebus.deploy.observe.tensorboard_events import RunWriter, old_events, tensorboard_modules, write_extras

__all__ = ["ENDED_GRACE_S", "LiveConfig", "add_tensorboard_arguments", "export_archive", "export_archives",
           "export_live", "live_run", "run_folder_name", "tensorboard_main"]

ENDED_GRACE_S = 2.0  # live: after the run ended, this long for its last messages


# ---- archives ----------------------------------------------------------------------------------------------------

def _where(source: str | Path) -> Path:
    """The folder a source's summary.json and config.json would be in."""
    return Path(source) if Path(source).is_dir() else Path(source).parent


def run_folder_name(source: str | Path) -> str:
    """The subfolder a source's run gets: its run folder's name, or a loose .mcap file's name less the suffix."""
    path = Path(source)
    if path.is_dir():
        return path.resolve().name
    base = archive_base(path)
    return base.resolve().parent.name if base.name == ARCHIVE_NAME else base.stem


def _archived_metrics(source: str | Path, pieces, run: str, progress: bool) -> Iterable[tuple[int, str, int, object]]:
    """(log time ns, role, id, Metrics) of the run's every Metrics message, in log-time order."""
    for m, msg in archived_metrics(source, pieces, run, progress, f"read {run_folder_name(source)}"):
        role, ident = keys.metrics_source(m.topic)
        if msg.role == role and msg.id == ident:
            yield m.log_time_ns, role, ident, msg


def _evaluation(source: str | Path) -> list[dict]:
    """The evaluation rows of the run folder's summary.json ([] without one)."""
    try:
        rows = json.loads((_where(source) / SUMMARY_NAME).read_text()).get("eval") or []
    except (OSError, ValueError, AttributeError):
        return []
    return [r for r in rows if isinstance(r, dict) and isinstance(r.get("mean_return"), (int, float))
            and "policy" in r]


def export_archive(source: str | Path, folder: str | Path, overwrite: bool = False,
                   progress: bool = False) -> RunWriter:
    """Every Metrics message of the run archived at ``source`` into an event file in ``folder``, then its
    evaluation and config; returns the (closed) writer. FileNotFoundError if there is no archive."""
    pieces = [p for p in archive_pieces(source) if p.state != "missing"]
    if not pieces:
        raise FileNotFoundError(f"{str(source)!r}: every piece of its archive is missing")
    config = run_config(source, pieces)
    writer = RunWriter(Path(folder), overwrite)
    try:
        for log_time_ns, role, ident, msg in _archived_metrics(source, pieces, str(config.get("run") or ""), progress):
            writer.metrics(role, ident, msg.values, msg.wall_time or log_time_ns / 1e9)
        write_extras(writer, _evaluation(source), config)
    finally:
        writer.close()
    return writer


def export_archives(sources: Sequence[str | Path], logdir: str | Path, overwrite: bool = False,
                    progress: bool = False) -> list[RunWriter]:
    """Each source's run into ``logdir/<run folder name>/`` (``-2``, ``-3``, ... added where two share a name)."""
    for source in sources:
        if not Path(source).exists():
            raise FileNotFoundError(f"archive {str(source)!r} does not exist")
    names: list[str] = []
    for source in sources:
        name, k = run_folder_name(source), 2
        while name in names:
            name, k = f"{run_folder_name(source)}-{k}", k + 1
        names.append(name)
        old_events(Path(logdir) / name, overwrite)  # refused before anything is written
    return [export_archive(s, Path(logdir) / n, overwrite, progress) for s, n in zip(sources, names)]


# ---- live ----------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LiveConfig:
    run: str = option("", "live: the run to export (default: the run whose read-only monitor credentials are "
                          "found for --bus.connect: the one you started there)")
    bus: BusConfig = option(BusConfig(), "Zenoh wiring")

    def __post_init__(self):
        check_run_flag(self.run)


def live_run(cfg: LiveConfig) -> str:
    """``cfg.run``, else the run this user started on ``cfg.bus.connect``; ConfigError if neither."""
    found = None if cfg.run or cfg.bus.config_file or not cfg.bus.auth else RunCredentials.find_monitor(cfg.bus.connect)
    if cfg.run or found:
        return cfg.run or found[1]
    raise ConfigError(f"--run NAME: which run to export (no run you started on {cfg.bus.connect} was found)")


def export_live(cfg: LiveConfig, logdir: str | Path, overwrite: bool = False, out: Callable[[str], None] = print,
                stop: threading.Event | None = None) -> RunWriter:
    """The live run's Metrics messages into ``logdir/<run>/``, each flushed as it arrives, until Ctrl-C,
    ``stop``, or the run ended (and ENDED_GRACE_S more); returns the (closed) writer."""
    run = live_run(cfg)
    writer = RunWriter(Path(logdir) / run, overwrite)
    state, lock = MonitorState(run), threading.Lock()
    feed = MonitorFeed(MonitorConfig(run=run, bus=cfg.bus), state)

    def on_sample(key: str, payload: bytes) -> None:
        try:
            role, ident = keys.metrics_source(key)
            msg = wire.decode("Metrics", payload)
        except ValueError:  # not a metrics key, or a payload that does not decode (WireError)
            return
        if msg.role == role and msg.id == ident:
            with lock:
                writer.metrics(role, ident, msg.values, msg.wall_time or time.time())
                writer.flush()

    feed.listeners.append(on_sample)
    try:
        _follow(feed, state, stop, out, f"run {run!r} on {cfg.bus.connect} -> {writer.folder}")
    except KeyboardInterrupt:
        pass
    finally:
        feed.close()
        with lock:
            writer.close()
    return writer


def _follow(feed: MonitorFeed, state: MonitorState, stop: threading.Event | None, out: Callable[[str], None],
            what: str) -> None:
    """Keep the feed's session up until ``stop`` or the run has ended for ENDED_GRACE_S; ``out`` is told when
    the session opens (``what``: the run, the endpoint, the folder) and why it cannot."""
    stop = stop or threading.Event()
    ended_at, said = None, ""
    while not stop.is_set():
        sessions = feed.sessions
        if feed.maintain():
            if feed.sessions != sessions:
                out(f"lanebus tensorboard: {what}; until the run ends or Ctrl-C")
        elif feed.error != said:
            said = feed.error
            out(f"lanebus tensorboard: waiting for the router: {said}")
        view = state.current()
        if view is not None and view.phase(state.clock()) == "ended":
            ended_at = ended_at or time.monotonic()
            if time.monotonic() - ended_at >= ENDED_GRACE_S:
                return
        else:
            ended_at = None
        stop.wait(0.2)


# ---- the command line ----------------------------------------------------------------------------------------------

DESCRIPTION = ("TensorBoard event files of runs: from their archives (SOURCE...), or live from the bus (no SOURCE:\n"
               "--bus.connect, --run), one subfolder of --logdir per run.")
EPILOG = """\
Scalars step at the run's env steps (the learner's learner/env_steps; learner/updates for an offline run)
and carry the messages' wall time. Tags: the learner's metrics by their names (charts/mean_return,
losses/td_loss, policy/lag_mean, ...); every actor's charts/episodic_return, charts/episodic_length and
charts/crashed on one tag each; charts/SPS, env steps/s over the last 10 s; every other process's metrics
under <role><id>/ (actor0/actor/epsilon, recorder0/recorder/bytes). A run folder's summary.json adds
eval/mean_return (the trained policy), eval/mean_return/<policy> and the eval/table text; the run's config
adds the hyperparameters text. Live, it subscribes only (the run's read-only monitor user, as lanebus
monitor) and flushes every message as it arrives, until the run ends or Ctrl-C.
Needs the tensorboard package: pip install 'lanebus[tensorboard]'.

  lanebus tensorboard runs/demo-*/ --logdir runs/tb && tensorboard --logdir runs/tb
  lanebus tensorboard --run demo --logdir runs/tb-live"""


def add_tensorboard_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.description, p.epilog = DESCRIPTION, EPILOG
    p.add_argument("sources", nargs="*", metavar="SOURCE",
                   help="run folders, archive indexes or .mcap files (every piece of an archive is read); none: "
                        "the live run on --bus.connect")
    p.add_argument("--logdir", required=True, metavar="DIR",
                   help="where the event files go: DIR/<run folder name>/ per archive (a loose .mcap: its file "
                        "name), DIR/<run>/ live; the folder TensorBoard is given (tensorboard --logdir DIR)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the event files a run's subfolder already holds (default: refuse, since "
                        "TensorBoard would show the old and the new together)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_arguments(p, LiveConfig, only=("run", "bus.connect", "bus.config_file", "bus.auth"))


def tensorboard_main(args: argparse.Namespace) -> int:
    """``lanebus tensorboard``: exit code 0; an error of use (ConfigError, FileNotFoundError, ValueError, the
    tensorboard package missing) is raised for ``commands.main`` (exit code 2)."""
    live_flags = overrides_from_args(args)
    cfg = from_dict(LiveConfig, live_flags)
    tensorboard_modules()
    if args.sources:
        if live_flags:
            raise ConfigError("--run and --bus.* are for a live export: give SOURCE... or them, not both")
        writers = export_archives(args.sources, args.logdir, args.overwrite, progress=not args.quiet)
    else:
        writers = [export_live(cfg, args.logdir, args.overwrite)]
    for writer in writers:
        print(writer.describe())
    print(f"view them: tensorboard --logdir {args.logdir}")
    return 0
