import numpy as np
import pytest

from lanebus.learner.dqn.replay_buffer import ReplayBuffer


def _piece(start, t, dim=2):
    obs = np.arange(start, start + t + 1, dtype=np.float32)[:, None].repeat(dim, 1)
    return obs, np.arange(start, start + t), np.full(t, float(start), np.float32)


def test_pieces_become_transitions_with_next_states_and_terminal_last_step():
    buf = ReplayBuffer(10, (2,))
    obs, act, rew = _piece(0, 3)
    buf.add_rollout(obs, act, rew, terminated=True)
    assert len(buf) == 3
    assert buf.obs[:3, 0].tolist() == [0, 1, 2] and buf.next_obs[:3, 0].tolist() == [1, 2, 3]
    assert buf.terminated[:3].tolist() == [False, False, True]
    buf.add_rollout(*_piece(10, 2), terminated=False)  # truncated: bootstrap, not terminal
    assert buf.terminated[3:5].tolist() == [False, False]


def test_wrap_around_overwrites_the_oldest():
    buf = ReplayBuffer(5, (2,))
    buf.add_rollout(*_piece(0, 4), terminated=True)
    buf.add_rollout(*_piece(100, 3), terminated=False)
    assert len(buf) == 5 and buf.inserted == 7
    # slots 0,1 now hold the last two of the second piece; 2,3 the old 2,3; 4 the first of the second
    assert buf.obs[:, 0].tolist() == [101, 102, 2, 3, 100]
    assert buf.terminated.tolist() == [False, False, False, True, False]


def test_sampling_is_uniform_over_what_is_stored():
    buf = ReplayBuffer(4, (1,))
    buf.add_rollout(np.arange(5, dtype=np.float32)[:, None], np.arange(4), np.zeros(4, np.float32), False)
    batch = buf.sample(40_000, np.random.default_rng(0))
    counts = np.bincount(batch.actions, minlength=4) / 40_000
    assert np.allclose(counts, 0.25, atol=0.01)
    assert np.array_equal(batch.next_obs[:, 0], batch.obs[:, 0] + 1)
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, (1,)).sample(1, np.random.default_rng(0))


def test_n_step_transitions_sum_rewards_within_the_piece_by_hand():
    buf = ReplayBuffer(10, (1,), n_step=3, gamma=0.5)
    obs = np.arange(5, dtype=np.float32)[:, None]           # x_0 .. x_4
    buf.add_rollout(obs, np.arange(4), np.array([1.0, 2.0, 4.0, 8.0], np.float32), terminated=True)
    # R_0 = 1 + .5*2 + .25*4 = 3; R_1 = 2 + 2 + 2 = 6; R_2 = 4 + 4 = 8 (k=2); R_3 = 8 (k=1)
    assert buf.rewards[:4].tolist() == [3.0, 6.0, 8.0, 8.0]
    assert buf.next_obs[:4, 0].tolist() == [3, 4, 4, 4]
    assert buf.discounts[:4].tolist() == [0.125, 0.125, 0.25, 0.5]
    assert buf.terminated[:4].tolist() == [False, True, True, True]  # they all bootstrap from the terminal x_4
