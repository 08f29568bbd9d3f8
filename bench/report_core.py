"""bench/report.py's shared pieces: the repository root, the sizes, the fixed "not measured" and "failed" words,
the row, stage and result records every other report_*.py module passes around, and how a figure's duration and
a goal's yes/no are written."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIZES = ("full", "quick", "tiny")  # tiny: only for tests/bench/test_report.py (seconds-long runs, figures meaningless)
SB3_MISSING = "not measured: stable-baselines3 not installed (`pip install -e '.[bench]'`)"
NO_SUITE = "not measured in this report (run with --suite)"
FAILED = "failed"


@dataclass
class Row:
    what: str
    figure: str
    goal: str
    met: str  # "yes", "no", "—" (no goal), "failed", "not measured"
    command: str


@dataclass
class Result:
    """What one stage's command did."""

    rc: int | None  # None: it ran past its timeout
    seconds: float
    stdout: str
    stderr: str
    log: Path


class StageError(Exception):
    """A stage that cannot give its figures (a failed command, output without the figure); the message says why."""


@dataclass
class Stage:
    key: str
    section: str  # "learning", "pictures", "speed", "suite"
    title: str  # for progress lines
    shown: str  # the command that measures it alone, as typed
    expected: list[tuple[str, str]]  # (what, goal) of its rows: what a failed or skipped stage's rows say
    argv: Callable[[dict], list[str]]  # the command to run, built when its turn comes (it may need an earlier stage's run)
    parse: Callable[[Result, dict], list[Row]]
    timeout: float = 3600.0
    netns: bool = True
    skip: str = ""  # non-empty: not measured, and why
    rows: list[Row] = field(default_factory=list)
    result: Result | None = None
    error: str = ""


def duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def yes(ok: bool) -> str:
    return "yes" if ok else "no"
