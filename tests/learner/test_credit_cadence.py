"""How often the learner's credit goes out (lanebus.learner.role.credit_due): a changed one at most every
CREDIT_EVERY_S, any one at least every CREDIT_REPEAT_S."""

from lanebus.learner.role import CREDIT_EVERY_S, CREDIT_REPEAT_S, credit_due


def test_a_changed_credit_goes_at_the_fast_cadence_and_any_credit_is_repeated():
    sent = (5000, 4000)
    changed = (5008, 4008)
    assert not credit_due(sent, changed, CREDIT_EVERY_S / 2)  # never faster than every 20 ms
    assert credit_due(sent, changed, CREDIT_EVERY_S + 0.001)
    assert credit_due((5000, 4000), (4000, 4000), CREDIT_EVERY_S + 0.001)  # the budget: no room left
    assert not credit_due(sent, sent, CREDIT_REPEAT_S - 0.01)  # unchanged
    assert credit_due(sent, sent, CREDIT_REPEAT_S + 0.01)  # repeated regardless
