"""The actors' numpy networks (lanebus.common.numpy_networks) against the learners' torch ones: the same names,
shapes and parameter order, the same outputs, the same actions; and acting never imports torch."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from lanebus.actors.rollout.exploration import Constant
from lanebus.actors.rollout.policies import EpsilonGreedyPolicy, SoftmaxPolicy
from lanebus.common import perturbation
from lanebus.common.bus.weights import load_into, to_message
from lanebus.common.bus.wire import WireError
from lanebus.common.networks import mlp, policy_network, q_network
from lanebus.common.numpy_networks import NumpyNetwork, numpy_policy_network, numpy_q_network


def torch_forward(net, obs):
    with torch.no_grad():
        return net(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].numpy()


NETS = {  # name: (torch network, its numpy twin, observation shape)
    "lane-switch Q (MLP 256-256 on 5x5)": (lambda: q_network((5, 5), 3, (256, 256)),
                                           lambda: numpy_q_network((5, 5), 3, (256, 256)), (5, 5)),
    "dueling Q": (lambda: q_network((5, 5), 3, (256, 256), dueling=True),
                  lambda: numpy_q_network((5, 5), 3, (256, 256), dueling=True), (5, 5)),
    "dueling Q, one hidden layer": (lambda: q_network((4,), 2, (16,), dueling=True),
                                    lambda: numpy_q_network((4,), 2, (16,), dueling=True), (4,)),
    "policy on an occupancy grid (7x11x11)": (lambda: policy_network((7, 11, 11), 5, (64, 64)),
                                              lambda: numpy_policy_network((7, 11, 11), 5, (64, 64)), (7, 11, 11)),
    "no hidden layer": (lambda: mlp((4,), 2, ()), lambda: NumpyNetwork((4,), 2, ()), (4,)),
}


@pytest.mark.parametrize("name", list(NETS))
def test_the_numpy_twin_has_torchs_parameters_and_outputs_and_picks_the_same_actions(name):
    make_torch, make_numpy, shape = NETS[name]
    torch.manual_seed(0)
    net, twin = make_torch(), make_numpy()
    state = net.state_dict()
    assert [(k, tuple(v.shape)) for k, v in twin.state_dict().items()] == [(k, tuple(v.shape)) for k, v in
                                                                            state.items()]
    load_into(twin, to_message(state, version=1, algo="dqn"))  # what an actor does with a Weights message
    np.testing.assert_array_equal(twin.flat(), perturbation.flatten(net).numpy())  # ES's order
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, *shape)).astype(np.float32)
    ours = np.stack([twin(o) for o in obs])
    ref = np.stack([torch_forward(net, o) for o in obs])
    assert ours.dtype == np.float32 and ours.shape == ref.shape
    assert np.abs(ours - ref).max() <= 1e-5 * max(1.0, np.abs(ref).max())
    assert (ours.argmax(1) == ref.argmax(1)).mean() >= 0.999  # a flip only where two outputs tie to rounding


def test_a_flat_theta_and_a_checkpoints_tensors_load_as_into_torch():
    net, twin = q_network((5, 5), 3, (32,)), numpy_q_network((5, 5), 3, (32,))
    obs = np.ones((5, 5), np.float32)
    twin.load_state_dict(net.state_dict())  # torch tensors, as a checkpoint read with torch gives them
    np.testing.assert_allclose(twin(obs), torch_forward(net, obs), rtol=1e-5, atol=1e-6)
    theta = perturbation.flatten(net) + 0.5  # ES moves every parameter
    perturbation.load_flat(net, theta)
    twin.load_flat(theta.numpy())
    np.testing.assert_allclose(twin(obs), torch_forward(net, obs), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="theta has 3 entries"):
        twin.load_flat(np.zeros(3, np.float32))


def test_weights_of_another_network_are_refused_naming_the_tensor():
    twin = numpy_q_network((5, 5), 3, (32,))
    before = twin.flat()
    with pytest.raises(WireError, match=r"1.weight: shape \(64, 25\) != \(32, 25\)"):
        load_into(twin, to_message(q_network((5, 5), 3, (64,)).state_dict(), version=1, algo="dqn"))
    with pytest.raises(WireError, match="tensors"):
        load_into(twin, to_message(q_network((5, 5), 3, (32, 32)).state_dict(), version=1, algo="dqn"))
    np.testing.assert_array_equal(twin.flat(), before)  # nothing half-loaded


def test_policies_act_as_with_the_torch_forward_masks_included():
    torch.manual_seed(1)
    q, pi = q_network((5, 5), 3, (64, 64)), policy_network((5, 5), 3, (64, 64))
    eg = EpsilonGreedyPolicy(numpy_q_network((5, 5), 3, (64, 64)), 3, Constant(0.0))
    eg.net.load_state_dict(q.state_dict())
    greedy = SoftmaxPolicy(numpy_policy_network((5, 5), 3, (64, 64)), greedy=True)
    greedy.net.load_state_dict(pi.state_dict())
    rng = np.random.default_rng(1)
    for _ in range(300):
        obs = rng.normal(size=(5, 5)).astype(np.float32)
        mask = rng.random(3) < 0.7
        mask[rng.integers(3)] = True
        allowed_q = np.where(mask, torch_forward(q, obs), -np.inf)
        assert eg.greedy(obs, mask) == int(allowed_q.argmax())
        assert eg.select_action(obs)[0] == int(torch_forward(q, obs).argmax())
        logits = np.where(mask, torch_forward(pi, obs), -np.inf)
        action, logp = greedy.select_action(obs, mask)
        assert action == int(logits.argmax())
        assert logp == pytest.approx(float(torch.log_softmax(torch.from_numpy(logits), 0)[action]), abs=1e-5)


def test_sampled_actions_follow_the_softmax_and_never_a_masked_one():
    net = numpy_policy_network((2,), 3, ())
    net.load_state_dict({"1.weight": np.zeros((3, 2)), "1.bias": np.log([0.2, 0.3, 0.5])})
    pol = SoftmaxPolicy(net, seed=3)
    draws = [pol.select_action(np.zeros(2, np.float32)) for _ in range(20000)]
    share = np.bincount([a for a, _ in draws], minlength=3) / len(draws)
    np.testing.assert_allclose(share, [0.2, 0.3, 0.5], atol=0.015)
    assert {round(lp, 6) for _, lp in draws} == {round(float(np.log(p)), 6) for p in (0.2, 0.3, 0.5)}
    masked = [pol.select_action(np.zeros(2, np.float32), np.array([True, False, True]))[0] for _ in range(2000)]
    assert 1 not in masked and abs(np.mean(np.asarray(masked) == 2) - 0.5 / 0.7) < 0.04


def test_an_actor_and_an_evaluation_never_import_torch():
    code = ("import sys; import lanebus.actors.rollout.role, lanebus.actors.collect, lanebus.deploy.launch.launcher; "
            "from lanebus.actors.evaluation.evaluate import greedy_policy_from_checkpoint; "
            "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.')))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "[]", res.stdout + res.stderr
