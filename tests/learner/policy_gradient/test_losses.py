"""Returns, advantages and losses of REINFORCE and PPO on hand-computed trajectories; staleness."""

import numpy as np
import pytest
import torch

from lanebus.common.bus import wire
from lanebus.common.config import OnPolicyConfig, PPOConfig, ReinforceConfig
from lanebus.learner.policy_gradient.onpolicy import EpisodeAssembler, Freshness
from lanebus.learner.policy_gradient.ppo import PPOTrainer, ppo_clip_loss
from lanebus.learner.policy_gradient.reinforce import ReinforceTrainer, reinforce_loss
from lanebus.learner.policy_gradient.returns import gae, returns_to_go, truncated_ratios


def test_return_to_go_by_hand():
    r = torch.tensor([1.0, 0.0, 2.0])
    # G2 = 2 ; G1 = 0 + 0.9*2 = 1.8 ; G0 = 1 + 0.9*1.8 = 2.62
    assert torch.allclose(returns_to_go(r, 0.9), torch.tensor([2.62, 1.8, 2.0]))
    assert torch.allclose(returns_to_go(r, 0.5, bootstrap=4.0), torch.tensor([1 + 0.5 * (0 + 0.5 * (2 + 0.5 * 4)), 0.5 * (2 + 2), 4.0]))


def test_gae_by_hand_terminal_and_bootstrapped():
    r, v = torch.tensor([1.0, 1.0]), torch.tensor([0.5, 0.25])
    gamma, lam = 0.9, 0.5
    # terminal: delta1 = 1 - 0.25 = 0.75 ; delta0 = 1 + 0.9*0.25 - 0.5 = 0.725 ; A0 = 0.725 + 0.45*0.75
    adv, ret = gae(r, v, last_value=10.0, terminated=True, gamma=gamma, lam=lam)
    assert torch.allclose(adv, torch.tensor([0.725 + 0.45 * 0.75, 0.75]))
    assert torch.allclose(ret, adv + v)
    # cut piece: bootstrap from V(x_T) = 2 -> delta1 = 1 + 0.9*2 - 0.25 = 2.55
    adv, _ = gae(r, v, last_value=2.0, terminated=False, gamma=gamma, lam=lam)
    assert torch.allclose(adv, torch.tensor([0.725 + 0.45 * 2.55, 2.55]))
    # lambda = 1 with a terminal end is the Monte-Carlo return minus the value
    adv, _ = gae(r, v, 0.0, True, gamma, 1.0)
    assert torch.allclose(adv, returns_to_go(r, gamma) - v)


def test_reinforce_loss_and_its_gradient_by_hand():
    theta = torch.zeros(2, requires_grad=True)  # logits of a 2-action softmax: pi = (0.5, 0.5)
    logp = torch.log_softmax(theta, 0)[torch.tensor([0, 1, 0])]
    adv = torch.tensor([2.0, -1.0, 1.0])
    loss = reinforce_loss(logp, adv, torch.ones(3), n_trajectories=1)
    assert loss.item() == pytest.approx(-(2 - 1 + 1) * np.log(0.5))
    loss.backward()
    # d log pi(0) / d theta = (0.5, -0.5), d log pi(1) / d theta = (-0.5, 0.5)
    expected = -(2 * np.array([0.5, -0.5]) - 1 * np.array([-0.5, 0.5]) + 1 * np.array([0.5, -0.5]))
    assert np.allclose(theta.grad.numpy(), expected)


def test_ppo_clip_loss_by_hand():
    adv = torch.tensor([1.0, 1.0, -1.0])
    logp_old = torch.log(torch.tensor([0.5, 0.5, 0.5]))
    logp = torch.log(torch.tensor([0.8, 0.55, 0.2]))  # ratios 1.6, 1.1, 0.4
    # min(1.6, 1.2)*1 = 1.2 ; min(1.1, 1.1) = 1.1 ; min(-0.4, -0.8) = -0.8
    assert ppo_clip_loss(logp, logp_old, adv, 0.2).item() == pytest.approx(-(1.2 + 1.1 - 0.8) / 3)


def test_truncated_importance_ratios():
    rho = truncated_ratios(torch.log(torch.tensor([0.9, 0.1])), torch.log(torch.tensor([0.3, 0.4])), rho_clip=1.0)
    assert torch.allclose(rho, torch.tensor([1.0, 0.25]))


def _episode_msg(actor, episode, version, rewards, seq=0, obs_dim=4, terminated=True, logp=-0.69, offset=0):
    t = len(rewards)
    return wire.Rollout(actor_id=actor, episode_id=episode, seq=seq, policy_version=version, step_offset=offset,
                        observations=wire.from_numpy(np.random.rand(t + 1, obs_dim).astype(np.float32)),
                        actions=wire.from_numpy(np.arange(t, dtype=np.int64) % 2),
                        rewards=wire.from_numpy(np.asarray(rewards, np.float32)),
                        log_probs=wire.from_numpy(np.full(t, logp, np.float32)), terminated=terminated)


def _feed(trainer, msg):
    trainer.observe(msg, wire.check_rollout(msg))


def test_reinforce_updates_after_n_episodes_and_bumps_the_version():
    trainer = ReinforceTrainer((4,), 2, ReinforceConfig(hidden=(8,), episodes_per_update=2), OnPolicyConfig())
    assert trainer.insert_limit() == 1
    before = [p.clone() for p in trainer.policy.parameters()]
    _feed(trainer, _episode_msg(0, 0, 0, [1.0, 1.0, 1.0]))
    assert trainer.train() == 0 and trainer.version == 0
    _feed(trainer, _episode_msg(1, 0, 0, [1.0]))
    assert trainer.insert_limit() == 4  # the batch is full: actors wait for the update
    assert trainer.train() == 1 and trainer.version == 1
    assert any(not torch.equal(a, b) for a, b in zip(before, trainer.policy.parameters()))
    assert trainer.insert_limit() == 4 + 1  # the next batch is empty: actors may start an episode


def test_an_actor_stuck_on_an_old_version_is_dropped_never_used_as_fresh():
    trainer = ReinforceTrainer((4,), 2, ReinforceConfig(hidden=(8,), episodes_per_update=1),
                               OnPolicyConfig(max_lag=1, stale="drop"))
    trainer.version = 5
    _feed(trainer, _episode_msg(0, 0, 3, [1.0, 1.0]))  # two versions behind: stale
    assert trainer.train() == 0 and trainer.episodes == []
    assert trainer.metrics()["onpolicy/dropped_steps"] == 2 and trainer.metrics()["onpolicy/dropped_fraction"] == 1.0
    _feed(trainer, _episode_msg(1, 0, 4, [1.0]))  # one behind: within max_lag
    assert trainer.train() == 1 and trainer.metrics()["onpolicy/dropped_fraction"] == pytest.approx(2 / 3)


def test_stale_data_kept_for_correction_is_weighted_by_truncated_ratios():
    trainer = ReinforceTrainer((4,), 2, ReinforceConfig(hidden=(8,), episodes_per_update=2, baseline="none",
                                                        normalize_advantages=False),
                               OnPolicyConfig(max_lag=0, stale="correct", rho_clip=1.0))
    trainer.version = 2
    behaviour_logp = np.log(0.9)  # the old policy was sure; the current one (about 0.5) is not
    _feed(trainer, _episode_msg(0, 0, 1, [1.0], logp=behaviour_logp))
    _feed(trainer, _episode_msg(1, 0, 2, [1.0], logp=behaviour_logp))
    stale_flags = [e.stale.tolist() for e in trainer.episodes]
    assert stale_flags == [[True], [False]] and trainer.metrics()["onpolicy/corrected_steps"] == 1
    obs = torch.from_numpy(np.concatenate([e.obs[:-1] for e in trainer.episodes]))
    with torch.no_grad():
        pi = torch.softmax(trainer.policy(obs), 1)[torch.arange(2), torch.tensor([0, 0])]
    rho = truncated_ratios(torch.log(pi), torch.full((2,), behaviour_logp), 1.0)
    assert rho[0] < 0.7  # the stale step counts for less than a fresh one (weight 1)


def test_pieces_join_into_episodes_and_a_dropped_piece_discards_its_episode():
    fresh, asm = Freshness(OnPolicyConfig(max_lag=0, stale="drop")), EpisodeAssembler()

    def piece(ep, version, end, seq, offset=0):
        msg = _episode_msg(0, ep, version, [1.0, 2.0], seq=seq, terminated=end, offset=offset)
        return msg, fresh.admit(msg, wire.check_rollout(msg), learner_version=1)

    msg, p = piece(0, 1, False, 0)
    assert asm.add(p) is None
    msg, p = piece(0, 1, True, 1, offset=2)
    whole = asm.add(p)
    assert len(whole) == 4 and whole.rewards.tolist() == [1, 2, 1, 2] and whole.obs.shape == (5, 4)
    msg, p = piece(1, 0, False, 2)  # stale: dropped, so episode 1 cannot be completed
    assert p is None
    asm.drop(0, 1, episode_end=False)
    msg, p = piece(1, 1, True, 3, offset=2)
    assert asm.add(p) is None and asm.discarded == 1


@pytest.mark.parametrize("offsets", [(0, 4), (0, 0, 2), (2,)], ids=["middle lost", "repeated", "first lost"])
def test_an_episode_with_a_lost_or_repeated_piece_is_discarded_not_spliced(offsets):
    fresh, asm = Freshness(OnPolicyConfig()), EpisodeAssembler()
    got = []
    for i, offset in enumerate(offsets):
        msg = _episode_msg(0, 7, 0, [1.0, 2.0], seq=i, terminated=i == len(offsets) - 1, offset=offset)
        got.append(asm.add(fresh.admit(msg, wire.check_rollout(msg), learner_version=0)))
    assert got == [None] * len(offsets) and asm.discarded == 1
    msg = _episode_msg(0, 8, 0, [1.0, 2.0], seq=9)  # the next episode is whole again
    assert len(asm.add(fresh.admit(msg, wire.check_rollout(msg), learner_version=0))) == 2


def test_ppo_trains_on_a_full_batch_of_pieces():
    trainer = PPOTrainer((4,), 2, PPOConfig(hidden=(8,), steps_per_update=6, epochs=2, minibatch_size=4),
                         OnPolicyConfig(max_lag=0, stale="drop"))
    _feed(trainer, _episode_msg(0, 0, 0, [1.0, 1.0, 1.0], terminated=False))
    assert trainer.train() == 0 and trainer.insert_limit() == 3 + 3
    _feed(trainer, _episode_msg(0, 0, 0, [1.0, 1.0, 1.0], seq=1))
    assert trainer.train() == 1 and trainer.version == 1 and trainer.metrics()["charts/batch_steps"] == 6
    assert trainer.insert_limit() == 6 + 6
    _feed(trainer, _episode_msg(0, 1, 0, [1.0]))  # made by version 0, now stale
    assert trainer.metrics()["onpolicy/dropped_steps"] == 1


def test_an_episode_that_waits_past_a_full_batch_is_judged_again_when_used():
    trainer = ReinforceTrainer((4,), 2, ReinforceConfig(hidden=(8,), episodes_per_update=1),
                               OnPolicyConfig(max_lag=0, stale="drop"))
    _feed(trainer, _episode_msg(0, 0, 0, [1.0]))
    _feed(trainer, _episode_msg(1, 0, 0, [1.0, 1.0]))  # fresh on arrival, but the batch is already full
    assert trainer.train() == 1 and trainer.version == 1 and len(trainer.episodes) == 1
    assert trainer.train() == 0 and trainer.episodes == []  # now one version old: dropped, never used as fresh
    assert trainer.metrics()["onpolicy/dropped_steps"] == 2


def test_reinforce_bootstraps_a_time_limit_truncation_from_its_value_baseline():
    trainer = ReinforceTrainer((4,), 2, ReinforceConfig(hidden=(8,), gamma=0.5), OnPolicyConfig())
    ended = _episode_msg(0, 0, 0, [1.0, 1.0], terminated=True)
    cut = _episode_msg(0, 1, 0, [1.0, 1.0], terminated=False)
    cut.truncated = True
    pieces = [trainer.fresh.admit(m, wire.check_rollout(m), 0) for m in (ended, cut)]
    with torch.no_grad():
        v_last = float(trainer.value(torch.from_numpy(pieces[1].obs[-1:])).squeeze())
    assert trainer._bootstrap(pieces[0]) == 0.0 and trainer._bootstrap(pieces[1]) == pytest.approx(v_last)
    # Q_hat_0 = 1 + 0.5 * (1 + 0.5 * V(x_2)) for the cut episode
    assert returns_to_go(torch.tensor([1.0, 1.0]), 0.5, v_last)[0].item() == pytest.approx(1.5 + 0.25 * v_last)
    no_value = ReinforceTrainer((4,), 2, ReinforceConfig(hidden=(8,), baseline="mean"), OnPolicyConfig())
    assert no_value._bootstrap(pieces[1]) == 0.0


def test_ppo_mini_batches_are_near_equal_none_tiny():
    trainer = PPOTrainer((4,), 2, PPOConfig(hidden=(8,), steps_per_update=65, epochs=1, minibatch_size=64),
                         OnPolicyConfig())
    sizes = []
    real_policy = trainer.policy
    trainer.policy = lambda x: (sizes.append(len(x)), real_policy(x))[1]
    _feed(trainer, _episode_msg(0, 0, 0, [1.0] * 65))
    assert trainer.train() == 1
    assert sizes == [65]  # 65 transitions with mini-batches of 64: one batch of 65, not 64 + 1


def test_ppo_learning_rate_anneals_linearly_over_the_budget():
    cfg = PPOConfig(hidden=(8,), steps_per_update=4, epochs=1, minibatch_size=4, lr=1e-3, lr_end_fraction=0.0)
    trainer = PPOTrainer((4,), 2, cfg, OnPolicyConfig(), total_steps=16)  # 4 updates in the budget
    assert trainer.total_updates == 4 and trainer.learning_rate() == pytest.approx(1e-3)
    for k in range(3):
        _feed(trainer, _episode_msg(0, k, k, [1.0] * 4))
        assert trainer.train() == 1
        assert trainer.metrics()["losses/lr"] == pytest.approx(1e-3 * (1 - k / 4))
    assert trainer.opt.param_groups[0]["lr"] == pytest.approx(1e-3 * 0.5)
    constant = PPOTrainer((4,), 2, PPOConfig(hidden=(8,), lr=1e-3), OnPolicyConfig(), total_steps=16)
    constant.updates = 3
    assert constant.learning_rate() == 1e-3


def test_ppo_orthogonal_init_starts_near_uniform_with_a_small_policy_head():
    cfg = PPOConfig(hidden=(16, 16), orthogonal_init=True, policy_head_gain=0.01)
    trainer = PPOTrainer((4,), 3, cfg, OnPolicyConfig())
    layers = [m for m in trainer.policy.modules() if isinstance(m, torch.nn.Linear)]
    w = layers[1].weight.detach()
    assert torch.allclose(w @ w.T, 2.0 * torch.eye(16), atol=1e-5)  # orthogonal rows, gain sqrt(2)
    assert all(float(m.bias.detach().abs().max()) == 0.0 for m in layers)
    assert float(layers[-1].weight.detach().norm(dim=1).max()) == pytest.approx(0.01, rel=1e-4)
    probs = torch.softmax(trainer.policy(torch.randn(64, 4)).detach(), dim=1)
    assert float((probs - 1 / 3).abs().max()) < 0.02
    value_head = [m for m in trainer.value.modules() if isinstance(m, torch.nn.Linear)][-1]
    assert float(value_head.weight.detach().norm()) == pytest.approx(1.0, rel=1e-4)
