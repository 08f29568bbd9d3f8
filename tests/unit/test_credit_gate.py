"""The actor's credit gate: it holds an actor until the learner's first credit, and at the limit after it."""

import threading
import time

from actors.main import CreditGate
from common import wire


def _wait_in_thread(gate: CreditGate, stop: threading.Event) -> threading.Thread:
    t = threading.Thread(target=gate.wait, args=(stop,), daemon=True)
    t.start()
    return t


def test_no_credit_yet_holds_the_actor_until_one_comes():
    gate, stop = CreditGate(0), threading.Event()
    waiting = _wait_in_thread(gate, stop)
    time.sleep(0.3)
    assert waiting.is_alive(), "an actor with no credit yet must not act: a stalled learner would be flooded"
    gate.offer(wire.Credit(insert_limit=100, inserted=0, received={}))
    waiting.join(2.0)
    assert not waiting.is_alive() and gate.waited_s >= 0.3


def test_stop_releases_an_actor_that_never_got_a_credit():
    gate, stop = CreditGate(0), threading.Event()
    waiting = _wait_in_thread(gate, stop)
    time.sleep(0.1)
    stop.set()
    waiting.join(2.0)
    assert not waiting.is_alive()


def test_own_steps_in_flight_count_against_the_limit():
    gate = CreditGate(3)
    gate.offer(wire.Credit(insert_limit=100, inserted=40, received={3: 10}))
    gate.sent(50)  # 40 of them not yet counted by the learner: 40 + 40 = 80 < 100
    assert gate.in_flight() == 40 and not gate._blocked()
    gate.sent(20)  # 40 + 60 >= 100
    assert gate._blocked()
    gate.offer(wire.Credit(insert_limit=200, inserted=110, received={3: 70}))  # the learner caught up
    assert gate.in_flight() == 0 and not gate._blocked()


def test_an_insert_limit_of_zero_admits_everything():
    gate = CreditGate(0)
    gate.offer(wire.Credit(insert_limit=0, inserted=10**6, received={}))
    gate.sent(10**6)
    assert not gate._blocked()
