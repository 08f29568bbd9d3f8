"""``lanebus plot ARCHIVE... -o curves.png``: learning curves from the Metrics messages of run archives.

Each source is a run folder, an archive index or an .mcap file (``read_archive`` reads every piece as one
stream); each is one run, named by the ``run`` of its ``config`` metadata. The default figure has, for
every run on the same axes:

- return (the learner's ``charts/mean_return``: the mean of the last 20 episodes of the behaviour policy,
  or a search generation's mean score) against env steps and against wall time,
- crash rate (``charts/crash_rate``, the same episodes) against env steps and against wall time,
- loss (``losses/td_loss`` for DQN, ``losses/policy_loss`` for PPO and REINFORCE) against env steps,
- env steps/s (from ``learner/env_steps`` over 10-s windows of wall time) against wall time,
- policy lag (versions between the learner and the weights that acted, the mean over the pieces taken in
  during 10-s windows) against env steps.

``metrics=["name", ...]`` (``--metric``) draws those metrics instead, one row each, by their names in the
Metrics messages (the learner's if it publishes the name, else every other publisher's of the run merged in
time order, placed on the env-step axis at the learner's count of that moment). Env steps are the
learner's ``learner/env_steps`` (all actors); wall time counts from the run's first metrics message. Where a
run folder has a ``summary.json`` with an evaluation, return panels also get evaluation returns as horizontal
lines: the best rule (the expert or a rule of actors/evaluation/rules.py), the expert, the planner and the best
constant policy. ``band=True`` (``--band``) draws runs that differ only in their seed as one mean line with
a 95% bootstrap band (deploy/observe/bands.py).

    fig = plot_archives(["runs/dqn-20261214-120000", "runs/ppo-20261214-130000"], "curves.png")
    [line.get_label() for line in fig.axes[0].get_lines()]   # the runs, then the references
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from lanebus.actors.evaluation.rules import RULES
from lanebus.common.archive.mcap_file import channel_counts, read_metadata
from lanebus.common.archive.pieces import archive_pieces, read_archive
from lanebus.common.bus import keys, wire
from lanebus.deploy.observe.bands import draw_group, group_labels, group_runs

__all__ = ["DEFAULT_PANELS", "X_AXES", "PlotError", "RunCurves", "describe", "load_run", "plot_archives", "run_labels",
           "run_config", "archived_metrics"]

RETURN, CRASH, LOSS, RATE, LAG = ("charts/mean_return", "charts/crash_rate", "@loss", "@steps_per_s", "@lag")
LOSSES = ("losses/td_loss", "losses/policy_loss")  # a run's loss: the first of these its learner publishes
RATE_WINDOW_S = 10.0
X_AXES = ("both", "steps", "time")
REFERENCE_GID = "lanebus-reference"

# (metric, x axis) per panel, row by row in two columns
DEFAULT_PANELS = ((RETURN, "steps"), (RETURN, "time"), (CRASH, "steps"), (CRASH, "time"), (LOSS, "steps"),
                  (RATE, "time"), (LAG, "steps"))

LABELS = {RETURN: "episode return (behaviour policy)", CRASH: "crash rate (last 20 episodes)",
          LOSS: "loss (td_loss: DQN; policy_loss: PPO, REINFORCE)", RATE: "env steps/s (10-s windows)",
          LAG: "policy lag (versions, 10-s windows)"}
TITLES = {RETURN: "mean return of the last 20 episodes", CRASH: "crash rate", LOSS: "loss",
          RATE: "throughput", LAG: "policy lag"}


class PlotError(ValueError):
    """Nothing to plot, or a metric no archive holds; the message names what there is."""


@dataclass
class RunCurves:
    """One run's Metrics messages, as (log time ns, values) per publisher ('learner/0', 'actor/1', ...)."""

    name: str
    source: str
    by_publisher: dict[str, list[tuple[int, dict[str, float]]]] = field(default_factory=dict)
    references: dict[str, float] = field(default_factory=dict)  # policy -> evaluation mean return
    config: dict = field(default_factory=dict)  # the run's config (archive metadata, else config.json)

    @property
    def learner(self) -> list[tuple[int, dict[str, float]]]:
        return self.by_publisher.get("learner/0", [])

    @property
    def t0_ns(self) -> int:
        return min((msgs[0][0] for msgs in self.by_publisher.values() if msgs), default=0)

    @property
    def duration_s(self) -> float:
        end = max((msgs[-1][0] for msgs in self.by_publisher.values() if msgs), default=0)
        return (end - self.t0_ns) / 1e9

    def names(self) -> set[str]:
        return {k for msgs in self.by_publisher.values() for _, values in msgs for k in values}

    def has_env_steps(self) -> bool:
        return any("learner/env_steps" in v for _, v in self.learner)

    def _steps_at(self, times: list[int], steps: list[float], t_ns: int) -> float:
        """The learner's env steps at log time ``t_ns``: its last metrics message at or before it (0 before
        the first)."""
        i = bisect.bisect_right(times, t_ns) - 1
        return 0.0 if i < 0 else steps[i]

    def points(self, metric: str) -> list[tuple[int, float, float]]:
        """(log time ns, env steps, value) of ``metric`` (a Metrics name, or LOSS, RATE, LAG), finite only."""
        if metric == LOSS:
            name = next((n for n in LOSSES if any(n in v for _, v in self.learner)), None)
            return self.points(name) if name else []
        if metric == RATE:
            return self._rate()
        if metric == LAG:
            return self._lag()
        learner = [(t, v) for t, v in self.learner if metric in v]
        if learner:
            out = [(t, v.get("learner/env_steps", math.nan), v[metric]) for t, v in learner]
        else:
            merged = sorted((t, v[metric]) for who, msgs in self.by_publisher.items() if who != "learner/0"
                            for t, v in msgs if metric in v)
            clock = [(t, v["learner/env_steps"]) for t, v in self.learner if "learner/env_steps" in v]
            times, steps = [t for t, _ in clock], [s for _, s in clock]
            out = [(t, self._steps_at(times, steps, t) if clock else math.nan, value) for t, value in merged]
        return [p for p in out if math.isfinite(p[2])]

    def _rate(self) -> list[tuple[int, float, float]]:
        steps = [(t, v["learner/env_steps"]) for t, v in self.learner if "learner/env_steps" in v]
        out, j = [], 0
        for t, s in steps:
            while j + 1 < len(steps) and (t - steps[j + 1][0]) / 1e9 >= RATE_WINDOW_S:
                j += 1
            dt = (t - steps[j][0]) / 1e9
            if dt >= RATE_WINDOW_S / 2 and s >= steps[j][1]:
                out.append((t, s, (s - steps[j][1]) / dt))
        return out

    def _lag(self) -> list[tuple[int, float, float]]:
        """Mean lag over the pieces taken in during the last 10 s of wall time: the learner reports the mean
        since it started (``policy/lag_mean``) and the pieces (``ingest/rollouts``), so the window's mean is the
        difference of their products over the difference of the pieces. The running mean where no such
        difference is there (the first 10 s, a learner without ``ingest/rollouts``, a restarted learner's
        counters)."""
        rows = [(t, v.get("learner/env_steps", math.nan), v["policy/lag_mean"], v.get("ingest/rollouts"))
                for t, v in self.learner if "policy/lag_mean" in v]
        out, j = [], 0
        for t, steps, mean, pieces in rows:
            while j + 1 < len(rows) and (t - rows[j + 1][0]) / 1e9 >= RATE_WINDOW_S:
                j += 1
            lag = mean
            _, _, mean0, pieces0 = rows[j]
            if pieces is not None and pieces0 is not None and pieces > pieces0 and (t - rows[j][0]) / 1e9 >= RATE_WINDOW_S / 2:
                lag = (mean * pieces - mean0 * pieces0) / (pieces - pieces0)
            out.append((t, steps, lag))
        return [p for p in out if math.isfinite(p[2])]


def run_config(source: str | Path, pieces) -> dict:
    """The config of the archive's metadata, else of the run folder's config.json; {} if neither reads."""
    texts = [read_metadata(piece.path).get("config", {}).get("json") for piece in pieces]
    where = Path(source) if Path(source).is_dir() else Path(source).parent
    for text in [t for t in texts if t] + [where / "config.json"]:
        try:
            config = json.loads(text) if isinstance(text, str) else json.loads(text.read_text())
            return config if isinstance(config, dict) else {}
        except (OSError, ValueError):
            continue
    return {}


def _references(source: str | Path) -> dict[str, float]:
    """Every evaluated policy's mean return (the references among them) from the run folder's summary.json."""
    where = Path(source)
    summary = (where if where.is_dir() else where.parent) / "summary.json"
    try:
        evaluated = json.loads(summary.read_text()).get("eval") or []
    except (OSError, ValueError, AttributeError):
        return {}
    return {str(r.get("policy")): float(r["mean_return"]) for r in evaluated if isinstance(r, dict)
            and isinstance(r.get("mean_return"), (int, float))}


def archived_metrics(source: str | Path, pieces, run: str | None, progress: bool = False, desc: str = "read"):
    """(MCAP message, its decoded Metrics) of every well-formed Metrics message of run ``run`` (None: any) in the
    archive's ``pieces``, in log-time order; of finished pieces only the metrics channels are read."""
    counts = [channel_counts(p.path) for p in pieces]
    topics = total = None
    if all(c is not None for c in counts):
        topics = {t for c in counts for t in c if keys.is_metrics(t, run)}
        total = sum(n for c in counts for t, n in c.items() if t in topics)
    with tqdm(total=total, unit="msg", desc=desc, disable=not progress, dynamic_ncols=True, leave=False) as bar:
        for m in read_archive(source, topics):
            if m.type_name != "Metrics" or not keys.is_metrics(m.topic, run):
                continue
            bar.update()
            try:
                yield m, wire.decode("Metrics", m.data)
            except wire.WireError:
                continue


def load_run(source: str | Path, progress: bool = False) -> RunCurves:
    """Every Metrics message of the run archived at ``source``. FileNotFoundError if there is no archive."""
    pieces = [p for p in archive_pieces(source) if p.state != "missing"]
    if not pieces:
        raise FileNotFoundError(f"{str(source)!r}: every piece of its archive is missing")
    config = run_config(source, pieces)
    name = str(config.get("run") or "") or None
    run = RunCurves(name or "", str(source), references=_references(source), config=config)
    seen_runs: set[str] = set()
    for m, msg in archived_metrics(source, pieces, name, progress, f"read {name or Path(source).name}"):
        parts = m.topic.split("/")
        seen_runs.add(parts[1])
        run.by_publisher.setdefault("/".join(parts[3:5]), []).append((m.log_time_ns, dict(msg.values)))
    if not run.name:
        run.name = min(seen_runs) if len(seen_runs) == 1 else Path(source).name
    for msgs in run.by_publisher.values():
        msgs.sort(key=lambda tv: tv[0])
    return run


def _panels(metrics: Sequence[str], x: str) -> list[tuple[str, str] | None]:
    if x not in X_AXES:
        raise PlotError(f"--x {x!r}: choose one of {list(X_AXES)}")
    if not metrics:
        panels = [p for p in DEFAULT_PANELS if x == "both" or p[1] == x]
        return panels if x != "both" else panels + [None] * (len(panels) % 2)
    axes = ("steps", "time") if x == "both" else (x,)
    return [(m, a) for m in metrics for a in axes]


def _check_metrics(runs: list[RunCurves], metrics: Sequence[str]) -> None:
    available = set().union(*(r.names() for r in runs))
    for m in metrics:
        if m not in available:
            shown = ", ".join(sorted(available)) or "none: the archives hold no Metrics messages"
            raise PlotError(f"--metric {m!r}: no Metrics message in {'these archives' if len(runs) > 1 else 'the archive'} "
                            f"has it; the metrics there are: {shown}")


def _labels(runs: list[RunCurves]) -> list[str]:
    names = [r.name for r in runs]
    return [f"{n} ({Path(r.source).name})" if names.count(n) > 1 else n for n, r in zip(names, runs)]


def plot_archives(sources: Sequence[str | Path], out: str | Path | None = None, metrics: Sequence[str] = (),
                  x: str = "both", title: str | None = None, references: bool = True,
                  progress: bool = False, band: bool = False):
    """Draw the curves of every run in ``sources`` (see the module docstring) and save them to ``out`` (PNG,
    or any format matplotlib writes, by its suffix); returns the matplotlib Figure. ``band``: runs that differ
    only in their seed as one mean line and its 95% bootstrap band. PlotError for an unknown metric or when
    there is nothing to draw."""
    panels = _panels(metrics, x)
    runs = [load_run(s, progress=progress) for s in sources]
    if not runs:
        raise PlotError("no archive given")
    _check_metrics(runs, metrics)
    minutes = max(r.duration_s for r in runs) > 1200
    fig, rows, cols = _figure(len(panels))
    groups = group_runs(runs) if band else [[r] for r in runs]
    labels = group_labels(groups) if band else _labels(runs)
    colors = [f"C{i % 10}" for i in range(len(groups))]
    drawn = 0
    for k, panel in enumerate(panels):
        ax = fig.add_subplot(rows, cols, k + 1)
        if panel is None:
            ax.set_visible(False)
            continue
        drawn += _draw_panel(ax, panel, groups, labels, colors, minutes, references, titled=len(panels) > 1)
    if not drawn:
        raise _nothing_to_plot(sources, runs)
    _lay_out(fig, len(panels), title)
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out)
    return fig


def _figure(n_panels: int):
    """An empty Agg figure sized for ``n_panels`` (one wide panel, or a grid two across); (fig, rows, cols)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = 1 if n_panels == 1 else 2
    rows = math.ceil(n_panels / cols)
    fig = Figure(figsize=(8, 4.5) if n_panels == 1 else (13, 3.4 * rows), dpi=110)
    FigureCanvasAgg(fig)
    return fig, rows, cols


def _curve(run: RunCurves, metric: str, axis: str, minutes: bool) -> tuple[list[float], list[float]]:
    pts = run.points(metric)
    if axis == "steps":
        pts = [p for p in pts if math.isfinite(p[1])]
        return [p[1] for p in pts], [p[2] for p in pts]
    return [(p[0] - run.t0_ns) / (60e9 if minutes else 1e9) for p in pts], [p[2] for p in pts]


def _draw_panel(ax, panel: tuple[str, str], groups: list[list[RunCurves]], labels: list[str], colors: list[str],
                minutes: bool, references: bool, titled: bool) -> int:
    """One metric against one axis for every group of runs (a run, or a mean and its band), and the reference
    lines on a return panel; returns how many groups had points to draw."""
    metric, axis = panel
    drawn = sum(draw_group(ax, [_curve(r, metric, axis, minutes) for r in group], label, color)
                for group, label, color in zip(groups, labels, colors))
    if references and metric == RETURN:
        _reference_lines(ax, [r for group in groups for r in group])
    ax.set_xlabel("env steps (all actors)" if axis == "steps" else
                  f"wall time ({'min' if minutes else 's'} since the run's first metrics)")
    ax.set_ylabel(LABELS.get(metric, metric))
    if titled:
        ax.set_title(f"{TITLES.get(metric, metric)} against {'env steps' if axis == 'steps' else 'wall time'}",
                     fontsize=10)
    ax.grid(alpha=0.3)
    return drawn


def _nothing_to_plot(sources: Sequence[str | Path], runs: list[RunCurves]) -> PlotError:
    names = sorted(set().union(*(r.names() for r in runs)))
    return PlotError(f"nothing to plot: the Metrics messages of {[str(s) for s in sources]} hold none of the "
                     f"plotted metrics on these axes (a run without learner/env_steps, such as an offline one, "
                     f"has no env-step axis: try --metric NAME --x time); the metrics there are: "
                     f"{', '.join(names) or 'none'}")


def _lay_out(fig, n_panels: int, title: str | None) -> None:
    """The legend and the title, and the panels fit around them."""
    if n_panels == 1:  # one panel (a single --metric): the legend inside, the title above
        fig.axes[0].legend(fontsize=8, loc="lower right")
        if title:
            fig.axes[0].set_title(title, fontsize=10)
        fig.tight_layout()
    else:  # a grid: one legend for every panel, above them
        handles, names = _legend_entries(fig)
        ncol = max(1, min(len(names), 5, 180 // (max(map(len, names)) + 6)))  # rows that fit 13 in
        height = fig.get_figheight()
        top = 1 - (0.08 + 0.22 * math.ceil(len(names) / ncol) + (0.3 if title else 0)) / height
        fig.legend(handles, names, loc="upper center", ncol=ncol, fontsize=9, frameon=False,
                   bbox_to_anchor=(0.5, 1 - (0.3 if title else 0.02) / height))
        if title:
            fig.suptitle(title, fontsize=11)
        fig.tight_layout(rect=(0, 0, 1, top))


def _legend_entries(fig) -> tuple[list, list[str]]:
    """Each run once and each reference line once, from whichever panels drew them."""
    handles, names = [], []
    for ax in fig.axes:
        for line in ax.get_lines():
            label = line.get_label()
            if not label.startswith("_") and label not in names:
                handles.append(line)
                names.append(label)
    return handles, names


def _reference_lines(ax, runs: list[RunCurves]) -> None:
    """The planner, the best rule (of the expert and RULES), the expert, the best constant and always-stay: the
    first run's evaluation of each (runs of one task play the same seeds)."""
    refs: dict[str, float] = {}
    for run in runs:
        for policy, value in run.references.items():
            refs.setdefault(policy, value)
    rule = max((k for k in refs if k in RULES), key=refs.get, default=None)
    if rule is not None and refs.get("expert", -math.inf) >= refs[rule]:
        rule = "expert"
    constant = max((k for k in refs if k.startswith("always-")), key=refs.get, default=None)
    lines = [("planner", "planner", "-", "0.25"), (rule, f"best rule: {rule}", (0, (6, 2, 1, 2)), "0.35"),
             ("expert", "expert", "--", "k"), (constant, f"{constant}, the best constant", ":", "k"),
             ("always-stay", "always-stay", "-.", "k")]
    shown = set()
    for policy, label, style, color in lines:
        if policy in refs and policy not in shown:
            shown.add(policy)
            ax.axhline(refs[policy], color=color, linestyle=style, linewidth=1,
                       label=f"{label} (eval {refs[policy]:.2f})", gid=REFERENCE_GID)


def run_labels(fig) -> list[str]:
    """The runs drawn in the figure (its legend's entries less the reference lines), in legend order."""
    seen: list[str] = []
    for ax in fig.axes:
        for line in ax.get_lines():
            label = line.get_label()
            if line.get_gid() != REFERENCE_GID and not label.startswith("_") and label not in seen:
                seen.append(label)
    return seen


def describe(fig, out: str | Path) -> str:
    """One line for the terminal: where the figure went and what it holds."""
    shown = [ax.get_title() or ax.get_ylabel() for ax in fig.axes if ax.get_visible()]
    return f"{out}: {len(shown)} panel(s) of {', '.join(run_labels(fig)) or 'no run'}"
