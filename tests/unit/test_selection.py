import torch

from common.config import EnvConfig, EvalConfig
from common.envs import make_env
from common.networks import q_network
from learner.selection import BestWeights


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


def test_selection_is_on_by_default_and_off_with_zero():
    assert EvalConfig().select_every == 1000 and EvalConfig().select_episodes == 5
    sel = BestWeights(make_env(EnvConfig(id="CartPole-v1")), EvalConfig(select_every=0))
    assert not sel.maybe_score(10**6, q_network((4,), 2, (4,)), force=True) and sel.best_state is None
    assert sel.metrics() == {}
