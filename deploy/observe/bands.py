"""``lanebus plot --band``: runs that differ only in their training seed, drawn as one mean line and its band.

Runs whose configs (the ``config`` metadata of the archive, else the run folder's config.json) are equal once
the keys in ``IGNORED`` are left out are one group: ``seed`` is what varies between them, and ``run``, ``out``,
``bus`` and ``record`` name, place, wire and archive a run without changing what it learns. A run without a
config is a group of its own. A group of several runs is drawn as the mean of their curves on a common grid
(each run's curve interpolated linearly onto ``GRID_POINTS`` x values spread over the range every run of the
group covers) with a shaded band: the 95% percentile-bootstrap interval of that mean, resampling runs with
replacement (``RESAMPLES`` resamples, a fixed RNG seed, so a figure is the same every time it is drawn).

    groups = group_runs(runs)                 # [[run, run, run], [run]]
    grid, mean, low, high = mean_band([(xs, ys), (xs, ys), (xs, ys)])
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

__all__ = ["BAND_NOTE", "GRID_POINTS", "IGNORED", "RESAMPLES", "bootstrap_mean_interval", "common_grid",
           "draw_group", "group_labels", "group_runs", "interpolate", "mean_band"]

IGNORED = ("run", "seed", "out", "bus", "record")  # top-level config keys that do not make a run different
GRID_POINTS = 200
RESAMPLES = 2000
LEVEL = 0.95
BOOTSTRAP_SEED = 0
BAND_NOTE = "mean, 95% bootstrap CI"

Curve = tuple[Sequence[float], Sequence[float]]  # (x values, y values) of one run on one panel


def _key(run) -> str:
    config = getattr(run, "config", None) or {}
    if not config:
        return f"source:{run.source}"  # nothing to compare: a group of its own
    return json.dumps({k: v for k, v in config.items() if k not in IGNORED}, sort_keys=True, default=str)


def group_runs(runs: Sequence) -> list[list]:
    """The runs (each with ``.config``, ``.source``) in groups of equal config less ``IGNORED``, in the order
    their first runs come."""
    groups: dict[str, list] = {}
    for run in runs:
        groups.setdefault(_key(run), []).append(run)
    return list(groups.values())


def _flat(config: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in config.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif not prefix and k in IGNORED:
            continue
        else:
            out[f"{prefix}{k}"] = v
    return out


def _name(group: list) -> str:
    """The members' run name, or the prefix all their names share (``seeds-0``, ``seeds-1``: ``seeds``)."""
    names = [r.name for r in group]
    if len(set(names)) == 1:
        return names[0]
    prefix = names[0]
    for n in names[1:]:
        while not n.startswith(prefix):
            prefix = prefix[:-1]
    return prefix.rstrip("-_. ")


def _difference(group: list, groups: list[list]) -> str:
    """The config values of ``group`` where the groups' configs differ (``dqn.gamma=0.9, env.observation=lanes``)."""
    flats = [_flat(g[0].config or {}) for g in groups]
    mine = _flat(group[0].config or {})
    keys = sorted(k for k in set().union(*flats) if len({json.dumps(f.get(k), default=str) for f in flats}) > 1)
    return ", ".join(f"{k}={mine.get(k, '-')}" for k in keys[:3]) + (", ..." if len(keys) > 3 else "")


def group_labels(groups: list[list]) -> list[str]:
    """A legend label per group: its run name (or the config values that tell it from the other groups, where
    names do not), and for a group of several runs how many and what the band is."""
    names = [_name(g) for g in groups]
    labels = []
    for group, name in zip(groups, names):
        if not name or names.count(name) > 1:
            name = _difference(group, groups) or group[0].name
        labels.append(name if len(group) == 1 else f"{name} ({len(group)} runs, {BAND_NOTE})")
    return labels


def _sorted_unique(xs: Sequence[float], ys: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The points by x, the last value kept where x repeats (env steps that did not move between messages)."""
    x, y = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    order = np.argsort(x, kind="stable")[::-1]  # last of equal x first
    x, y = x[order], y[order]
    x, first = np.unique(x, return_index=True)
    return x, y[first]


def common_grid(curves: Sequence[Curve], points: int = GRID_POINTS) -> np.ndarray | None:
    """``points`` x values over the range every curve covers; None when they share no range."""
    low = max(min(xs) for xs, _ in curves)
    high = min(max(xs) for xs, _ in curves)
    if not high > low:
        return None
    return np.linspace(low, high, points)


def interpolate(curves: Sequence[Curve], grid: np.ndarray) -> np.ndarray:
    """Each curve's y at the grid's x values (linear between its points): shape (runs, grid points)."""
    return np.stack([np.interp(grid, *_sorted_unique(xs, ys)) for xs, ys in curves])


def bootstrap_mean_interval(values: np.ndarray, level: float = LEVEL, resamples: int = RESAMPLES,
                            seed: int = BOOTSTRAP_SEED) -> tuple[np.ndarray, np.ndarray]:
    """The percentile-bootstrap interval of the mean over the rows of ``values`` (runs x grid points), each
    resample drawing as many runs as there are, with replacement: (low, high) per grid point."""
    n = values.shape[0]
    counts = np.random.default_rng(seed).multinomial(n, np.full(n, 1.0 / n), size=resamples)
    means = counts @ values / n  # (resamples, grid points)
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(means, [tail, 100 - tail], axis=0)
    return low, high


def mean_band(curves: Sequence[Curve], points: int = GRID_POINTS):
    """(grid, mean, low, high) of the curves (see the module docstring); None when they share no x range."""
    grid = common_grid(curves, points)
    if grid is None:
        return None
    values = interpolate(curves, grid)
    low, high = bootstrap_mean_interval(values)
    return grid, values.mean(axis=0), low, high


def draw_group(ax, curves: Sequence[Curve], label: str, color: str) -> bool:
    """One group on ``ax``: a single curve as a line; several as their mean and its band (where they share no
    x range, each as a thin line); returns whether anything was drawn."""
    curves = [(xs, ys) for xs, ys in curves if len(xs)]
    band = mean_band(curves) if len(curves) > 1 else None
    if band is not None:
        grid, mean, low, high = band
        ax.fill_between(grid, low, high, color=color, alpha=0.25, linewidth=0, label=f"_band {label}")
        ax.plot(grid, mean, label=label, color=color, linewidth=1.6)
        return True
    for k, (xs, ys) in enumerate(curves):
        ax.plot(xs, ys, label=label if k == 0 else f"_{label}", color=color,
                linewidth=1.4 if len(curves) == 1 else 0.9)
    return bool(curves)
