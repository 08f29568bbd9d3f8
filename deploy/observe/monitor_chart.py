"""The dashboard's text plot: episode return against env steps, drawn in eighth blocks (no escape codes).

    plot_curve([(0, 1.0), (500, 3.5), (1000, 7.0)], width=40, height=4)   # a rich Text
"""

from __future__ import annotations

from rich.console import Group
from rich.text import Text

from lanebus.deploy.observe.monitor import RunView

__all__ = ["plot_curve", "chart"]

_BLOCKS = " ▁▂▃▄▅▆▇█"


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


def chart(run: RunView, width: int) -> Group:
    """The chart panel: a title and :func:`plot_curve` of the run's return curve, fit to ``width``."""
    title = Text(f"episode return against env steps ({len(run.curve)} episodes, the mean of each column)",
                 style="bold")
    return Group(title, plot_curve(run.curve, width=max(min(width - 12, 100), 20), height=6))
