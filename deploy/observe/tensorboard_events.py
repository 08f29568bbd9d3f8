"""``lanebus tensorboard``'s event side: a run's TensorBoard event file, the tags its metrics get, and the
evaluation and config as text (deploy/observe/tensorboard_export.py feeds it from archives or the bus).

Every scalar's step is the run's env-step count (the learner's ``learner/env_steps``, all actors; a run without
it, an offline ``lanebus learn``, counts ``learner/updates``): the learner's messages at their own count, every
other process's at the learner's last count before it (0 before the first); its wall time is the message's own
``wall_time``. Tags:

- the learner's names as they are: they already follow the field's convention (``charts/mean_return``,
  ``charts/crash_rate``, ``losses/td_loss``, ``losses/policy_loss``, ``policy/lag_mean``, ``learner/env_steps``...),
- the actors' per-episode ``charts/episodic_return``, ``charts/episodic_length`` and ``charts/crashed`` as they
  are, every actor's episodes on the same tag (as SB3 and CleanRL log every env's),
- ``charts/SPS``: env steps per second, from the learner's counts over the last 10 s of wall time (since its
  first message, in its first 10 s),
- every other name of every other process under ``<role><id>/``: ``actor0/actor/epsilon``,
  ``actor1/policy/version``, ``recorder0/recorder/bytes``. Several actors publish the same names and every
  role some of the learner's (``bus/dropped``, ``policy/version``), so a tag names its process, and it is the
  same live and from the archive, whichever other processes the run had.

Non-finite values (not measured yet) are left out. :func:`write_extras` adds, at the run's last step, the
evaluation of a run folder's ``summary.json`` (``eval/mean_return``: the trained policy, ``<algo> (greedy)``;
``eval/mean_return/<policy>`` for every evaluated policy; the table as markdown text, ``eval/table``) and the
run's config as a markdown table (``hyperparameters``, as CleanRL writes its arguments).

    writer = RunWriter(Path("runs/tb/demo"))
    writer.metrics("learner", 0, {"learner/env_steps": 500.0, "losses/td_loss": 0.1}, wall_time=time.time())
    writer.close()
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace

from lanebus.common.config.options import ConfigError

__all__ = ["EPISODE_NAMES", "EVAL_RETURN", "EVAL_TABLE", "HYPERPARAMETERS", "INSTALL", "SPS", "RunWriter",
           "TensorboardMissing", "eval_markdown", "old_events", "tag_of", "tensorboard_modules", "write_extras"]

INSTALL = "pip install 'lanebus[tensorboard]'"
EPISODE_NAMES = ("charts/episodic_return", "charts/episodic_length", "charts/crashed")
SPS, SPS_WINDOW_S = "charts/SPS", 10.0
EVAL_RETURN, EVAL_TABLE, HYPERPARAMETERS = "eval/mean_return", "eval/table", "hyperparameters"


class TensorboardMissing(ValueError):
    """The tensorboard package is not installed (an error of use: exit code 2, the install line)."""


def tensorboard_modules() -> SimpleNamespace:
    """TensorBoard's event writer and protos; TensorboardMissing without the package."""
    try:
        from tensorboard.compat.proto import event_pb2, summary_pb2
        from tensorboard.plugins.text.summary_v2 import text_pb
        from tensorboard.summary.writer.event_file_writer import EventFileWriter
    except ImportError:
        raise TensorboardMissing(f"the tensorboard package is not installed: {INSTALL}") from None
    return SimpleNamespace(Event=event_pb2.Event, Summary=summary_pb2.Summary, text_pb=text_pb,
                           EventFileWriter=EventFileWriter)


def tag_of(role: str, ident: int, name: str) -> str:
    """The tag of metric ``name`` from process ``role``/``ident`` (the module docstring's rules)."""
    if role == "learner" or (role == "actor" and name in EPISODE_NAMES):
        return name
    return f"{role}{ident}/{name}"


def old_events(folder: Path, overwrite: bool) -> list[Path]:
    """The event files ``folder`` already holds; ConfigError if there are some and not ``overwrite``."""
    old = sorted(Path(folder).glob("events.out.tfevents.*"))
    if old and not overwrite:
        raise ConfigError(f"{folder} already holds TensorBoard event files (an earlier export; TensorBoard would "
                          f"show both): pass --overwrite to replace them, or another --logdir")
    return old


class RunWriter:
    """One run's event file in ``folder``, with the run's step clock and its env steps/s window. Write the
    run's Metrics messages in time order (:meth:`metrics`)."""

    def __init__(self, folder: Path, overwrite: bool = False):
        self.tb = tensorboard_modules()
        self.folder = Path(folder)
        for path in old_events(self.folder, overwrite):
            path.unlink()
        self.events = self.tb.EventFileWriter(str(self.folder), max_queue_size=1000, flush_secs=10)
        self.step, self.wall_time, self.points, self.steps = 0, 0.0, 0, (None, None)
        self.tags: set[str] = set()
        self._window: deque[tuple[float, float]] = deque()

    def metrics(self, role: str, ident: int, values: Mapping[str, float], wall_time: float) -> None:
        """One Metrics message: its step clock moves if it is the learner's, its finite values written."""
        if role == "learner":
            clock = values.get("learner/env_steps", values.get("learner/updates"))
            if clock is not None and math.isfinite(clock):
                self.step = int(clock)
        pairs = [(tag_of(role, ident, k), float(v)) for k, v in values.items() if math.isfinite(v)]
        steps = values.get("learner/env_steps")
        if role == "learner" and steps is not None and math.isfinite(steps):
            sps = self._sps(wall_time, float(steps))
            if sps is not None:
                pairs.append((SPS, sps))
        self.scalars(pairs, wall_time)

    def _sps(self, t: float, steps: float) -> float | None:
        """Env steps/s over the last SPS_WINDOW_S of wall time, or since the first count before that (None for
        the first, and after a count that went back)."""
        self._window.append((t, steps))
        while len(self._window) > 1 and t - self._window[1][0] >= SPS_WINDOW_S:
            self._window.popleft()
        t0, s0 = self._window[0]
        return (steps - s0) / (t - t0) if t > t0 and steps >= s0 else None

    def scalars(self, pairs: Sequence[tuple[str, float]], wall_time: float) -> None:
        """``(tag, value)`` pairs as one event at the current step."""
        if not pairs:
            return
        values = [self.tb.Summary.Value(tag=tag, simple_value=value) for tag, value in pairs]
        self._add(self.tb.Summary(value=values), wall_time)
        self.points += len(pairs)
        self.tags.update(tag for tag, _ in pairs)
        first, _ = self.steps
        self.steps = (self.step if first is None else first, self.step)

    def text(self, tag: str, markdown: str, wall_time: float) -> None:
        """A text summary (TensorBoard's Text tab renders it as markdown) at the current step."""
        self._add(self.tb.text_pb(tag, markdown), wall_time)
        self.tags.add(tag)

    def _add(self, summary, wall_time: float) -> None:
        self.wall_time = max(self.wall_time, wall_time)
        self.events.add_event(self.tb.Event(wall_time=wall_time, step=self.step, summary=summary))

    def flush(self) -> None:
        self.events.flush()

    def close(self) -> None:
        self.events.close()

    def describe(self) -> str:
        first, last = self.steps
        span = f", steps {first:,} to {last:,}" if first is not None else ""
        texts = [t for t in (EVAL_TABLE, HYPERPARAMETERS) if t in self.tags]
        return (f"{self.folder}: {self.points:,} scalars of {len(self.tags) - len(texts)} tags{span}"
                + (f"; text: {', '.join(texts)}" if texts else ""))



def _cell(value) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    return text.replace("|", "\\|").replace("\n", " ")


def _number(value, digits: int = 2) -> str:
    return f"{value:.{digits}f}" if isinstance(value, (int, float)) and math.isfinite(value) else "-"


def eval_markdown(rows: list[dict]) -> str:
    """The evaluation table of summary.json as a markdown table."""
    columns = [("mean return", "mean_return", 2), ("± std", "std_return", 2), ("± s.e.", "stderr_return", 2),
               ("crash rate", "crash_rate", 2), ("speed m/s", "mean_speed", 2), ("lane chg", "lane_changes", 1),
               ("length", "mean_length", 1)]
    episodes = rows[0].get("episodes") if rows else None
    lines = [f"evaluation over {episodes} fixed seeds" if episodes else "evaluation", "",
             "| policy | " + " | ".join(c[0] for c in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for r in rows:
        lines.append(f"| {_cell(str(r['policy']))} | " + " | ".join(_number(r.get(k), d) for _, k, d in columns) + " |")
    return "\n".join(lines)


def _flat(config: Mapping, prefix: str = "") -> Iterable[tuple[str, object]]:
    for k, v in sorted(config.items()):
        if isinstance(v, Mapping):
            yield from _flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v



def write_extras(writer: RunWriter, rows: list[dict], config: Mapping) -> None:
    """The evaluation ``rows`` (summary.json's ``eval``) and the run's ``config``, at the run's last step."""
    if rows:
        trained = next((r for r in rows if str(r["policy"]).endswith("(greedy)")), None)
        pairs = [(f"{EVAL_RETURN}/{r['policy']}", float(r["mean_return"])) for r in rows]
        writer.scalars(([(EVAL_RETURN, float(trained["mean_return"]))] if trained else []) + pairs, writer.wall_time)
        writer.text(EVAL_TABLE, eval_markdown(rows), writer.wall_time)
    if config:
        table = "\n".join(f"| {_cell(k)} | {_cell(v)} |" for k, v in _flat(config))
        writer.text(HYPERPARAMETERS, "| param | value |\n|---|---|\n" + table, writer.wall_time)
