"""The update rules of gradient-free policy search: ES (Salimans et al. 2017) and hill-climbing.

A generation's scores become a coefficient vector c and a decay:
theta_{g+1} = (1 - decay) * theta_g + sum_k c_k eps_k (common/perturbation.py rebuilds it
from seeds). The rules are pure functions of the scores:

    >>> centered_ranks(np.array([3.0, 1.0, 2.0]))
    array([ 0.5, -0.5,  0. ])
    >>> es_coefficients(np.array([1.0]), np.array([0.0]), lr=0.1, sigma=0.5)
    array([0.2])
    >>> hillclimb_coefficients(np.array([1.0, 5.0]), None, center=2.0, sigma=0.1)
    (array([0. , 0.1]), True)

and :class:`HillClimb` / :class:`EvolutionStrategy` are what the registry
(common/config/algorithms.py) names for :class:`lanebus.learner.search.role.SearchLearner`.
"""

from __future__ import annotations

import math

import numpy as np

from lanebus.common.config import SearchConfig

__all__ = ["centered_ranks", "es_coefficients", "hillclimb_coefficients", "SearchRule", "HillClimb",
           "EvolutionStrategy"]


def centered_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks of ``x`` scaled to [-0.5, 0.5]; tied values share their mean rank (equal scores, equal weight)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    if x.size < 2:
        return np.zeros_like(x)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(x.size)
    ranks[order] = np.arange(x.size, dtype=np.float64)
    for value in np.unique(x):  # ties: the mean of the ranks they span
        tied = x == value
        ranks[tied] = ranks[tied].mean()
    return ranks / (x.size - 1) - 0.5


def es_coefficients(f_plus: np.ndarray, f_minus: np.ndarray | None, lr: float, sigma: float) -> np.ndarray:
    """ES step alpha/(n*sigma) * w_k along eps_k, from centered ranks of all scores together.

    Antithetic (``f_minus`` given): w_k = rank(F+_k) - rank(F-_k); else w_k = rank(F_k).
    NaN marks a score that never arrived: that k gets 0 and n counts the complete ones.
    """
    f_plus = np.asarray(f_plus, dtype=np.float64)
    ok = ~np.isnan(f_plus)
    if f_minus is not None:
        f_minus = np.asarray(f_minus, dtype=np.float64)
        ok &= ~np.isnan(f_minus)
    coefficients = np.zeros(f_plus.size)
    n = int(ok.sum())
    if n == 0:
        return coefficients
    if f_minus is None:
        w = centered_ranks(f_plus[ok])
    else:
        r = centered_ranks(np.concatenate([f_plus[ok], f_minus[ok]]))
        w = r[:n] - r[n:]
    coefficients[ok] = lr / (n * sigma) * w
    return coefficients


def hillclimb_coefficients(f_plus: np.ndarray, f_minus: np.ndarray | None, center: float,
                           sigma: float) -> tuple[np.ndarray, bool]:
    """Keep the best candidate iff it beats the incumbent: one entry +-sigma at the winner, else all 0.

    Ties go to the incumbent (a move must earn its place), and among candidates to the lowest k, + before -.
    Returns (coefficients, accepted); a missing (NaN) incumbent score means no move.
    """
    f_plus = np.asarray(f_plus, dtype=np.float64)
    coefficients = np.zeros(f_plus.size)
    scores = [(f, k, 1) for k, f in enumerate(f_plus)]
    if f_minus is not None:
        scores += [(f, k, -1) for k, f in enumerate(np.asarray(f_minus, dtype=np.float64))]
    scores = [s for s in scores if not math.isnan(s[0])]
    if not scores or math.isnan(center):
        return coefficients, False
    best, k, sign = max(scores, key=lambda s: (s[0], -s[1], s[2]))
    if best <= center:
        return coefficients, False
    coefficients[k] = sign * sigma
    return coefficients, True


class SearchRule:
    """How one generation's scores move theta (whether the incumbent is scored too is the registry's
    ``scores_center``)."""

    def __init__(self, cfg: SearchConfig):
        self.cfg = cfg

    def step(self, f_plus: np.ndarray, f_minus: np.ndarray | None, center: float) -> tuple[np.ndarray, float]:
        """(coefficients, decay) of the move out of this generation."""
        raise NotImplementedError

    def metrics(self) -> dict[str, float]:
        return {}


class HillClimb(SearchRule):
    def __init__(self, cfg: SearchConfig):
        super().__init__(cfg)
        self.accepted = 0
        self.center = math.nan

    def step(self, f_plus, f_minus, center):
        coefficients, accepted = hillclimb_coefficients(f_plus, f_minus, center, self.cfg.sigma)
        self.accepted += int(accepted)
        self.center = center
        return coefficients, 0.0

    def metrics(self):
        return {"search/accepted": float(self.accepted), "search/center_return": self.center}


class EvolutionStrategy(SearchRule):
    def step(self, f_plus, f_minus, center):
        return es_coefficients(f_plus, f_minus, self.cfg.lr, self.cfg.sigma), self.cfg.lr * self.cfg.weight_decay
