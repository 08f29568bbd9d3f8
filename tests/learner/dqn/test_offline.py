"""Offline learning's parts by hand: CQL's regularizer, and the data loader (each piece once, bad ones left
out and counted)."""

import math

import numpy as np
import torch

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.bus import keys, wire
from lanebus.learner.dqn.offline import load_rollouts
from lanebus.learner.dqn.trainer import cql_penalty


def test_cql_penalty_is_logsumexp_minus_the_data_action():
    q = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    expected = ((math.log(math.e + math.e**2) - 1.0) + (math.log(2.0) - 0.0)) / 2
    assert abs(float(cql_penalty(q, torch.tensor([0, 1]))) - expected) < 1e-6
    assert float(cql_penalty(torch.tensor([[10.0, -10.0]]), torch.tensor([0]))) < 1e-6  # data action dominates


def _rollout(seq, actions, terminated=False):
    t = len(actions)
    return wire.Rollout(actor_id=0, seq=seq, episode_id=0, actor_epoch=5, step_offset=0, terminated=terminated,
                        episode_return=float(t), observations=wire.from_numpy(np.zeros((t + 1, 4), np.float32)),
                        actions=wire.from_numpy(np.asarray(actions, np.int64)),
                        rewards=wire.from_numpy(np.ones(t, np.float32)),
                        log_probs=wire.from_numpy(np.full(t, -0.69, np.float32)))


def test_the_loader_takes_each_piece_once_and_counts_what_it_leaves_out(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    with ArchiveWriter(a) as w:
        w.add(keys.rollout("r", 0), wire.encode(_rollout(0, [0, 1, 0])), 1)
        w.add(keys.rollout("r", 0), wire.encode(_rollout(1, [1, 1], terminated=True)), 2)
        w.add(keys.rollout("r", 0), wire.encode(_rollout(2, [0, 7])), 3)  # action 7 of 2: refused
    with ArchiveWriter(b) as w:  # a copy of the first piece (a replayed archive): not counted twice
        w.add(keys.rollout("r", 0), wire.encode(_rollout(0, [0, 1, 0])), 1)
    data = load_rollouts([a, b], (4,), 2, 500)
    assert data.steps == 5 and data.episodes == 1 and data.returns == [2.0]
    assert data.left_out == {"bad_action": 1, "duplicate": 1}
    replay = data.replay(n_step=1, gamma=0.9)
    assert len(replay) == 5 and replay.terminated.sum() == 1
