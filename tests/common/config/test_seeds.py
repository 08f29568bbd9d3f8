"""The three seed sets are disjoint by construction: no training reset, no search episode and no selection
episode is a test episode, and the test set is what an evaluation plays unless told otherwise."""

import doctest

from lanebus.common import perturbation
from lanebus.common.config import RunConfig, seeds
from lanebus.common.config.seeds import (
    DEV_SEED,
    SET_SPAN,
    TEST_SEED,
    TRAIN_SEED_FLOOR,
    actor_seed,
    describe_seeds,
    seed_set,
)
from lanebus.learner.selection import SELECTION_SEED


def _in_an_evaluation_set(seed: int) -> bool:
    return TEST_SEED <= seed < TEST_SEED + SET_SPAN or DEV_SEED <= seed < DEV_SEED + SET_SPAN


def test_every_training_seed_lies_apart_from_the_test_and_development_sets():
    # actor 9 of a run seeded 0 once reset its first episode with seed 10000, the first test seed
    firsts = [actor_seed(run_seed, actor) for run_seed in (0, 1, 5, 9999, 2**31 - 1) for actor in range(64)]
    generations = [s for g in range(20) for s in perturbation.env_seeds(3, g, 8)]
    for seed in firsts + generations:
        assert TRAIN_SEED_FLOOR <= seed < 2**31 and not _in_an_evaluation_set(seed), seed
    assert len(set(firsts)) == len(firsts)  # distinct actors, distinct streams


def test_evaluation_plays_the_test_set_and_selection_the_development_set():
    cfg = RunConfig()
    assert cfg.eval.seed == TEST_SEED and seed_set(cfg.eval.seed, cfg.eval.episodes) == "test"
    assert SELECTION_SEED == DEV_SEED and seed_set(SELECTION_SEED, cfg.eval.select_episodes) == "development"
    assert describe_seeds(TEST_SEED, 100) == "seeds 10000..10099, the test set"
    assert describe_seeds(DEV_SEED + 3, 1) == "seed 20003, the development set"
    assert describe_seeds(TEST_SEED + SET_SPAN - 1, 2) == "seeds 19999..20000, outside the test and development sets"
    assert doctest.testmod(seeds).failed == 0
