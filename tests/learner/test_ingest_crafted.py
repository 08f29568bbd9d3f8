"""Crafted rollouts at the learner: arrays numpy cannot take and finite but huge rewards or observations are refused
with a reason (counted by the Bus on a real router), never queued, and never use up the actor's sequence number;
an archive's crafted or out-of-bounds pieces are left out of catch-up and offline learning, counted."""

import time

import numpy as np
import pytest

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.common.bus.validation import RolloutLimits
from lanebus.common.config import LimitsConfig
from lanebus.learner.catch_up import CatchUp
from lanebus.learner.dqn.offline import load_rollouts
from lanebus.learner.ingest import RolloutIngest
from tests.helpers import crafted_arrays

RUN = "crafted"


def _rollout(seq: int, reward: float = 1.0, obs: float = 0.0, t: int = 4) -> wire.Rollout:
    return wire.Rollout(actor_id=0, seq=seq, actor_epoch=1, episode_return=0.0,
                        observations=wire.from_numpy(np.full((t + 1, 4), obs, np.float32)),
                        actions=wire.from_numpy(np.zeros(t, np.int64)),
                        rewards=wire.from_numpy(np.full(t, reward, np.float32)),
                        log_probs=wire.from_numpy(np.full(t, -0.69, np.float32)))


def _crafted(seq: int, field: str, name: str) -> wire.Rollout:
    msg = _rollout(seq)
    getattr(msg, field).CopyFrom(wire.Array(**crafted_arrays()[name]))
    return wire.decode("Rollout", wire.encode(msg))


def _ingest() -> RolloutIngest:
    return RolloutIngest(RolloutLimits((4,), 2, 1, 8, 500, max_reward=100.0, max_observation=10.0))


@pytest.mark.parametrize("name", sorted(crafted_arrays()))
def test_ingest_refuses_a_crafted_array_in_every_field(name):
    ingest = _ingest()
    for field in ("observations", "actions", "rewards", "log_probs", "action_masks"):
        with pytest.raises(wire.WireError):
            ingest.on_message(keys.rollout(RUN, 0), _crafted(0, field, name))
    ingest.on_message(keys.rollout(RUN, 0), _rollout(0))  # seq 0 was never used up
    assert len(ingest.drain()) == 1


def test_ingest_refuses_rewards_and_observations_beyond_the_bounds():
    ingest = _ingest()
    for msg, kind in [(_rollout(0, reward=1e30), "reward_out_of_range"), (_rollout(0, obs=-11.0), "obs_out_of_range")]:
        with pytest.raises(wire.WireError) as exc:
            ingest.on_message(keys.rollout(RUN, 0), msg)
        assert exc.value.kind == kind
    ingest.on_message(keys.rollout(RUN, 0), _rollout(0, reward=-100.0, obs=10.0))
    assert len(ingest.drain()) == 1 and ingest.gaps == 0


def test_a_learners_bus_counts_crafted_rollouts_by_reason_and_takes_the_good_ones(router):
    ingest = _ingest()
    with Bus(router, RUN, "learner", 0) as learner:
        learner.subscribe(keys.rollouts(RUN), "Rollout", ingest.on_message)
        with Bus(router, RUN, "actor", 0) as actor:
            pub = actor.publisher(keys.rollout(RUN, 0))
            for name in crafted_arrays():
                pub.put(wire.encode(_crafted(0, "observations", name)))
            pub.put(wire.encode(_rollout(0, reward=1e30)))
            pub.put(wire.encode(_rollout(0)))
            deadline = time.monotonic() + 10
            while ingest.queue.qsize() < 1 and time.monotonic() < deadline:
                time.sleep(0.02)
    assert len(ingest.drain()) == 1
    assert learner.drops.counts == {"bad_shape": 5, "bad_dtype": 2, "reward_out_of_range": 1}


def test_catch_up_and_offline_learning_leave_crafted_and_out_of_bounds_pieces_out(tmp_path):
    path = tmp_path / "archive.mcap"
    with ArchiveWriter(path) as w:
        w.add(keys.rollout(RUN, 0), wire.encode(_crafted(0, "rewards", "65_dims")), 1)
        w.add(keys.rollout(RUN, 0), wire.encode(_rollout(0, reward=1e30)), 2)
        w.add(keys.rollout(RUN, 0), wire.encode(_rollout(0)), 3)
    ingest = _ingest()
    catch_up = CatchUp(ingest, type("T", (), {"version": 0})(), path)
    catch_up.read()
    assert len(ingest.drain()) == 1
    assert catch_up.counts["archive_refused/bad_shape"] == 1 and catch_up.counts["archive_refused/reward_out_of_range"] == 1
    data = load_rollouts([path], (4,), 2, 500, bounds=LimitsConfig(max_reward=100.0))
    assert data.steps == 4 and data.left_out == {"bad_shape": 1, "reward_out_of_range": 1}
