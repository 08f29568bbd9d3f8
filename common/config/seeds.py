"""The three seed sets: training resets, a development set, and a test set that reports and decides nothing.

- **test** (``TEST_SEED + k``): the evaluation every run ends with and ``lanebus eval`` plays by default; the
  shipped references are played on it. Nothing is chosen on it: no checkpoint, no default, no recipe.
- **development** (``DEV_SEED + k``): checkpoint selection's episodes (played greedily and never trained on)
  and every measurement a default is chosen by (``bench/planner_room.py``; a recipe compared with
  ``--eval.seed 20000``).
- **training**: every reset a training or collecting actor seeds itself, each candidate episode of a search
  generation, all at or above ``TRAIN_SEED_FLOOR`` (:func:`train_seed` maps any integer there), so no
  training episode is one of the other two sets' by construction.

    >>> seed_set(10_000, 100), seed_set(20_000, 5), seed_set(5, 3)
    ('test', 'development', 'other')
    >>> train_seed(0) >= TRAIN_SEED_FLOOR and train_seed(2**40) < 2**31
    True
"""

from __future__ import annotations

__all__ = ["TEST_SEED", "DEV_SEED", "SET_SPAN", "TRAIN_SEED_FLOOR", "train_seed", "actor_seed", "seed_set",
           "describe_seeds"]

TEST_SEED = 10_000
DEV_SEED = 20_000
SET_SPAN = 10_000  # each evaluation set is [first, first + SET_SPAN)
TRAIN_SEED_FLOOR = 1_000_000
_SEED_LIMIT = 2**31  # gymnasium's seeds are below this


def train_seed(value: int) -> int:
    """Any integer mapped into the training seeds, [TRAIN_SEED_FLOOR, 2**31)."""
    return TRAIN_SEED_FLOOR + int(value) % (_SEED_LIMIT - TRAIN_SEED_FLOOR)


def actor_seed(run_seed: int, actor_id: int) -> int:
    """The seed of actor ``actor_id``'s env and policy RNG in a run seeded ``run_seed`` (then its env's RNG)."""
    return train_seed(int(run_seed) + 1000 * (int(actor_id) + 1))


def seed_set(first: int, episodes: int) -> str:
    """Which set seeds ``first .. first + episodes - 1`` lie in: 'test', 'development', 'training' or 'other'."""
    last = first + episodes - 1
    for name, start in (("test", TEST_SEED), ("development", DEV_SEED)):
        if start <= first and last < start + SET_SPAN:
            return name
    return "training" if first >= TRAIN_SEED_FLOOR else "other"


def describe_seeds(first: int, episodes: int) -> str:
    """'seeds 10000..10099, the test set' (or 'the development set', or 'not an evaluation set')."""
    which = seed_set(first, episodes)
    span = f"seed {first}" if episodes == 1 else f"seeds {first}..{first + episodes - 1}"
    return f"{span}, " + (f"the {which} set" if which in ("test", "development") else
                          "training seeds (not an evaluation set)" if which == "training" else
                          "outside the test and development sets")
