"""The actors' numpy forward of one observation (lanebus.common.networks.OneObservation) against torch's."""

import numpy as np
import pytest
import torch
from torch import nn

from lanebus.actors.rollout.exploration import Constant
from lanebus.actors.rollout.policies import EpsilonGreedyPolicy, SoftmaxPolicy
from lanebus.common import perturbation
from lanebus.common.networks import OneObservation, mlp, policy_network, q_network


def torch_forward(net, obs):
    with torch.no_grad():
        return net(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].numpy()


NETS = {
    "lane-switch Q (MLP 256-256 on 5x5)": lambda: q_network((5, 5), 3, (256, 256)),
    "dueling Q": lambda: q_network((5, 5), 3, (256, 256), dueling=True),
    "policy on an occupancy grid (7x11x11)": lambda: policy_network((7, 11, 11), 5, (64, 64)),
    "no hidden layer": lambda: mlp((4,), 2, ()),
}


@pytest.mark.parametrize("name", list(NETS))
def test_numpy_forward_equals_torch_and_picks_the_same_actions(name):
    torch.manual_seed(0)
    net = NETS[name]()
    forward = OneObservation(net)
    assert forward.plan is not None  # this network runs in numpy, not through the fallback
    shape = {"policy on an occupancy grid (7x11x11)": (7, 11, 11), "no hidden layer": (4,)}.get(name, (5, 5))
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, *shape)).astype(np.float32)
    ours = np.stack([forward(o) for o in obs])
    ref = np.stack([torch_forward(net, o) for o in obs])
    assert ours.dtype == np.float32 and ours.shape == ref.shape
    assert np.abs(ours - ref).max() <= 1e-5 * max(1.0, np.abs(ref).max())
    assert (ours.argmax(1) == ref.argmax(1)).mean() >= 0.999  # a flip only where two outputs tie to rounding


def test_weights_loaded_any_way_are_seen_at_the_next_call():
    net = q_network((5, 5), 3, (32,))
    forward = OneObservation(net)
    obs = np.ones((5, 5), np.float32)
    other = q_network((5, 5), 3, (32,))
    net.load_state_dict(other.state_dict())  # in place: what an actor's load does
    np.testing.assert_allclose(forward(obs), torch_forward(other, obs), rtol=1e-5, atol=1e-6)
    theta = perturbation.flatten(net) + 0.5  # ES replaces every parameter's storage (vector_to_parameters)
    perturbation.load_flat(net, theta)
    np.testing.assert_allclose(forward(obs), torch_forward(net, obs), rtol=1e-5, atol=1e-5)
    assert not np.allclose(forward(obs), torch_forward(other, obs), atol=1e-3)


def test_a_network_it_does_not_know_runs_through_torch():
    net = nn.Sequential(nn.Flatten(), nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, 2))
    forward = OneObservation(net)
    assert forward.plan is None
    obs = np.arange(4, dtype=np.float32)
    np.testing.assert_array_equal(forward(obs), torch_forward(net, obs))


def test_policies_act_as_with_the_torch_forward_masks_included():
    torch.manual_seed(1)
    q = q_network((5, 5), 3, (64, 64))
    eg = EpsilonGreedyPolicy(q, 3, Constant(0.0))
    pi = SoftmaxPolicy(policy_network((5, 5), 3, (64, 64)), greedy=True)
    rng = np.random.default_rng(1)
    for _ in range(300):
        obs = rng.normal(size=(5, 5)).astype(np.float32)
        mask = rng.random(3) < 0.7
        mask[rng.integers(3)] = True
        allowed_q = np.where(mask, torch_forward(q, obs), -np.inf)
        assert eg.greedy(obs, mask) == int(allowed_q.argmax())
        assert eg.select_action(obs)[0] == int(torch_forward(q, obs).argmax())
        logits = np.where(mask, torch_forward(pi.net, obs), -np.inf)
        action, logp = pi.select_action(obs, mask)
        assert action == int(logits.argmax())
        assert logp == pytest.approx(float(torch.log_softmax(torch.from_numpy(logits), 0)[action]), abs=1e-5)
