"""env.mask_no_ops: lane changes toward a side with no lane are masked in the env, the actor's choices and
pieces, the learners' losses, and a forged or missing mask is dropped with a reason."""

import numpy as np
import pytest
import torch

from lanebus.actors.rollout.loop import Actor
from lanebus.actors.rollout.policies import EnvMasked, SoftmaxPolicy
from lanebus.common.bus.validation import RolloutLimits, check_rollout_contents
from lanebus.common.bus.wire import WireError, from_numpy, rollout_arrays
from lanebus.common.config import ConfigError, EnvConfig, OnPolicyConfig, PPOConfig, ReinforceConfig, RunConfig
from lanebus.common.envs.factory import action_mask, make_env
from lanebus.common.networks import policy_network
from lanebus.common.numpy_networks import numpy_policy_network
from lanebus.learner.policy_gradient.onpolicy import Freshness
from lanebus.learner.policy_gradient.ppo import PPOTrainer
from lanebus.learner.policy_gradient.reinforce import ReinforceTrainer


def _drive_to(env, lane: int, move: int) -> None:
    """Press ``move`` until the ego's target lane is ``lane`` and it has arrived."""
    for _ in range(12):
        ego = env.unwrapped.vehicle
        if ego.lane_index[2] == lane and ego.target_lane_index[2] == lane:
            return
        env.step(move)
    raise AssertionError(f"the ego did not reach lane {lane}")


@pytest.mark.parametrize("actions", ["lateral", "primitives"])
def test_the_mask_rules_out_lane_changes_off_the_road_and_nothing_else(actions):
    env = make_env(EnvConfig(actions=actions, cars=1), seed=0)
    names = env.unwrapped.action_type.actions
    lefts = [i for i, n in names.items() if n.startswith("LANE_LEFT")]
    rights = [i for i, n in names.items() if n.startswith("LANE_RIGHT")]
    env.reset(seed=3)
    _drive_to(env, 0, lefts[0])
    mask = action_mask(env)
    assert not mask[lefts].any() and mask[[i for i in names if i not in lefts]].all()
    _, _, _, _, info = env.step(int(env.unwrapped.action_type.actions_indexes["IDLE"]))
    assert np.array_equal(info["action_mask"].astype(bool), action_mask(env))  # the info carries the same
    _drive_to(env, 2, rights[0])
    mask = action_mask(env)
    assert not mask[rights].any() and mask[[i for i in names if i not in rights]].all()
    env.step(lefts[0])  # heading for the middle lane: both sides do something again
    assert action_mask(env).all()


def test_a_masked_softmax_policy_never_picks_a_ruled_out_action_and_reports_the_masked_log_prob():
    torch.manual_seed(0)
    net = policy_network((4,), 3, (8,))
    policy = SoftmaxPolicy(numpy_policy_network((4,), 3, (8,)), seed=0)
    policy.net.load_state_dict(net.state_dict())
    mask = np.array([False, True, True])
    logits = net(torch.ones(1, 4))[0].detach()
    allowed = torch.log_softmax(logits[1:], dim=0)
    for _ in range(200):
        action, logp = policy.select_action(np.ones(4, np.float32), mask)
        assert action in (1, 2)
        assert logp == pytest.approx(float(allowed[action - 1]), abs=1e-5)
    greedy = SoftmaxPolicy(policy.net, greedy=True)
    assert greedy.select_action(np.ones(4, np.float32), np.array([True, False, False]))[0] == 0


def _masked_pieces(n_pieces: int = 6, unroll: int = 8):
    env = make_env(EnvConfig(cars=8), seed=1)
    torch.manual_seed(1)
    policy = SoftmaxPolicy(numpy_policy_network(env.observation_space.shape, 3, (16,)), seed=1)
    policy.net.load_state_dict(policy_network(env.observation_space.shape, 3, (16,)).state_dict())
    sent = []
    actor = Actor(env, policy, sent.append, None, unroll=unroll, masked=True)
    while len(sent) < n_pieces:
        actor.step()
    return env, sent


def test_the_actor_sends_each_pieces_masks_and_acts_within_them():
    env, sent = _masked_pieces()
    limits = RolloutLimits(env.observation_space.shape, 3, 1, 8, 40, masks=True)
    saw_edge = False
    for msg in sent:
        arrays = rollout_arrays(msg)
        masks = arrays["action_masks"]
        assert masks.shape == (len(arrays["actions"]) + 1, 3) and masks.dtype == np.uint8
        assert masks[np.arange(len(arrays["actions"])), arrays["actions"]].all()
        saw_edge |= not masks.all()
        check_rollout_contents(msg, arrays, limits)  # well-formed: passes
    assert saw_edge, "no piece reached an outer lane"
    with pytest.raises(WireError) as err:  # a run that masks drops a piece without masks
        bare = type(sent[0])()
        bare.CopyFrom(sent[0])
        bare.ClearField("action_masks")
        check_rollout_contents(bare, rollout_arrays(bare), limits)
    assert err.value.kind == "bad_mask"


@pytest.mark.parametrize("forge", ["taken_action_ruled_out", "nothing_allowed", "not_0_1", "wrong_width"])
def test_forged_masks_are_dropped_with_a_reason(forge):
    env, sent = _masked_pieces(1)
    msg = sent[0]
    arrays = rollout_arrays(msg)
    masks = arrays["action_masks"].copy()
    if forge == "taken_action_ruled_out":
        masks[0, arrays["actions"][0]] = 0
    elif forge == "nothing_allowed":
        masks[1] = 0
    elif forge == "not_0_1":
        masks[0, 0] = 7
    else:
        masks = np.ones((len(masks), 4), np.uint8)
    msg.action_masks.CopyFrom(from_numpy(masks))
    with pytest.raises(WireError) as err:
        check_rollout_contents(msg, rollout_arrays(msg), RolloutLimits(env.observation_space.shape, 3, 1, 8, 40,
                                                                        masks=True))
    assert err.value.kind == "bad_mask"


def test_ppo_and_reinforce_score_actions_under_the_masks_they_were_chosen_with():
    env = make_env(EnvConfig(cars=8), seed=1)
    obs_shape = env.observation_space.shape
    ppo = PPOTrainer(obs_shape, 3, PPOConfig(hidden=(16,), steps_per_update=64, epochs=1, minibatch_size=1000),
                     OnPolicyConfig())
    # the actors' network is the learner's: its first ratios pi/mu are exactly 1 only if it masks as they did
    # (unmasked, a step with 'left' ruled out would give a ratio of about 2/3)
    actor_policy = SoftmaxPolicy(numpy_policy_network(obs_shape, 3, (16,)), seed=0)
    actor_policy.net.load_state_dict(ppo.policy.state_dict())
    sent = []
    actor = Actor(env, actor_policy, sent.append, None, unroll=8, masked=True)
    while sum(len(rollout_arrays(m)["actions"]) for m in sent) < 64:
        actor.step()
    for msg in sent:
        ppo.observe(msg, rollout_arrays(msg))
    assert ppo.train() == 1
    stats = ppo.last
    assert stats["losses/clipfrac"] == 0.0  # one full-batch step: every ratio starts at exactly 1
    assert np.isfinite([stats["losses/policy_loss"], stats["losses/entropy"], stats["losses/value_loss"]]).all()
    reinforce = ReinforceTrainer(obs_shape, 3, ReinforceConfig(hidden=(16,), episodes_per_update=1), OnPolicyConfig())
    sent = []
    actor_policy = SoftmaxPolicy(numpy_policy_network(obs_shape, 3, (16,)), seed=0)
    actor_policy.net.load_state_dict(reinforce.policy.state_dict())
    actor = Actor(env, actor_policy, sent.append, None, unroll=0, masked=True)
    while not sent:
        actor.step()
    reinforce.observe(sent[0], rollout_arrays(sent[0]))
    assert reinforce.train() == 1 and np.isfinite(reinforce.last["losses/entropy"])


def test_evaluation_plays_a_masked_policy_within_its_masks():
    env = make_env(EnvConfig(cars=8), seed=2)
    names = env.unwrapped.action_type.actions
    left = next(i for i, n in names.items() if n == "LANE_LEFT")

    class AlwaysLeftUnlessMasked:  # a 'learned' policy whose favourite action is left
        version = 0

        def select_action(self, obs, mask=None):
            return (left if mask is None or mask[left] else int(np.flatnonzero(mask)[0])), 0.0

    player = EnvMasked(AlwaysLeftUnlessMasked(), env)
    env.reset(seed=4)
    for _ in range(15):
        action, _ = player.select_action(None)
        assert action_mask(env)[action]
        env.step(action)


def test_mask_no_ops_names_itself_for_envs_and_algorithms_it_does_not_fit():
    with pytest.raises(ConfigError, match="env.mask_no_ops"):
        EnvConfig(id="CartPole-v1", mask_no_ops=True)
    with pytest.raises(ConfigError, match="env.mask_no_ops"):
        EnvConfig(variant="stock", mask_no_ops=True)
    with pytest.raises(ConfigError, match="env.mask_no_ops.*dqn"):
        RunConfig(algo="dqn", env=EnvConfig(mask_no_ops=True))
    assert RunConfig(algo="ppo", env=EnvConfig(mask_no_ops=True)).env.mask_no_ops


def test_freshness_keeps_the_masks_as_bools():
    _, sent = _masked_pieces(1)
    piece = Freshness(OnPolicyConfig()).admit(sent[0], rollout_arrays(sent[0]), 0)
    assert piece.masks.dtype == bool and piece.masks.shape == (len(piece) + 1, 3)
