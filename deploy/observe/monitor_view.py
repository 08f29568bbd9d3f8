"""``lanebus monitor``: the terminal dashboard (rich) drawn from :class:`lanebus.deploy.observe.monitor.MonitorState`.

:func:`render` turns the state into one frame (a rich renderable: tables and a text plot, no escape codes
of its own); :func:`run_monitor` opens the feed and redraws it in a ``rich.live.Live`` until Ctrl-C, or,
with ``once``, collects for that many seconds and prints one frame.

    lanebus monitor                                   # the local run, no flags
    lanebus monitor --once 5 --width 140              # one frame after 5 s, for scripts and tests
    lanebus monitor --run night1 --bus.connect tcp/10.0.0.5:7450
"""

from __future__ import annotations

import argparse
import logging
import re
import signal
import sys
import time

from rich import box
from rich.columns import Columns
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from lanebus.common.bus.session import BusError
from lanebus.common.config.options import ConfigError, add_arguments
from lanebus.deploy.observe.monitor import RETRY_S, MonitorConfig, MonitorFeed, MonitorState, Process, RunView, monitor_config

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

_BLOCKS = " ▁▂▃▄▅▆▇█"


# -- formatting ---------------------------------------------------------------------------------------------
def _num(v: float | None, digits: int = 0, none: str = "—") -> str:
    if v is None:
        return none
    return f"{v:,.{digits}f}"


def _bytes(n: float | None) -> str:
    if n is None:
        return "—"
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n:.0f} B"


def _dur(s: float | None) -> str:
    if s is None:
        return "—"
    s = max(s, 0.0)
    if s < 60:
        return f"{s:.0f}s"
    if s < 3600:
        return f"{int(s // 60)}m{int(s % 60):02d}s"
    return f"{int(s // 3600)}h{int(s % 3600 // 60):02d}m"


def _table(title: str, *columns: str, right_from: int = 1, gap: int = 2) -> Table:
    t = Table(title=title, title_justify="left", title_style="bold", box=box.SIMPLE_HEAD,
              padding=(0, gap - gap // 2, 0, gap // 2), pad_edge=False, show_edge=False, min_width=len(title))
    for i, c in enumerate(columns):
        t.add_column(c, justify="right" if i >= right_from else "left", no_wrap=True)
    return t


def _pairs(title: str, rows: list[tuple[str, str]]) -> Table:
    t = Table(title=title, title_justify="left", title_style="bold", box=None, show_header=False, padding=(0, 1),
              pad_edge=False)
    t.add_column("what", style="dim", no_wrap=True)
    t.add_column("value", justify="right", no_wrap=True)
    for k, v in rows:
        t.add_row(k, v)
    return t


# -- panels ---------------------------------------------------------------------------------------------------
def _header(state: MonitorState, run: RunView | None, now: float, endpoint: str) -> Text:
    t = Text()
    t.append("lanebus monitor", style="bold")
    t.append(f"  {endpoint}  ")
    if run is None:
        t.append("waiting for a run on the bus" + (f" (--run {state.pinned})" if state.pinned else ""),
                 style="yellow")
        t.append(f"  ·  listening for {_dur(now - state.started)}; publishes nothing")
        return t
    phase = run.phase(now)
    style = {"running": "green", "finished": "cyan", "stopping": "yellow", "ended": "red"}[phase]
    t.append("run ")
    t.append(run.name, style="bold")
    t.append(" (--run)" if state.pinned else " (newest on the bus)")
    t.append("  ")
    t.append(f"● {phase}", style=f"bold {style}")
    if phase == "ended":
        t.append(f" {_dur(now - run.last_heard)} ago; last state below")
    elif run.finished:
        t.append(f" ({run.finished})")
    t.append(f"\nfirst heard {_dur(now - run.first_heard)} ago, last message {_dur(now - run.last_heard)} ago  ·  "
             f"env steps {_num(run.env_steps)}  ·  episodes {run.episodes}  ·  "
             f"return (last {len(run.returns)}) {_num(run.mean_return, 2)}")
    if run.stopped:
        t.append(f"  ·  STOP ({run.stopped})", style="yellow")
    others = [r for r in state.runs.values() if r is not run]
    if others:
        t.append("\nother runs heard: " + ", ".join(
            f"{r.name} ({'ended' if r.ended(now) else 'up'})"
            for r in sorted(others, key=lambda r: -r.last_heard)[:6]), style="dim")
    return t


def _token(p: Process, now: float) -> tuple[str, str]:
    """(token column, for-how-long column)."""
    if p.alive:
        return "[green]alive[/]", ("≥" if p.before_monitor else "") + _dur(now - p.since)
    if p.unseen:  # the monitor's session closed while it was up
        return "[yellow]unknown[/]", "—"
    if p.token_seen:
        return "[red]gone[/]", f"{_dur(now - p.left_at)} ago" if p.left_at is not None else "—"
    return "[dim]no token[/]", "—"


def _processes(run: RunView, now: float) -> Table:
    t = _table("processes", "process", "token", "up", "restarts", "messages", "last message", right_from=2)
    for p in run.shown_processes():
        token, up = _token(p, now)
        last = f"{_dur(now - p.heard_at)} ago" if p.heard_at is not None else "—"
        if p.final:
            last += " (final)"
        t.add_row(escape(p.name), token, up, str(p.restarts), _num(p.messages), last)
    return t


def _actors(run: RunView, now: float, max_rows: int) -> Table:
    newest = run.newest_version()
    t = _table("actors", "actor", "env\nsteps", "steps\n/s", "epi-\nsodes", f"return\n({run.window})",
               "crash\nrate", "ε", "policy\nversion", "lag", "re-\nstarts", "credit\nwait", gap=1)
    actors = run.actors()
    for p in actors[:max_rows]:
        version = p.value("policy/version")
        lag = newest - version if newest is not None and version is not None else None
        eps = p.value("actor/epsilon")
        gone = p.token_seen and not p.alive
        t.add_row(f"[red]{p.ident}[/]" if gone else str(p.ident), _num(p.env_steps), _num(p.steps_per_s, 1),
                  _num(p.episodes), _num(p.mean_return, 2), _num(p.crash_rate, 2), _num(eps, 3), _num(version),
                  _num(lag), str(p.restarts), _dur(p.value("actor/credit_wait_s")))
    if len(actors) > max_rows:
        t.add_row(f"+{len(actors) - max_rows} more", *[""] * 10)
    if not actors:
        t.add_row("[dim]none yet[/]", *[""] * 10)
    return t


def _learner(run: RunView) -> Table:
    p = run.one("learner")
    if p is None:
        return _pairs("learner", [("", "[dim]not heard yet[/]")])
    v = p.value
    loss_name = next((k for k in ("losses/td_loss", "losses/policy_loss", "losses/value_loss") if k in p.values),
                     None)
    rows = [("updates", _num(v("learner/updates"))), ("updates/s", _num(p.updates_per_s, 1)),
            ("env steps taken", _num(v("learner/env_steps"))), ("episodes", _num(v("learner/episodes"))),
            (f"loss ({loss_name.split('/')[-1]})" if loss_name else "loss",
             _num(v(loss_name), 4) if loss_name else "—"),
            ("replay size", _num(v("replay/size"))), ("policy version", _num(v("policy/version"))),
            ("staleness (lag mean / max)", f"{_num(v('policy/lag_mean'), 2)} / {_num(v('policy/lag_max'))}"),
            ("mean return (learner)", _num(v("charts/mean_return"), 2)),
            ("seq gaps / actor restarts", f"{_num(v('ingest/seq_gaps'))} / {_num(v('ingest/actor_restarts'))}"),
            ("weights published", _num(v("learner/weights_published")))]
    if run.generation is not None:
        rows.append(("generation", _num(run.generation)))
    if run.credit is not None:
        rows.append(("credit (inserted / limit)", f"{_num(run.credit[1])} / {_num(run.credit[0])}"))
    if run.finished:
        rows.append(("FINISHED", escape(run.finished)))
    return _pairs("learner", rows)


def _recorder(run: RunView) -> Table:
    p = run.one("recorder")
    traffic = [("bus messages seen", _num(sum(run.messages.values()))),
               ("bus bytes seen", _bytes(sum(run.bytes.values())))]
    if p is None:
        return _pairs("recorder", [("", "[dim]not heard yet[/]"), *traffic])
    v = p.value
    return _pairs("recorder", [
        ("messages archived", _num(v("recorder/messages"))), ("archive bytes", _bytes(v("recorder/bytes"))),
        ("sequence gaps", _num(v("recorder/seq_gaps"))), ("archived raw (rejected)", _num(v("recorder/rejected"))),
        ("channels / pieces", f"{_num(v('recorder/channels'))} / {_num(v('recorder/pieces'))}"),
        ("weights skipped", _num(v("recorder/weights_skipped"))), *traffic])


def _rejected(run: RunView) -> Table:
    by_reason = run.rejected()
    names = sorted({n for counts in by_reason.values() for n in counts})
    t = _table("rejected messages", "reason", *map(escape, names), "monitor")
    for reason in sorted(set(by_reason) | set(run.dropped)):
        counts = by_reason.get(reason, {})
        t.add_row(escape(reason), *[_num(counts.get(n)) if n in counts else "" for n in names],
                  _num(run.dropped.get(reason)) if reason in run.dropped else "")
    if not by_reason and not run.dropped:
        t.add_row("[dim]none[/]", *[""] * len(names), "")
    return t


def plot_curve(points: list[tuple[float, float]], width: int = 60, height: int = 6) -> Text:
    """A text plot of y against x: ``width`` columns, each the mean y of the points in its x range, drawn as
    eighth blocks ``height`` rows high, with the y range on the left and the x range below."""
    out = Text()
    if not points:
        out.append("no episodes yet", style="dim")
        return out
    width, height = max(width, 8), max(height, 2)
    x_hi = max(x for x, _ in points) or 1.0
    sums, counts = [0.0] * width, [0] * width
    for x, y in points:
        i = min(int(max(x, 0.0) / x_hi * width), width - 1)
        sums[i] += y
        counts[i] += 1
    cols, last = [], None
    for s, n in zip(sums, counts):
        last = s / n if n else last  # an empty column repeats the one before
        cols.append(last)
    shown = [c for c in cols if c is not None]
    lo, hi = min(shown), max(shown)
    if hi - lo < 1e-9:
        lo, hi = lo - 1.0, hi + 1.0
    levels = [None if c is None else max(1, round((c - lo) / (hi - lo) * height * 8)) for c in cols]
    label = max(len(f"{hi:.1f}"), len(f"{lo:.1f}"))
    for r in range(height):
        floor = (height - 1 - r) * 8
        tick = f"{hi:.1f}" if r == 0 else f"{lo:.1f}" if r == height - 1 else ""
        out.append(f"{tick:>{label}} │", style="dim")
        out.append("".join(" " if lv is None else _BLOCKS[min(max(lv - floor, 0), 8)] for lv in levels),
                   style="cyan")
        out.append("\n")
    right = f"{x_hi:,.0f} env steps"
    out.append(" " * label + " └" + "─" * width + "\n", style="dim")
    out.append(" " * (label + 2) + "0" + right.rjust(width - 1), style="dim")
    return out


def _chart(run: RunView, width: int) -> Group:
    title = Text(f"episode return against env steps ({len(run.curve)} episodes, the mean of each column)",
                 style="bold")
    return Group(title, plot_curve(run.curve, width=max(min(width - 12, 100), 20), height=6))


def render(state: MonitorState, endpoint: str = "", now: float | None = None, width: int = 120,
           max_actor_rows: int = 16, connection: str = "") -> RenderableType:
    """One frame of the dashboard, from the state as it is now (``connection``: why there is no session, if
    there is none)."""
    now = state.clock() if now is None else now
    with state.lock:
        run = state.current(now)
        parts: list[RenderableType] = [_header(state, run, now, endpoint)]
        if connection:  # the first clause of the error (Zenoh's own text goes on to name its source file)
            why = re.split(r"!| at /|; ", connection, maxsplit=1)[0]
            parts.append(Text(f"no session with the router, trying again every {RETRY_S:.0f} s: {why}",
                              style="yellow"))
        if run is None:
            return Group(*parts)
        parts += [_processes(run, now), _actors(run, now, max_actor_rows),
                  Columns([_learner(run), _recorder(run), _rejected(run)], padding=(0, 3)),
                  _chart(run, width)]
        notes = []
        if run.unconfirmed_actor_ids():
            notes.append(f"rollouts from {run.unconfirmed_actor_ids()} actor ids with no metrics and no token "
                         "(not shown)")
        if state.other_runs:
            notes.append(f"{state.other_runs} messages of other runs ignored (--run)")
        if state.drops.total:
            notes.append("the monitor refused " + ", ".join(f"{n} {k}" for k, n in sorted(state.drops.counts.items())))
        if notes:
            parts.append(Text("  ·  ".join(notes), style="dim"))
        return Group(*parts)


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
    bridge = None
    if foxglove is not None:
        from lanebus.deploy.observe.foxglove_bridge import FoxgloveBridge

        bridge = FoxgloveBridge(foxglove, name=f"lanebus {cfg.run or 'monitor'}").start()
        feed.listeners.append(bridge.on_sample)
        print(f"lanebus monitor: Foxglove WebSocket server on {bridge.url}", file=sys.stderr)

    def frame() -> RenderableType:
        try:
            return render(state, cfg.bus.connect, width=console.width, connection=feed.error,
                          max_actor_rows=max(4, console.height - 30) if once is None else 64)
        except Exception as exc:  # noqa: BLE001 -- whatever came in, the dashboard stays up
            logging.getLogger("lanebus.monitor").exception("monitor: drawing the frame failed")
            return Text(f"lanebus monitor: drawing the frame failed: {exc!r}", style="red")

    try:
        if once is not None:
            deadline = time.monotonic() + max(once, 0.0)
            while True:  # a router that is not up yet is tried again until the time is over
                feed.maintain()
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                time.sleep(min(left, 0.2))
            if not feed.sessions:
                raise BusError(feed.error)
            console.print(frame())
            return state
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
    finally:
        feed.close()
        if bridge is not None:
            bridge.close()
    return state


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

