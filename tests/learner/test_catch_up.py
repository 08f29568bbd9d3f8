"""A resumed learner's catch-up from the archive, by hand: what the saved state had taken goes back into
replay only, what came after is ingested once, held live rollouts the archive already gave are not taken
twice, and versions go on above the archive's newest."""

import numpy as np

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.bus import keys, wire
from lanebus.common.bus.validation import RolloutLimits
from lanebus.common.bus.weights import to_message
from lanebus.learner.catch_up import CatchUp
from lanebus.learner.ingest import RolloutIngest

RUN = "cu"


def _rollout(actor: int, seq: int, version: int = 0, epoch: int = 7, t: int = 8):
    return wire.Rollout(actor_id=actor, seq=seq, episode_id=0, policy_version=version, actor_epoch=epoch,
                        step_offset=seq * t, observations=wire.from_numpy(np.zeros((t + 1, 4), np.float32)),
                        actions=wire.from_numpy(np.zeros(t, np.int64)), rewards=wire.from_numpy(np.ones(t, np.float32)),
                        log_probs=wire.from_numpy(np.full(t, -0.69, np.float32)))


class _Trainer:
    version = 3

    def __init__(self):
        self.refilled = 0

    def refill(self, msg, arrays):
        self.refilled += len(arrays["actions"])


def _ingest(trainer):
    return RolloutIngest(RolloutLimits((4,), 2, 2, 8, 500), current_version=lambda: trainer.version)


def test_catch_up_refills_what_was_taken_and_ingests_the_rest_once(tmp_path):
    # the previous process: took seq 0..9 of actor 0 and saved its state; then seq 10..14 and weights v5 came
    before = _ingest(_Trainer())
    for seq in range(10):
        before.on_message(keys.rollout(RUN, 0), _rollout(0, seq))
    saved = before.state()
    path = tmp_path / "archive.mcap"
    with ArchiveWriter(path) as w:
        for seq in range(15):
            w.add(keys.rollout(RUN, 0), wire.encode(_rollout(0, seq, version=min(seq // 3, 5))), 1000 + seq)
        w.add(keys.weights(RUN), wire.encode(to_message({}, version=5, algo="dqn")), 2000)
    trainer = _Trainer()
    ingest = _ingest(trainer)
    ingest.load_state(saved)
    catch_up = CatchUp(ingest, trainer, path)
    assert catch_up.hold(keys.rollout(RUN, 0), _rollout(0, 14, version=5))  # live, also archived
    assert catch_up.hold(keys.rollout(RUN, 0), _rollout(0, 15, version=5))  # live only
    newest = catch_up.read()
    catch_up.release()
    assert newest == 5 and trainer.version == 5
    assert trainer.refilled == 10 * 8  # seq 0..9 back into replay, not counted again
    stats = catch_up.stats()
    assert stats["catch_up/archive_taken"] == 5 and stats["catch_up/held_taken"] == 1
    assert stats["catch_up/duplicates"] == 1
    assert ingest.stats()["ingest/rollouts/0"] == 16 and ingest.stats()["ingest/seq_gaps"] == 0
    assert [m.seq for m, _ in ingest.drain(limit=100)] == [10, 11, 12, 13, 14, 15]
    assert not catch_up.hold(keys.rollout(RUN, 0), _rollout(0, 16))  # released: live delivery goes on
