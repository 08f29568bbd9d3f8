"""Intervals over training seeds: a percentile bootstrap of a mean over runs, the interquartile mean, and its
stratified bootstrap (Agarwal et al. 2021, "Deep Reinforcement Learning at the Edge of the Statistical
Precipice").

A run's evaluation gives one score per evaluation seed; a group of runs that differ only in their training
seed gives a ``runs x episodes`` array of scores. What varies between such runs is the training seed, so the
intervals here resample runs, never a run's own episodes (the evaluation seeds are fixed and shared, as the
tasks of the paper are): the percentile bootstrap of the mean of the runs' mean returns, and the interquartile
mean (IQM) of every run x episode score with a stratified bootstrap that resamples the runs independently within
each evaluation seed. Numpy only; every bootstrap starts from a fixed seed, so the same scores give the same
interval.

    >>> bootstrap_mean([3.0, 3.0, 3.0])
    Interval(estimate=3.0, low=3.0, high=3.0)
    >>> iqm([1, 2, 3, 4, 5, 6, 7, 8])  # the middle half: 3, 4, 5, 6
    4.5
    >>> stratified_bootstrap([[1.0, 2.0, 3.0, 4.0]])  # one run: nothing to resample
    Interval(estimate=2.5, low=2.5, high=2.5)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 2000  # as rliable's default; the intervals' ends move by well under their width between seeds
SEED = 0


class Interval(NamedTuple):
    """A point estimate and the ends of its confidence interval."""

    estimate: float
    low: float
    high: float

    def contains(self, x: float) -> bool:
        """Whether ``x`` lies in [low, high].

        >>> Interval(1.0, 0.5, 2.0).contains(2.0)
        True
        """
        return self.low <= x <= self.high

    @property
    def width(self) -> float:
        """high - low.

        >>> Interval(1.0, 0.5, 2.0).width
        1.5
        """
        return self.high - self.low


def _ends(stats: np.ndarray, confidence: float) -> tuple[float, float]:
    """The percentile interval's ends of bootstrap statistics."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return float(low), float(high)


def bootstrap_mean(values, confidence: float = CONFIDENCE, resamples: int = RESAMPLES,
                   seed: int = SEED) -> Interval:
    """The mean of ``values`` (one per run, e.g. each run's mean return) and its percentile-bootstrap interval:
    the runs resampled with replacement ``resamples`` times, the interval between the ``(1 - confidence) / 2``
    and ``(1 + confidence) / 2`` quantiles of the resampled means.

    Identical values give that value with no width; one value gives itself:

    >>> bootstrap_mean([2.0, 2.0, 2.0, 2.0])
    Interval(estimate=2.0, low=2.0, high=2.0)
    >>> bootstrap_mean([7.5])
    Interval(estimate=7.5, low=7.5, high=7.5)

    Otherwise the interval lies within the values' range and holds their mean:

    >>> ci = bootstrap_mean([1.0, 2.0, 3.0, 4.0, 5.0])
    >>> ci.estimate, 1.0 <= ci.low < 3.0 < ci.high <= 5.0
    (3.0, True)
    """
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0:
        raise ValueError("bootstrap_mean: no values")
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(resamples, v.size))].mean(axis=1)
    return Interval(float(v.mean()), *_ends(means, confidence))


def iqm(scores) -> float:
    """The interquartile mean: the mean of the middle half of all ``scores`` (flattened), after the lowest and
    the highest quarter are cut (``floor(n / 4)`` scores each way, as ``scipy.stats.trim_mean(scores, 0.25,
    axis=None)``, which the paper's rliable uses). With fewer than 4 scores nothing is cut.

    >>> iqm([[10.0, 1.0], [2.0, 3.0]])  # 1 and 10 cut
    2.5
    >>> iqm([0.0, 1.0, 1.0, 100.0, 1.0, 1.0, 2.0, 0.0])  # the outlier does not move it
    1.0
    >>> iqm([4.0, 8.0])
    6.0
    """
    s = np.sort(np.asarray(scores, dtype=float).ravel())
    if s.size == 0:
        raise ValueError("iqm: no scores")
    cut = s.size // 4
    return float(s[cut:s.size - cut].mean())


def stratified_bootstrap(scores, statistic: Callable[[np.ndarray], float] = iqm, confidence: float = CONFIDENCE,
                         resamples: int = RESAMPLES, seed: int = SEED) -> Interval:
    """``statistic`` (the IQM by default) of a ``runs x strata`` array of scores and its stratified
    percentile-bootstrap interval: in every resample each stratum's column (an evaluation seed, which every run
    plays) gets ``runs`` runs drawn with replacement, independently of the other columns, as the paper resamples
    runs within each task.

    >>> scores = [[1.0, 5.0, 9.0, 2.0], [1.0, 5.0, 9.0, 2.0]]  # two identical runs
    >>> stratified_bootstrap(scores)
    Interval(estimate=3.5, low=3.5, high=3.5)
    >>> ci = stratified_bootstrap([[1.0, 2.0, 3.0, 4.0], [3.0, 4.0, 5.0, 6.0], [5.0, 6.0, 7.0, 8.0]])
    >>> ci.estimate, ci.low < ci.estimate < ci.high
    (4.5, True)
    """
    s = np.asarray(scores, dtype=float)
    if s.ndim != 2 or s.size == 0:
        raise ValueError(f"stratified_bootstrap: scores must be a non-empty runs x strata array, got shape {s.shape}")
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    runs, strata = s.shape
    rng = np.random.default_rng(seed)
    columns = np.arange(strata)
    stats = np.array([statistic(s[rng.integers(0, runs, size=(runs, strata)), columns])
                      for _ in range(resamples)])
    return Interval(float(statistic(s)), *_ends(stats, confidence))
