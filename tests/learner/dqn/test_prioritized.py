"""Prioritized replay: the sum tree by hand, sampling in proportion to priority^alpha, importance weights by
hand, new transitions at the top priority, the weighted TD gradient against autograd, and a DQN trainer
that anneals beta to 1 and writes back each batch's TD errors."""

import copy

import numpy as np
import pytest
import torch

from lanebus.common.config import DQNConfig
from lanebus.common.networks import q_network
from lanebus.learner.dqn.prioritized import PRIORITY_EPS, PrioritizedReplay, PrioritySums
from lanebus.learner.dqn.td_grad import TDGradient
from lanebus.learner.dqn.trainer import DQNTrainer, td_loss, td_target


def test_priority_sums_find_prefixes_by_hand_within_and_across_blocks():
    sums = PrioritySums(600)  # 3 blocks of 256
    at = np.array([0, 1, 2, 255, 256, 599])
    sums.update(at, np.array([1.0, 0.0, 2.0, 3.0, 4.0, 5.0]))
    assert sums.total == 15.0
    # 0 covers [0, 1), 1 nothing, 2 [1, 3), 255 [3, 6), 256 [6, 10) (the next block), 599 [10, 15)
    u = np.array([0.0, 0.99, 1.0, 2.99, 3.0, 5.99, 6.0, 9.99, 10.0, 14.99])
    assert sums.find(u).tolist() == [0, 0, 2, 2, 255, 255, 256, 256, 599, 599]
    sums.update(np.array([255, 255]), np.array([7.0, 0.5]))  # a repeated index keeps its last value
    assert sums.total == 12.5 and sums.values(np.array([255])).tolist() == [0.5]


def _filled(n=4, alpha=1.0):
    buf = PrioritizedReplay(8, (2,), alpha=alpha)
    buf.add_rollout(np.arange(2 * (n + 1), dtype=np.float32).reshape(n + 1, 2), np.zeros(n, np.int64),
                    np.zeros(n, np.float32), terminated=True)
    return buf


def test_new_transitions_get_the_largest_priority_seen():
    buf = _filled(3)
    buf.update_priorities(np.array([0, 1, 2]), np.array([5.0, 0.0, 1.0]))
    assert buf.max_priority == pytest.approx(5.0 + PRIORITY_EPS)
    buf.add_rollout(np.zeros((2, 2), np.float32), np.zeros(1, np.int64), np.zeros(1, np.float32), terminated=True)
    assert buf.tree.values(np.array([3]))[0] == pytest.approx(5.0 + PRIORITY_EPS)


@pytest.mark.parametrize("alpha", [1.0, 0.5])
def test_transitions_are_drawn_in_proportion_to_priority_to_the_alpha(alpha):
    buf = _filled(4, alpha)
    td = np.array([1.0, 2.0, 3.0, 4.0]) - PRIORITY_EPS
    buf.update_priorities(np.arange(4), td)
    rng = np.random.default_rng(0)
    counts = np.bincount(np.concatenate([buf.sample(32, rng).indices for _ in range(2000)]), minlength=4)
    expected = np.array([1.0, 2.0, 3.0, 4.0]) ** alpha
    np.testing.assert_allclose(counts / counts.sum(), expected / expected.sum(), atol=0.01)


def test_importance_weights_by_hand():
    buf = _filled(2)  # alpha 1
    buf.update_priorities(np.array([0, 1]), np.array([1.0, 3.0]) - PRIORITY_EPS)  # P = 0.25, 0.75
    batch = buf.sample(16, np.random.default_rng(0), beta=0.5)  # 16 slices of the total: both are drawn
    assert set(batch.indices.tolist()) == {0, 1}
    w = {int(i): float(x) for i, x in zip(batch.indices, batch.weights)}
    # (N P)^-beta = (0.5)^-0.5 and (1.5)^-0.5, divided by the batch's largest
    assert w[0] == pytest.approx(1.0) and w[1] == pytest.approx((1.5 / 0.5) ** -0.5)
    np.testing.assert_array_equal(batch.obs, buf.obs[batch.indices])


@pytest.mark.parametrize("loss", ["huber", "mse"])
def test_the_weighted_td_gradient_equals_autograds(loss):
    torch.manual_seed(0)
    q = q_network((6,), 3, (16, 16), dueling=True)
    q_target = copy.deepcopy(q).requires_grad_(False)
    rng = np.random.default_rng(2)
    obs, next_obs = (torch.from_numpy(rng.standard_normal((32, 6)).astype(np.float32)) for _ in range(2))
    actions = torch.from_numpy(rng.integers(3, size=32))
    rewards = torch.from_numpy((3 * rng.standard_normal(32)).astype(np.float32))
    weights = torch.from_numpy(rng.random(32).astype(np.float32))
    target = td_target(rewards, q_target(next_obs).detach(), torch.zeros(32, dtype=torch.bool), 0.8)
    td_loss(q(obs), actions, target, loss, weights).backward()
    ref = [p.grad.clone() for p in q.parameters()]
    for p in q.parameters():
        p.grad = None
    TDGradient(q, q_target, loss)(obs, actions, target, weights)
    for p, r in zip(q.parameters(), ref):
        torch.testing.assert_close(p.grad, r, rtol=1e-5, atol=1e-7)
    with torch.no_grad():
        unweighted = td_loss(q(obs), actions, target, loss)
        assert float(td_loss(q(obs), actions, target, loss, torch.ones(32))) == pytest.approx(float(unweighted))


def test_a_prioritized_dqn_trainer_writes_back_td_errors_and_anneals_beta():
    cfg = DQNConfig(hidden=(16,), prioritized=True, learning_starts=10, batch_size=8, priority_beta=0.4)
    trainer = DQNTrainer((4,), 2, cfg, total_steps=110)  # 101 updates due over the budget
    assert trainer.priority_beta() == pytest.approx(0.4)
    rng = np.random.default_rng(0)

    class Msg:
        terminated = True

    obs = rng.standard_normal((111, 4)).astype(np.float32)
    trainer.observe(Msg(), {"observations": obs, "actions": rng.integers(2, size=110),
                            "rewards": rng.standard_normal(110).astype(np.float32)})
    assert trainer.train(max_updates=1000) == 101
    assert trainer.priority_beta() == pytest.approx(1.0)
    priorities = trainer.replay.tree.values(np.arange(110))
    assert len(np.unique(priorities)) > 50  # replayed transitions now carry their own TD errors
    assert trainer.metrics()["replay/priority_beta"] == pytest.approx(1.0)
