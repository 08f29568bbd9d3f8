"""One frame of ``lanebus monitor``'s dashboard, drawn from a
:class:`~lanebus.deploy.observe.monitor.MonitorState`: the header, the tables of processes, actors, the
learner, the recorder and rejected messages, and the return chart (deploy/observe/monitor_chart.py), as one
rich renderable with no escape codes of its own.

    Console(width=120).print(render(state, "tcp/127.0.0.1:7447"))
"""

from __future__ import annotations

import re

from rich import box
from rich.columns import Columns
from rich.console import Group, RenderableType
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from lanebus.deploy.observe.monitor import RETRY_S, MonitorState, Process, RunView
from lanebus.deploy.observe.monitor_chart import chart

__all__ = ["render"]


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
                  chart(run, width)]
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
