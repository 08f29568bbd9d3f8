"""actors/evaluation/intervals.py: known answers for the bootstrap of a mean over runs, the IQM and its stratified
bootstrap; intervals that narrow as runs are added; the same scores give the same interval."""

import doctest

import numpy as np
import pytest

from lanebus.actors.evaluation import intervals
from lanebus.actors.evaluation.intervals import Interval, bootstrap_mean, iqm, stratified_bootstrap


def test_the_module_examples_hold():
    assert doctest.testmod(intervals).failed == 0


def test_identical_values_give_that_value_with_no_width():
    assert bootstrap_mean([4.25] * 5) == Interval(4.25, 4.25, 4.25)
    assert bootstrap_mean([-1.5]) == Interval(-1.5, -1.5, -1.5)
    rows = [[1.0, 3.0, 8.0, 2.0, 5.0]] * 4  # four runs that scored alike on every evaluation seed
    assert stratified_bootstrap(rows) == Interval(iqm(rows), iqm(rows), iqm(rows))


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(np.arange(1, 9)) == 4.5  # 3, 4, 5, 6
    assert iqm(np.arange(10)) == 4.5  # floor(10 / 4) = 2 cut each way: 2..7
    assert iqm([[100.0, 0.0, 1.0, 2.0], [3.0, 4.0, -50.0, 5.0]]) == 2.5  # flattened: 1, 2, 3, 4 remain
    assert iqm([7.0, 1.0, 4.0]) == 4.0  # under 4 scores: nothing cut
    with pytest.raises(ValueError):
        iqm([])


def test_the_interval_holds_the_estimate_within_the_values_range():
    values = [10.0, 12.0, 9.0, 15.0, 11.0]
    ci = bootstrap_mean(values)
    assert ci.estimate == pytest.approx(np.mean(values))
    assert min(values) <= ci.low < ci.estimate < ci.high <= max(values)
    scores = np.random.default_rng(3).normal(size=(5, 20))
    sci = stratified_bootstrap(scores)
    assert sci.estimate == iqm(scores) and sci.low < sci.estimate < sci.high


def test_the_interval_narrows_as_runs_are_added():
    rng = np.random.default_rng(7)
    means = rng.normal(50.0, 10.0, size=40)
    widths = [bootstrap_mean(means[:n]).width for n in (4, 10, 40)]
    assert widths[0] > widths[1] > widths[2] > 0
    scores = rng.normal(50.0, 10.0, size=(40, 10)) + rng.normal(0.0, 10.0, size=(40, 1))  # a per-run offset
    widths = [stratified_bootstrap(scores[:n]).width for n in (4, 10, 40)]
    assert widths[0] > widths[1] > widths[2] > 0


def test_the_bootstrap_is_reproducible():
    values = np.random.default_rng(11).normal(size=8)
    assert bootstrap_mean(values) == bootstrap_mean(values)
    assert bootstrap_mean(values, seed=1) != bootstrap_mean(values, seed=2)
    scores = np.random.default_rng(12).normal(size=(4, 6))
    assert stratified_bootstrap(scores) == stratified_bootstrap(scores)
    wider = bootstrap_mean(values, confidence=0.99)
    assert wider.low <= bootstrap_mean(values).low and wider.high >= bootstrap_mean(values).high


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        bootstrap_mean([])
    with pytest.raises(ValueError):
        bootstrap_mean([1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError):
        stratified_bootstrap([1.0, 2.0])  # not runs x strata
