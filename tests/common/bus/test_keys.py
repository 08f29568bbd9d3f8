import pytest

from lanebus.common.bus import keys


def test_keys_live_under_the_run_and_name_their_type():
    assert keys.rollout("r1", 3) == "lanebus/r1/rollout/3"
    assert keys.message_type(keys.rollout("r1", 3)) == "Rollout"
    assert keys.message_type(keys.weights("r1")) == "Weights"
    assert keys.message_type(keys.metrics("r1", "learner", 0)) == "Metrics"
    assert keys.message_type(keys.credit("r1")) == "Credit"
    assert keys.message_type(keys.control("r1")) == "Control"
    assert keys.message_type(keys.generation("r1")) == "Generation"
    assert keys.message_type(keys.fitness("r1", 2)) == "Fitness"
    assert keys.alive_role(keys.alive("r1", "actor", 4)) == ("actor", 4)


def test_bad_run_names_and_foreign_keys_are_refused_clearly():
    with pytest.raises(ValueError, match="run name 'a/b'"):
        keys.rollout("a/b", 0)
    with pytest.raises(ValueError, match="not a lanebus data key"):
        keys.message_type("lanebus/r1/unknown/0")
    with pytest.raises(ValueError, match="not a lanebus liveliness key"):
        keys.alive_role("lanebus/r1/rollout/0")
