"""TD targets and losses on hand-computed batches."""

import math

import numpy as np
import pytest
import torch

from lanebus.common.config import DQNConfig
from lanebus.learner.dqn.replay_buffer import Batch
from lanebus.learner.dqn.trainer import QNetworks, insert_limit, td_loss, td_target, td_target_array, updates_due


def test_td_target_masks_terminal_states_only():
    rewards = torch.tensor([1.0, 0.5, -1.0])
    next_q = torch.tensor([[2.0, 4.0], [1.0, -3.0], [10.0, 10.0]])
    terminated = torch.tensor([False, False, True])
    # 1 + 0.9*4 = 4.6 ; 0.5 + 0.9*1 = 1.4 ; terminal: -1
    assert torch.allclose(td_target(rewards, next_q, terminated, 0.9), torch.tensor([4.6, 1.4, -1.0]))


def test_double_dqn_scores_the_online_argmax_with_the_target_net():
    rewards = torch.tensor([0.0, 1.0])
    next_q_target = torch.tensor([[2.0, 4.0], [3.0, 1.0]])
    next_q_online = torch.tensor([[9.0, 0.0], [0.0, 9.0]])  # picks a'=0, then a'=1
    out = td_target(rewards, next_q_target, torch.tensor([False, False]), 0.5, next_q_online)
    assert torch.allclose(out, torch.tensor([0.5 * 2.0, 1.0 + 0.5 * 1.0]))


@pytest.mark.parametrize("double", [False, True])
def test_the_numpy_td_target_is_the_torch_one_to_the_bit(double):
    """The hand-written gradient's path (td_target_array) computes td_target's numbers exactly."""
    rng = np.random.default_rng(3)
    rewards, discounts = rng.normal(size=64).astype(np.float32), rng.uniform(0.5, 1, 64).astype(np.float32)
    next_q_target, next_q_online = rng.normal(size=(2, 64, 3)).astype(np.float32)
    terminated = rng.random(64) < 0.3
    want = td_target(*map(torch.from_numpy, (rewards, next_q_target, terminated, discounts)),
                     torch.from_numpy(next_q_online) if double else None).numpy()
    got = td_target_array(rewards, next_q_target, terminated, discounts, next_q_online if double else None)
    assert got.dtype == want.dtype == np.float32 and np.array_equal(got, want)


def test_huber_and_mse_losses_by_hand():
    q = torch.tensor([[1.0, 2.0], [0.0, 5.0]])
    actions = torch.tensor([1, 0])
    target = torch.tensor([2.5, 3.0])  # errors 0.5 and 3.0
    assert td_loss(q, actions, target, "mse").item() == pytest.approx((0.25 + 9.0) / 2)
    assert td_loss(q, actions, target, "huber").item() == pytest.approx((0.5 * 0.25 + (3.0 - 0.5)) / 2)
    with pytest.raises(ValueError, match="choose one of"):
        td_loss(q, actions, target, "l1")


def test_one_update_moves_q_toward_the_target_and_refreshes_theta_old():
    cfg = DQNConfig(hidden=(8,), lr=1e-2, gamma=0.0, target_update_interval=3, max_grad_norm=0)
    learner = QNetworks((2,), 2, cfg, seed=0)
    obs = np.array([[1.0, 0.0]] * 4, np.float32)
    batch = Batch(obs, np.zeros(4, np.int64), np.full(4, 5.0, np.float32), obs, np.zeros(4, bool),
                  np.zeros(4, np.float32))
    before = learner.q(torch.from_numpy(obs))[0, 0].item()
    for _ in range(2):
        learner.update(batch)
    after = learner.q(torch.from_numpy(obs))[0, 0].item()
    assert abs(5.0 - after) < abs(5.0 - before)
    target_before = [p.clone() for p in learner.q_target.parameters()]
    assert not all(torch.equal(a, b) for a, b in zip(target_before, learner.q.parameters()))
    learner.update(batch)  # third update: hard copy
    assert all(torch.equal(a, b) for a, b in zip(learner.q_target.parameters(), learner.q.parameters()))


def test_polyak_refresh_blends():
    cfg = DQNConfig(hidden=(4,), tau=0.25)
    learner = QNetworks((2,), 2, cfg)
    with torch.no_grad():
        for p in learner.q.parameters():
            p.fill_(1.0)
        for p in learner.q_target.parameters():
            p.fill_(0.0)
    learner.refresh_target()
    assert all(torch.allclose(p, torch.full_like(p, 0.25)) for p in learner.q_target.parameters())


def test_samples_per_insert_schedule():
    cfg = DQNConfig(learning_starts=100, updates_per_step=0.5, credit_slack=50)
    assert updates_due(99, cfg) == 0
    assert updates_due(100, cfg) == 0 and updates_due(101, cfg) == 1 and updates_due(301, cfg) == 101
    assert insert_limit(0, cfg) == 152 and insert_limit(101, cfg) == 100 + math.ceil(102 / 0.5) + 50


@pytest.mark.parametrize("ratio", [0.1, 0.25, 0.3, 0.5, 1.0, 2.0, 4.0])
@pytest.mark.parametrize("slack", [0, 1, 7, 1000])
@pytest.mark.parametrize("unroll", [1, 8])
def test_credit_arithmetic_never_wedges(ratio, slack, unroll):
    """An actor that starts a piece only while inserted < limit, and a learner that does every due
    update, reach the budget for every ratio and slack, and the ratio holds within the slack."""
    cfg = DQNConfig(updates_per_step=ratio, credit_slack=slack, learning_starts=20, unroll=unroll)
    inserted = updates = 0
    for _ in range(100_000):
        if inserted >= 2000:
            break
        if inserted < insert_limit(updates, cfg):
            inserted += unroll
        elif updates_due(inserted, cfg) <= updates:
            pytest.fail(f"wedged at inserted={inserted}, updates={updates}")
        updates = updates_due(inserted, cfg)
        assert inserted <= insert_limit(updates, cfg) + unroll
    assert inserted >= 2000
