"""The actor cuts real CartPole episodes into contiguous, gap-free pieces (sink: a list)."""

import numpy as np

from lanebus.actors.rollout.exploration import Constant, LinearDecay, apex_epsilon, epsilon_schedule
from lanebus.actors.rollout.loop import Actor
from lanebus.actors.rollout.policies import EpsilonGreedyPolicy, RandomPolicy
from lanebus.common.bus.wire import rollout_arrays
from lanebus.common.config import DQNConfig, EnvConfig
from lanebus.common.envs.factory import make_env
from lanebus.common.networks import q_network
from lanebus.common.numpy_networks import numpy_q_network


def test_pieces_cover_each_episode_exactly_once():
    env = make_env(EnvConfig(id="CartPole-v1"), seed=0)
    sent, episodes = [], []
    actor = Actor(env, RandomPolicy(2, seed=0), sent.append, None, actor_id=3, unroll=5,
                  on_episode=episodes.append)
    while len(episodes) < 3:
        actor.step()
    assert [m.seq for m in sent] == list(range(len(sent)))
    for ep in episodes:
        pieces = [m for m in sent if m.episode_id == ep.episode_id]
        arrays = [rollout_arrays(m) for m in pieces]
        assert sum(len(a["actions"]) for a in arrays) == ep.length
        assert [m.step_offset for m in pieces] == list(np.cumsum([0] + [len(a["actions"]) for a in arrays[:-1]]))
        for prev, nxt in zip(arrays, arrays[1:]):  # contiguous: a piece starts where the last one ended
            assert np.array_equal(prev["observations"][-1], nxt["observations"][0])
        assert all(len(a["actions"]) <= 5 for a in arrays)
        assert not any(m.terminated or m.truncated for m in pieces[:-1])
        assert pieces[-1].terminated and pieces[-1].episode_return == ep.episode_return
        assert np.isclose(sum(a["rewards"].sum() for a in arrays), ep.episode_return)
    assert all(m.actor_id == 3 for m in sent)


def test_whole_episode_pieces_with_unroll_zero():
    env = make_env(EnvConfig(id="CartPole-v1"), seed=1)
    sent = []
    actor = Actor(env, RandomPolicy(2, seed=1), sent.append, None, unroll=0)
    while not sent:
        actor.step()
    assert sent[0].terminated and sent[0].step_offset == 0 and len(rollout_arrays(sent[0])["actions"]) == actor.env_steps


def test_epsilon_greedy_log_probs_are_the_behaviour_probabilities():
    pol = EpsilonGreedyPolicy(numpy_q_network((4,), 2, (8,)), 2, Constant(0.5), seed=0)
    greedy = pol.greedy(np.zeros(4, np.float32))
    for _ in range(20):
        a, logp = pol.select_action(np.zeros(4, np.float32))
        assert np.isclose(np.exp(logp), 0.75 if a == greedy else 0.25)


def test_apex_spread_and_single_actor_decay():
    eps = [apex_epsilon(i, 4) for i in range(4)]
    assert eps[0] == 0.4 and np.isclose(eps[-1], 0.4 ** 8) and eps == sorted(eps, reverse=True)
    single = epsilon_schedule(0, 1, DQNConfig(epsilon_start=1.0, epsilon_final=0.1, exploration_fraction=0.5), 100)
    assert isinstance(single, LinearDecay) and single(0) == 1.0 and np.isclose(single(25), 0.55) and single(80) == 0.1
    assert epsilon_schedule(2, 3, DQNConfig(exploration="apex"), 100)(0) == apex_epsilon(2, 3)
    # 'auto': few actors all decay (Ape-X's spread on 2 actors would be a constant 0.4 and 0.0007)
    for i in range(2):
        few = epsilon_schedule(i, 2, DQNConfig(), 1000)
        assert isinstance(few, LinearDecay) and few(0) == 1.0 and few(1000) == 0.05
    assert epsilon_schedule(9, 10, DQNConfig(), 1000)(0) == apex_epsilon(9, 10)


def test_new_weights_are_reported_once_at_a_piece_start_and_step_time_is_accounted():
    from lanebus.common.bus.weights import to_message

    env = make_env(EnvConfig(id="CartPole-v1"), seed=2)
    net = q_network((4,), 2, (8,))
    held = {"msg": to_message(net.state_dict(), 3, "dqn")}

    class Source:
        def latest(self):
            return held["msg"]

    loaded = []
    actor = Actor(env, EpsilonGreedyPolicy(numpy_q_network((4,), 2, (8,)), 2, Constant(0.0)), lambda m: None, Source(),
                  unroll=4, on_weights=loaded.append)
    for _ in range(6):
        actor.step()
    held["msg"] = to_message(net.state_dict(), 4, "dqn")  # arrives mid-piece: acts from the next piece on
    while not actor.at_piece_start:
        actor.step()
        assert [int(m.version) for m in loaded] == [3]
    actor.step()
    assert [int(m.version) for m in loaded] == [3, 4] and actor.policy.version == 4
    assert actor.env_s > 0 and actor.policy_s > 0 and actor.send_s > 0


def _weights(net, version: int, **request):
    from lanebus.common.bus.weights import to_message

    msg = to_message(net.state_dict(), version, "dqn")
    for field, value in request.items():
        setattr(msg, field, value)
    return msg


def test_a_selection_request_is_played_greedily_with_its_weights_on_its_seeds():
    import torch

    env = make_env(EnvConfig(id="CartPole-v1"), seed=0)
    torch.manual_seed(0)
    scored, newer = q_network((4,), 2, (8,)), q_network((4,), 2, (8,))

    class Source:  # the newest weights are a later version than the request's
        def latest(self):
            return _weights(newer, 9)

    requests = [_weights(scored, 7, score_actor=0, score_episodes=2, score_seed=500)]
    policy = EpsilonGreedyPolicy(numpy_q_network((4,), 2, (8,)), 2, Constant(1.0), seed=0)  # eps 1: all random
    sent = []
    actor = Actor(env, policy, sent.append, Source(), unroll=0, scoring=lambda: requests.pop() if requests else None)
    while len(sent) < 5:
        actor.step()
    ordinary, first, second, after = sent[0], sent[1], sent[2], sent[3]
    assert ordinary.score_episode == 0 and ordinary.policy_version == 9
    assert [first.score_episode, second.score_episode] == [1, 2] and after.score_episode == 0
    assert first.policy_version == second.policy_version == 7 and after.policy_version == 9
    assert actor.scorings == 1
    for msg, seed in ((first, 500), (second, 501)):  # what the learner's greedy_return plays on that seed
        from lanebus.learner.selection import greedy_return

        assert msg.episode_return == greedy_return(make_env(EnvConfig(id="CartPole-v1")), scored, seed)
        assert (rollout_arrays(msg)["log_probs"] == 0.0).all()
    # the episode after a scoring is not the one a reset with seed 502 would begin
    assert not np.array_equal(rollout_arrays(after)["observations"][0],
                              make_env(EnvConfig(id="CartPole-v1")).reset(seed=502)[0])
