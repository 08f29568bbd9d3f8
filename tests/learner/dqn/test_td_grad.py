"""The hand-written TD gradient (learner/dqn/td_grad.py) against autograd on the same networks and batches."""

import copy

import numpy as np
import pytest
import torch

from lanebus.common.config import DQNConfig
from lanebus.common.networks import q_network
from lanebus.learner.dqn.replay_buffer import Batch
from lanebus.learner.dqn.td_grad import TDGradient, layers_of
from lanebus.learner.dqn.trainer import QNetworks, clip_grad_norm, td_loss, td_target


def _batch(rng, n=32, obs_shape=(5, 5), n_actions=3) -> Batch:
    return Batch(rng.standard_normal((n, *obs_shape)).astype(np.float32), rng.integers(n_actions, size=n),
                 (3 * rng.standard_normal(n)).astype(np.float32),  # large enough that Huber's both branches occur
                 rng.standard_normal((n, *obs_shape)).astype(np.float32), rng.random(n) < 0.3,
                 (0.8 ** rng.integers(1, 4, size=n)).astype(np.float32))  # n-step discounts gamma^k


def _tensors(b: Batch):
    return (torch.from_numpy(b.obs), torch.from_numpy(b.actions), torch.from_numpy(b.rewards),
            torch.from_numpy(b.next_obs), torch.from_numpy(b.terminated), torch.from_numpy(b.discounts))


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("loss", ["huber", "mse"])
@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("hidden", [(64, 32), (16,)])
def test_gradient_and_loss_equal_autograds(dueling, loss, double, hidden):
    torch.manual_seed(0)
    q = q_network((5, 5), 3, hidden, dueling)
    with torch.no_grad():  # a target network different from the online one
        q_target = copy.deepcopy(q).requires_grad_(False)
        for p in q_target.parameters():
            p.add_(0.1 * torch.randn_like(p))
    obs, actions, rewards, next_obs, terminated, discounts = _tensors(_batch(np.random.default_rng(1)))

    q_values = q(obs)
    with torch.no_grad():
        target = td_target(rewards, q_target(next_obs), terminated, discounts, q(next_obs) if double else None)
    ref_loss = td_loss(q_values, actions, target, loss)
    ref_loss.backward()
    ref_grads = [p.grad.clone() for p in q.parameters()]
    for p in q.parameters():
        p.grad = None

    grad = TDGradient(q, q_target, loss)
    next_target = torch.from_numpy(grad.target.forward(next_obs))
    next_online = torch.from_numpy(grad.online.forward(next_obs)) if double else None
    got_target = td_target(rewards, next_target, terminated, discounts, next_online)
    torch.testing.assert_close(got_target, target)  # the hand-written forward passes give autograd's target
    got_q_values, got_chosen = grad(obs, actions, got_target)
    torch.testing.assert_close(got_chosen, got_q_values.gather(1, actions.unsqueeze(1)).squeeze(1))
    got_loss, got_q = td_loss(got_q_values, actions, got_target, loss), got_q_values.mean()
    assert float(got_loss) == pytest.approx(float(ref_loss.detach()), rel=1e-6)
    assert float(got_q) == pytest.approx(float(q_values.detach().mean()), rel=1e-5, abs=1e-7)
    for (name, p), ref in zip(q.named_parameters(), ref_grads):
        assert p.grad.abs().max() > 0, name
        torch.testing.assert_close(p.grad, ref, rtol=1e-5, atol=1e-7, msg=lambda m: f"{name}: {m}")


@pytest.mark.parametrize("dueling", [False, True])
def test_updates_follow_the_autograd_path(dueling):
    """Whole QNetworks updates (clipping, fused Adam, target refreshes) by both paths stay together."""
    cfg = DQNConfig(hidden=(64, 64), dueling=dueling, target_update_interval=3, max_grad_norm=1.0)
    manual, auto = QNetworks((5, 5), 3, cfg, seed=4), QNetworks((5, 5), 3, cfg, seed=4, manual_grad=False)
    assert manual.td_grad is not None and auto.td_grad is None
    rng = np.random.default_rng(2)
    for _ in range(8):
        b = _batch(rng)
        got, ref = manual.update(b), auto.update(b)
        for key in ("losses/td_loss", "losses/q_values", "losses/grad_norm"):
            assert got[key] == pytest.approx(ref[key], rel=1e-4, abs=1e-6), key
    for a, b in zip(list(manual.q.parameters()) + list(manual.q_target.parameters()),
                    list(auto.q.parameters()) + list(auto.q_target.parameters())):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_other_networks_use_autograd():
    net = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2))
    assert layers_of(net) is None
    with pytest.raises(ValueError, match="supports the MLP and dueling"):
        TDGradient(net, copy.deepcopy(net), "huber")
    with pytest.raises(ValueError, match="loss='l1' is not valid"):
        TDGradient(q_network((4,), 2, (8,)), q_network((4,), 2, (8,)), "l1")


def test_clip_grad_norm_is_torchs():
    torch.manual_seed(3)
    a, b = torch.nn.Linear(5, 4), torch.nn.Linear(5, 4)
    b.load_state_dict(a.state_dict())
    a(torch.randn(7, 5)).pow(2).sum().backward()
    for pa, pb in zip(a.parameters(), b.parameters()):
        pb.grad = pa.grad.clone()
    ours = clip_grad_norm(list(a.parameters()), 0.5)
    theirs = torch.nn.utils.clip_grad_norm_(b.parameters(), 0.5)
    assert float(ours) == pytest.approx(float(theirs), rel=1e-6) and float(ours) > 0.5
    for pa, pb in zip(a.parameters(), b.parameters()):
        torch.testing.assert_close(pa.grad, pb.grad)


@pytest.mark.parametrize("dueling,double", [(False, False), (True, False), (False, True)])
def test_update_many_takes_the_steps_update_takes_one_by_one(dueling, double):
    """Steps handed over together (one target forward per run between refreshes, stats only for the last)
    end where the same steps one at a time end, across target refreshes, and report the last step's stats."""
    cfg = DQNConfig(hidden=(64, 64), dueling=dueling, double=double, target_update_interval=3, max_grad_norm=1.0)
    together, alone = QNetworks((5, 5), 3, cfg, seed=4), QNetworks((5, 5), 3, cfg, seed=4)
    rng = np.random.default_rng(5)
    for size in (1, 2, 7, 4):  # runs that start at every offset from a refresh and cross up to two
        batches = [_batch(rng) for _ in range(size)]
        got = together.update_many(batches)
        for b in batches:
            ref = alone.update(b)
        assert together.updates == alone.updates
        assert set(got) == {"losses/td_loss", "losses/q_values", "losses/grad_norm"}
        for key, value in ref.items():
            assert got[key] == pytest.approx(value, rel=1e-5, abs=1e-7), key
    for a, b in zip(list(together.q.parameters()) + list(together.q_target.parameters()),
                    list(alone.q.parameters()) + list(alone.q_target.parameters())):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_trainer_draws_the_batches_and_bumps_the_versions_of_one_by_one():
    """DQNTrainer.train hands uniform replay's batches over together: the same draws, weights and versions
    as drawing and stepping one at a time."""
    from lanebus.learner.dqn.trainer import DQNTrainer

    cfg = DQNConfig(hidden=(32,), learning_starts=10, target_update_interval=7, weights_every=5)
    trainer = DQNTrainer((5, 5), 3, cfg, seed=3)
    ref = QNetworks((5, 5), 3, cfg, seed=3)
    ref_rng, version = np.random.default_rng(3), 0
    rng = np.random.default_rng(9)
    for piece in range(12):
        obs = rng.standard_normal((9, 5, 5)).astype(np.float32)
        arrays = {"observations": obs, "actions": rng.integers(3, size=8), "rewards": rng.standard_normal(8).astype(np.float32)}
        trainer.replay.add_rollout(arrays["observations"], arrays["actions"], arrays["rewards"], piece % 4 == 3)
        trainer.inserted += 8
        before = trainer.updates
        done = trainer.train(max_updates=6)
        for _ in range(done):
            ref.update(trainer.replay.sample(cfg.batch_size, ref_rng))
            version += ref.updates % cfg.weights_every == 0
        assert trainer.updates == ref.updates == before + done and trainer.version == version
    assert trainer.updates > 40 and version >= 8
    for a, b in zip(trainer.nets.q.parameters(), ref.q.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_the_numpy_views_follow_a_parameter_whose_memory_moved():
    """Loads in place and ``p.data = ...`` (ES's vector_to_parameters) are both seen by the next forward."""
    torch.manual_seed(1)
    q = q_network((5, 5), 3, (16,))
    layers = layers_of(q)
    x = np.random.default_rng(0).standard_normal((4, 5, 5)).astype(np.float32)
    np.testing.assert_allclose(layers.forward(x), q(torch.from_numpy(x)).detach().numpy(), rtol=1e-5, atol=1e-6)
    with torch.no_grad():
        q[1].weight.mul_(2.0)  # in place
    np.testing.assert_allclose(layers.forward(x), q(torch.from_numpy(x)).detach().numpy(), rtol=1e-5, atol=1e-6)
    torch.nn.utils.vector_to_parameters(torch.randn(sum(p.numel() for p in q.parameters())), q.parameters())
    np.testing.assert_allclose(layers.forward(x), q(torch.from_numpy(x)).detach().numpy(), rtol=1e-5, atol=1e-6)
