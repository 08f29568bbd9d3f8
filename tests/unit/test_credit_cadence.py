"""How often the learner's credit goes out (learner.main.credit_due): fast while an actor may be near its
share, lazily while every actor has room, and always every CREDIT_REPEAT_S."""

import pytest

from learner.main import CREDIT_EVERY_S, CREDIT_LAZY_ROOM, CREDIT_LAZY_S, CREDIT_REPEAT_S, credit_due


@pytest.mark.parametrize("actors", [1, 2, 8])
def test_a_changed_credit_waits_for_the_lazy_period_only_while_every_actor_has_room(actors):
    roomy = (1000 + CREDIT_LAZY_ROOM * actors, 1000)  # each actor's share: exactly the lazy room
    tight = (1000 + CREDIT_LAZY_ROOM * actors - 1, 1000)  # one step less: someone may be near its share
    for sent in (roomy, tight):
        changed = (sent[0] + 8, sent[1] + 8)
        assert not credit_due(sent, changed, CREDIT_EVERY_S / 2, actors)  # never faster than every 20 ms
        assert credit_due(sent, changed, CREDIT_LAZY_S + 0.001, actors)
    mid = (CREDIT_EVERY_S + CREDIT_LAZY_S) / 2
    assert not credit_due(roomy, (roomy[0] + 8, roomy[1] + 8), mid, actors)
    assert credit_due(tight, (tight[0] + 8, tight[1] + 8), mid, actors)


def test_the_first_credit_the_end_of_the_budget_and_the_repeat_go_at_the_fast_cadence():
    assert credit_due((-1, -1), (1200, 0), CREDIT_EVERY_S + 0.001, actors=2)  # nothing sent yet
    assert credit_due((5000, 4000), (4000, 4000), CREDIT_EVERY_S + 0.001, actors=2)  # the budget: no room left
    assert not credit_due((5000, 4000), (5000, 4000), CREDIT_REPEAT_S - 0.01, actors=2)  # unchanged
    assert credit_due((5000, 4000), (5000, 4000), CREDIT_REPEAT_S + 0.01, actors=2)  # repeated regardless


def test_actors_that_would_use_up_the_room_during_a_lazy_wait_keep_the_fast_cadence():
    """The ingest benchmark's synthetic actors (100,000 steps/s) once waited 98% of their time on credits
    held back 100 ms while 1000 steps of room were left: intake since the last credit counts too."""
    sent = (1000 + 4000, 1000)  # 2000 steps of room for each of 2 actors
    slow = (sent[0] + 8, sent[1] + 8)  # one piece of 8 in 30 ms: 27 steps over a lazy wait
    fast = (sent[0] + 600, sent[1] + 600)  # 600 steps in 30 ms: 2000 over a lazy wait, 4x that is more than the room
    since = CREDIT_EVERY_S + 0.01
    assert not credit_due(sent, slow, since, actors=2)
    assert credit_due(sent, fast, since, actors=2)
