"""The actor's credit gate: it holds an actor until the learner's first credit, and at the limit after it."""

import threading
import time

from lanebus.actors.rollout.role import CreditGate
from lanebus.common.bus import wire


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


def test_each_actor_takes_only_its_share_of_what_the_credit_leaves():
    """Two actors of a 400-step collect on one credit (384 taken in, limit 400) may not each fill the 16 left:
    each takes ceil(16 / 2) = 8, so two 8-step pieces end at 400, not 416."""
    a, b = CreditGate(0, actors=2), CreditGate(1, actors=2)
    credit = wire.Credit(insert_limit=400, inserted=384, received={0: 192, 1: 192})
    for gate in (a, b):
        gate.sent(192)
        gate.offer(credit)
        assert not gate._blocked()  # nothing in flight: a piece may always start
        gate.sent(8)
        assert gate._blocked()  # its share is in flight: it waits for the learner's next credit
    gate = CreditGate(0, actors=2)  # the credit names more actors than the config: they count
    gate.offer(wire.Credit(insert_limit=130, inserted=100, received={0: 0, 1: 0, 2: 0}))
    gate.sent(9)
    assert not gate._blocked()
    gate.sent(1)  # 10 = ceil(30 / 3)
    assert gate._blocked()


def test_the_bound_holds_for_any_piece_sizes():
    """Whatever the pieces (1..U steps), n actors acting on one credit take in at most limit + n*U - 1."""
    import random

    rng = random.Random(0)
    for _ in range(500):
        n, unroll = rng.randint(1, 4), rng.randint(1, 16)
        limit, inserted = rng.randint(1, 300), rng.randint(0, 300)
        credit = wire.Credit(insert_limit=limit, inserted=inserted, received={i: 0 for i in range(n)})
        total = inserted
        for i in range(n):
            gate = CreditGate(i, actors=n)
            gate.offer(credit)
            while not gate._blocked():
                piece = rng.randint(1, unroll)
                gate.sent(piece)
                total += piece
        assert total <= max(limit + n * unroll - 1, inserted), (n, unroll, limit, inserted, total)
