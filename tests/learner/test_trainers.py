"""Every algorithm --algo offers has its update logic in the learner's table, and nothing else is there."""

from lanebus.common.config.algorithms import ALGORITHMS
from lanebus.learner.trainers import SEARCH_RULES, TRAINERS, search_rule_class, trainer_class


def test_every_algorithm_has_exactly_one_trainer_or_search_rule():
    rollout = {name for name, alg in ALGORITHMS.items() if not alg.search}
    search = {name for name, alg in ALGORITHMS.items() if alg.search}
    assert set(TRAINERS) == rollout and set(SEARCH_RULES) == search
    assert all(hasattr(trainer_class(name), "from_run") for name in rollout)
    assert all(callable(search_rule_class(name)) for name in search)
