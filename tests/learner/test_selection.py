import torch

from lanebus.common.config import EnvConfig, EvalConfig
from lanebus.common.envs.factory import make_env
from lanebus.common.networks import q_network
from lanebus.learner.selection import BestWeights


def _linear(weights_right: list[float]) -> torch.nn.Module:
    """Q(x, left) = 0, Q(x, right) = w . x on CartPole's (x, x_dot, theta, theta_dot)."""
    net = q_network((4,), 2, ())
    with torch.no_grad():
        net[-1].weight.zero_()
        net[-1].bias.zero_()
        net[-1].weight[1] = torch.tensor(weights_right)
        net[-1].bias[0] = 1e-3  # ties go left
    return net


def test_the_checkpoint_keeps_the_best_scoring_weights_not_the_last():
    sel = BestWeights(make_env(EnvConfig(id="CartPole-v1")), EvalConfig(select_every=10, select_episodes=2))
    always_left = _linear([0.0, 0.0, 0.0, 0.0])
    balancer = _linear([0.0, 0.0, 1.0, 1.0])  # push toward the side the pole falls to
    assert not sel.maybe_score(5, always_left)  # not due yet
    assert sel.maybe_score(10, always_left)
    left_score = sel.best_score
    assert sel.maybe_score(20, balancer) and sel.best_score > left_score + 50
    assert not sel.maybe_score(30, always_left)  # a later, worse policy does not replace it
    assert all(torch.equal(sel.best_state[k], v) for k, v in balancer.state_dict().items())
    assert sel.metrics()["select/scores"] == 3 and sel.metrics()["select/best_updates"] == 20


def test_of_equal_scores_the_later_weights_are_kept():
    """Capped returns tie often (CartPole's 500): the later of two equal scorings has trained longer."""
    sel = BestWeights(make_env(EnvConfig(id="CartPole-v1")), EvalConfig(select_every=10, select_episodes=1))
    early, late = {"w": torch.zeros(2)}, {"w": torch.ones(2)}
    assert sel.offer(500.0, 10, early) and sel.offer(500.0, 20, late)
    assert not sel.offer(499.0, 30, {"w": torch.full((2,), 2.0)})
    assert sel.best_updates == 20 and torch.equal(sel.best_state["w"], late["w"])


def test_selection_is_on_by_default_and_off_with_zero():
    assert EvalConfig().select_every == 1000 and EvalConfig().select_episodes == 5
    sel = BestWeights(make_env(EnvConfig(id="CartPole-v1")), EvalConfig(select_every=0))
    assert not sel.maybe_score(10**6, q_network((4,), 2, (4,)), force=True) and sel.best_state is None
    assert sel.metrics() == {}


def test_actor_scores_one_request_at_a_time_and_only_what_was_asked():
    from types import SimpleNamespace

    from lanebus.common.config import EvalConfig
    from lanebus.learner.selection import ActorScores, BestWeights

    cfg = EvalConfig(select_every=100, select_episodes=2)
    best = BestWeights(None, cfg)
    scores = ActorScores(cfg, best)
    state = {"w": torch.ones(2)}

    def piece(actor, version, k, ret, end=True):
        return SimpleNamespace(actor_id=actor, policy_version=version, score_episode=k, episode_return=ret,
                               terminated=False, truncated=end)

    assert scores.request(50, 1, state, [0, 1]) is None  # not due yet
    assert scores.request(100, 2, state, [1, 0]) == {"score_actor": 0, "score_episodes": 2, "score_seed": 20_000}
    state["w"].add_(1.0)  # the learner trains on: the request keeps the weights it was made with
    assert scores.request(300, 3, state, [0, 1]) is None  # one open at a time
    assert not scores.observe(piece(0, 2, 1, 10.0, end=False))  # not an episode's last piece
    assert not scores.observe(piece(1, 2, 1, 99.0))  # the other actor: not asked
    assert not scores.observe(piece(0, 1, 1, 99.0))  # another version
    assert not scores.observe(piece(0, 2, 3, 99.0))  # out of range
    assert not scores.observe(piece(0, 2, 1, 10.0))
    assert not scores.observe(piece(0, 2, 1, 12.0))  # a duplicate
    assert scores.observe(piece(0, 2, 2, 20.0))  # done: the first score is the best
    assert best.best_score == 15.0 and best.best_updates == 100 and torch.equal(best.best_state["w"], torch.ones(2))
    assert scores.metrics()["select/ignored"] == 4 and scores.metrics()["select/open"] == 0
    # the next goes to the other actor; one not answered within 3 * select_every updates is abandoned
    assert scores.request(200, 4, state, [0, 1])["score_actor"] == 1
    assert scores.request(501, 9, state, [0, 1]) is not None
    assert scores.metrics()["select/abandoned"] == 1 and scores.metrics()["select/requested"] == 3


def test_at_the_budget_the_learner_plays_the_open_request_and_later_pieces_change_nothing():
    """The checkpoint is written at the budget: a request still open then is finished by the learner, on the
    weights it was asked with, so the best kept is the best of every scoring asked for."""
    from types import SimpleNamespace

    from lanebus.learner.selection import SELECTION_SEED, ActorScores, greedy_return

    env = make_env(EnvConfig(id="CartPole-v1"))
    cfg = EvalConfig(select_every=10, select_episodes=2)
    best = BestWeights(env, cfg)
    scores = ActorScores(cfg, best)
    always_left, balancer = _linear([0.0, 0.0, 0.0, 0.0]), _linear([0.0, 0.0, 1.0, 1.0])
    assert scores.request(10, 1, always_left.state_dict(), [0]) is not None
    assert scores.observe(SimpleNamespace(actor_id=0, policy_version=1, score_episode=1, episode_return=9.0,
                                          terminated=True, truncated=False)) is False  # 1 of 2 back
    acting = _linear([0.0, 0.0, 0.0, 0.0])
    with torch.no_grad():
        acting[-1].weight.copy_(balancer[-1].weight)  # the learner trained on since the request
    acting_before = {k: v.clone() for k, v in acting.state_dict().items()}
    assert best.best_state is None
    assert scores.close(acting)  # the learner plays episode 2 with the request's weights: always-left
    expected = (9.0 + greedy_return(env, always_left, SELECTION_SEED + 1)) / 2
    assert best.best_score == expected and best.best_updates == 10
    assert all(torch.equal(acting.state_dict()[k], v) for k, v in acting_before.items())  # left as it was
    assert scores.request(30, 3, balancer.state_dict(), [0]) is None  # closed: no new requests
    assert not scores.observe(SimpleNamespace(actor_id=0, policy_version=1, score_episode=2, episode_return=500.0,
                                              terminated=False, truncated=True))
    m = scores.metrics()
    assert m["select/late"] == 1 and m["select/closed_by_learner"] == 1 and m["select/ignored"] == 0
    assert best.best_score == expected
    assert not ActorScores(cfg, BestWeights(env, cfg)).close(acting)  # nothing open: nothing to play
