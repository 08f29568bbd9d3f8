"""``lanebus monitor``: the terminal dashboard (rich) drawn from :class:`lanebus.deploy.observe.monitor.MonitorState`.

:func:`render` (deploy/observe/monitor_frame.py) turns the state into one frame (a rich renderable: tables
and a text plot, no escape codes of its own); this module is the command: its flags, and
:func:`run_monitor`, which opens the feed and redraws it in a ``rich.live.Live`` until Ctrl-C, or, with
``once``, collects for that many seconds and prints one frame.

    lanebus monitor                                   # the local run, no flags
    lanebus monitor --once 5 --width 140              # one frame after 5 s, for scripts and tests
    lanebus monitor --run night1 --bus.connect tcp/10.0.0.5:7450
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time
from typing import Callable

from rich.console import Console, RenderableType
from rich.live import Live
from rich.text import Text

from lanebus.common.bus.session import BusError
from lanebus.common.config.options import ConfigError, add_arguments
from lanebus.deploy.observe.monitor import MonitorConfig, MonitorFeed, MonitorState, monitor_config
from lanebus.deploy.observe.monitor_chart import plot_curve
from lanebus.deploy.observe.monitor_frame import render

__all__ = ["render", "plot_curve", "run_monitor", "monitor_main", "add_monitor_arguments", "DESCRIPTION"]

DESCRIPTION = ("A live terminal dashboard of a run, built only from the messages on its bus: which roles are\n"
               "alive and for how long, every actor's env steps/s, episodes, running mean return and crash rate,\n"
               "exploration or policy version and lag, restarts; the learner's updates/s, loss, replay size,\n"
               "policy version and staleness; the recorder's messages, bytes and sequence gaps; every role's\n"
               "rejected messages by reason; and a plot of episode return against env steps.\n\n"
               "It publishes nothing: its Zenoh session declares no liveliness token, no publisher and no\n"
               "queryable, and presents the run's read-only monitor user.")

EPILOG = ("Without --run it follows the newest run on the bus (the one heard first most recently among those\n"
          "still up or heard from in the last 10 s) and switches when a new run starts; the header names it.\n"
          "Start it before or after a run; when the run ends it keeps the last state, marked ended. It shows\n"
          "`lanebus replay` the same way (replayed archives carry no liveliness tokens: those rows say\n"
          "'no token'). Against a run that you started, it finds the run's monitor credentials by\n"
          "--bus.connect (as every lanebus tool does) and presents nothing else, never a role's; with\n"
          "--bus.auth false or --bus.config-file it presents none of its own; --bus.listen is not used.\n"
          "Ctrl-C quits and leaves the last frame on the screen.\n\n"
          "  lanebus monitor\n"
          "  lanebus monitor --once 5 --width 140\n"
          "  lanebus monitor --run night1 --bus.connect tcp/10.0.0.5:7450")


# -- the command ----------------------------------------------------------------------------------------------
def add_monitor_arguments(p: argparse.ArgumentParser) -> None:
    """``lanebus monitor``'s flags (other outputs of the same feed, such as a Foxglove bridge, add theirs
    here and hang a listener on ``MonitorFeed.listeners``)."""
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.description = DESCRIPTION
    p.epilog = EPILOG
    p.add_argument("--once", "--snapshot", dest="once", nargs="?", type=float, const=5.0, default=None,
                   metavar="SECONDS", help="collect for SECONDS (default 5), print one frame and exit, instead "
                                           "of the live dashboard (for scripts and tests)")
    p.add_argument("--width", type=int, default=0, metavar="COLUMNS",
                   help="draw this many columns wide (default: the terminal's width; 80 when not a terminal)")
    p.add_argument("--foxglove", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                   help="also serve what the monitor hears to Foxglove over its WebSocket protocol on "
                        "ws://127.0.0.1:PORT (default 8765; needs pip install -e '.[foxglove]'; see lanebus "
                        "foxglove --help)")
    add_arguments(p, MonitorConfig)


def run_monitor(cfg: MonitorConfig, once: float | None = None, console: Console | None = None,
                foxglove: int | None = None) -> MonitorState:
    """The dashboard until Ctrl-C (or one frame after ``once`` seconds); returns the state it saw.
    BusError if the router cannot be reached or refuses the session. ``foxglove``: also a Foxglove
    WebSocket server on that port, fed from the same session (deploy/observe/foxglove_bridge.py)."""
    console = console or Console()
    state = MonitorState(cfg.run, cfg.window)

    feed = MonitorFeed(cfg, state)
    bridge = _start_bridge(cfg, feed, foxglove) if foxglove is not None else None

    def frame() -> RenderableType:
        try:
            return render(state, cfg.bus.connect, width=console.width, connection=feed.error,
                          max_actor_rows=max(4, console.height - 30) if once is None else 64)
        except Exception as exc:  # noqa: BLE001 -- whatever came in, the dashboard stays up
            logging.getLogger("lanebus.monitor").exception("monitor: drawing the frame failed")
            return Text(f"lanebus monitor: drawing the frame failed: {exc!r}", style="red")

    try:
        if once is not None:
            _collect_for(feed, once)
            console.print(frame())
            return state
        _live(cfg, feed, console, frame)
    finally:
        feed.close()
        if bridge is not None:
            bridge.close()
    return state


def _start_bridge(cfg: MonitorConfig, feed: MonitorFeed, port: int):
    """A Foxglove WebSocket server on ``port``, hung on the feed as a listener."""
    from lanebus.deploy.observe.foxglove_bridge import FoxgloveBridge

    bridge = FoxgloveBridge(port, name=f"lanebus {cfg.run or 'monitor'}").start()
    feed.listeners.append(bridge.on_sample)
    print(f"lanebus monitor: Foxglove WebSocket server on {bridge.url}", file=sys.stderr)
    return bridge


def _collect_for(feed: MonitorFeed, seconds: float) -> None:
    """Keep the feed up for ``seconds`` (a router that is not up yet is tried again until the time is over);
    BusError if no session was ever opened."""
    deadline = time.monotonic() + max(seconds, 0.0)
    while True:
        feed.maintain()
        left = deadline - time.monotonic()
        if left <= 0:
            break
        time.sleep(min(left, 0.2))
    if not feed.sessions:
        raise BusError(feed.error)


def _live(cfg: MonitorConfig, feed: MonitorFeed, console: Console, frame: Callable[[], RenderableType]) -> None:
    """Redraw ``frame()`` full-screen every 1/refresh s until Ctrl-C (not a terminal: only collect), then
    print the last frame."""
    feed.maintain()
    try:
        if not console.is_terminal:  # nothing to redraw on: collect until Ctrl-C, then print the frame
            while True:
                time.sleep(1.0 / cfg.refresh)
                feed.maintain()
        with Live(frame(), console=console, screen=True, auto_refresh=False, redirect_stdout=False,
                  redirect_stderr=True) as live:  # log lines (stderr) go above the frame, not across it
            while True:
                time.sleep(1.0 / cfg.refresh)
                feed.maintain()
                live.update(frame(), refresh=True)
    except KeyboardInterrupt:
        pass
    console.print(frame())  # the last state stays on the screen once the full-screen view is gone


def monitor_main(args: argparse.Namespace) -> int:
    """``lanebus monitor``: exit code 0 (Ctrl-C or --once done), 1 if the bus cannot be reached, 2 for a bad
    option."""
    try:
        cfg = monitor_config(args)
    except ConfigError as exc:
        print(f"lanebus: error: {exc}", file=sys.stderr)
        return 2
    console = Console(width=args.width or None)
    from rich.logging import RichHandler

    root = logging.getLogger()  # log lines to stderr, through rich (the Live view redirects stderr above itself)
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(RichHandler(console=Console(stderr=True), show_path=False))

    def on_term(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, on_term)
    try:
        run_monitor(cfg, args.once, console, foxglove=args.foxglove)
    except (BusError, RuntimeError, OSError) as exc:  # RuntimeError, OSError: the Foxglove server (--foxglove)
        print(f"lanebus monitor: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    return 0

