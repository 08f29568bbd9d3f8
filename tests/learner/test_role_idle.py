"""The learner's loop sleeps while nothing is due: on a machine whose cores the actors fill, every wake-up of the
learner takes a core from an actor. It used to wake every 5 ms (200 times a second) whether or not a piece came."""

import threading
import time

from lanebus.common.config import DQNConfig, EnvConfig, RunConfig
from lanebus.learner.role import CREDIT_REPEAT_S, IDLE_WAIT_S, Learner


def test_a_learner_with_nothing_to_do_wakes_about_every_idle_wait(tmp_path, router):
    cfg = RunConfig(run="idle", env=EnvConfig(id="CartPole-v1"), dqn=DQNConfig(hidden=(16,)), bus=router,
                    out=str(tmp_path))
    learner = Learner(cfg, tmp_path / "run")
    trips: list[float] = []
    tick = learner.tick
    learner.tick = lambda: (trips.append(time.monotonic()), tick())[1]  # once per trip round the loop
    sent: list[float] = []
    publish_credit = learner.publish_credit

    def counted(force: bool = False) -> None:
        before = learner.credit_at
        publish_credit(force)
        if learner.credit_at != before:
            sent.append(learner.credit_at)

    learner.publish_credit = counted
    role = threading.Thread(target=learner.run, daemon=True)
    role.start()
    deadline = time.monotonic() + 60
    while not trips and time.monotonic() < deadline:
        time.sleep(0.05)
    assert trips, "the learner's loop never ran"
    time.sleep(3.0)
    window = [t for t in trips if t > trips[-1] - 2.0]
    learner.request_stop("test over")
    role.join(30)
    assert not role.is_alive()
    rate = len(window) / 2.0
    assert rate < 2.0 / IDLE_WAIT_S, f"{rate:.0f} trips/s"  # about 1/IDLE_WAIT_S = 20; it was 200
    assert rate > 0.5 / IDLE_WAIT_S, f"{rate:.0f} trips/s"  # and it still comes round: STOP is heard in time
    gaps = [b - a for a, b in zip(sent, sent[1:])]
    assert gaps and max(gaps) < CREDIT_REPEAT_S + 2 * IDLE_WAIT_S, gaps  # the credit's repeat still goes on time
