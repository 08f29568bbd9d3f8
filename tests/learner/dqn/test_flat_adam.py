"""FlatAdam (learner/dqn/flat_adam.py) against torch.optim.Adam, and QNetworks' flat path against torch's Adam path."""

import numpy as np
import pytest
import torch

from lanebus.common.config import DQNConfig
from lanebus.learner.dqn.flat_adam import FlatAdam, flatten_parameters
from lanebus.learner.dqn.replay_buffer import Batch
from lanebus.learner.dqn.trainer import QNetworks
from lanebus.learner.resume import ResumeState


def _nets(seed=0):
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.ReLU(), torch.nn.Linear(7, 3))


def _loss(net, rng):
    x = torch.from_numpy(rng.standard_normal((9, 5)).astype(np.float32))
    return net(x).pow(2).mean()


def test_parameters_become_views_of_one_buffer():
    net = _nets()
    before = [p.detach().clone() for p in net.parameters()]
    flat = flatten_parameters(list(net.parameters()))
    assert flat.numel() == sum(p.numel() for p in before)
    for p, b in zip(net.parameters(), before):
        torch.testing.assert_close(p.detach(), b, rtol=0, atol=0)  # the values are kept
    flat.add_(1.0)  # one write to the buffer moves every parameter
    for p, b in zip(net.parameters(), before):
        torch.testing.assert_close(p.detach(), b + 1.0, rtol=0, atol=0)
    net.load_state_dict({k: torch.zeros_like(v) for k, v in net.state_dict().items()})  # loads copy in place
    assert float(flat.abs().sum()) == 0.0


@pytest.mark.parametrize("max_norm", [0.0, 0.05, 100.0])
def test_steps_follow_torchs_fused_adam(max_norm):
    """The same losses, autograd's gradients, 30 steps with a learning-rate change halfway: the same weights."""
    ours, theirs = _nets(), _nets()
    opt = FlatAdam(list(ours.parameters()), lr=0.01)
    ref = torch.optim.Adam(theirs.parameters(), lr=0.01, fused=True)
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    clipped = 0
    for step in range(30):
        if step == 15:
            opt.param_groups[0]["lr"] = ref.param_groups[0]["lr"] = 0.003
        opt.zero_grad()
        _loss(ours, rng_a).backward()
        ref.zero_grad()
        _loss(theirs, rng_b).backward()
        if max_norm > 0:
            norm = opt.clip_grad_norm(max_norm)
            ref_norm = float(torch.nn.utils.clip_grad_norm_(theirs.parameters(), max_norm))
            assert norm == pytest.approx(ref_norm, rel=1e-5)
            clipped += norm > max_norm
        opt.step()
        ref.step()
    assert (clipped >= 10) if max_norm == 0.05 else clipped == 0  # both branches of the clipping ran
    for a, b in zip(ours.parameters(), theirs.parameters()):
        torch.testing.assert_close(a.detach(), b.detach(), rtol=1e-5, atol=1e-6)


def test_state_dict_is_torchs_and_loads_both_ways():
    rng = np.random.default_rng(2)
    a, b = _nets(), _nets()
    opt = FlatAdam(list(a.parameters()), lr=0.01)
    ref = torch.optim.Adam(b.parameters(), lr=0.01, fused=True)
    for _ in range(5):
        seed = int(rng.integers(1 << 30))
        for net, o in ((a, opt), (b, ref)):
            o.zero_grad()
            _loss(net, np.random.default_rng(seed)).backward()
        opt.step()
        ref.step()
    ours, theirs = opt.state_dict(), ref.state_dict()
    assert ours["param_groups"] == theirs["param_groups"]
    assert ours["state"].keys() == theirs["state"].keys()
    for i in theirs["state"]:
        assert float(ours["state"][i]["step"]) == float(theirs["state"][i]["step"]) == 5.0
        for k in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(ours["state"][i][k], theirs["state"][i][k], rtol=1e-5, atol=1e-7)

    fresh = FlatAdam(list(_nets().parameters()), lr=0.5)  # torch's state into FlatAdam
    fresh.load_state_dict(theirs)
    assert float(fresh.step_count) == 5.0 and fresh.param_groups[0]["lr"] == 0.01
    torch.testing.assert_close(fresh.exp_avg, opt.exp_avg, rtol=1e-5, atol=1e-7)
    back = torch.optim.Adam(_nets().parameters(), lr=0.5, fused=True)  # and FlatAdam's into torch's
    back.load_state_dict(ours)
    assert back.state_dict()["param_groups"][0]["lr"] == 0.01

    empty = FlatAdam(list(_nets().parameters()), lr=0.01).state_dict()  # no step yet: no state, like torch's
    assert empty["state"] == torch.optim.Adam(_nets().parameters(), lr=0.01, fused=True).state_dict()["state"] == {}


def test_a_state_of_another_network_or_optimizer_is_refused_by_name():
    opt = FlatAdam(list(_nets().parameters()), lr=0.01)
    other = torch.optim.Adam(torch.nn.Linear(2, 2).parameters(), lr=0.01)
    with pytest.raises(ValueError, match="state for 2 parameters in 1 groups cannot load into FlatAdam over 4"):
        opt.load_state_dict(other.state_dict())
    decayed = torch.optim.Adam(_nets().parameters(), lr=0.01, weight_decay=0.1).state_dict()
    with pytest.raises(ValueError, match="weight_decay=0.1 cannot load into FlatAdam"):
        opt.load_state_dict(decayed)


def _batch(rng, n=32):
    return Batch(rng.standard_normal((n, 5, 5)).astype(np.float32), rng.integers(3, size=n),
                 (3 * rng.standard_normal(n)).astype(np.float32), rng.standard_normal((n, 5, 5)).astype(np.float32),
                 rng.random(n) < 0.3, np.full(n, 0.8, np.float32))


@pytest.mark.parametrize("dueling", [False, True])
def test_flat_updates_follow_torchs_adam_path(dueling):
    """Whole QNetworks updates (hand-written gradient, clipping that binds, Adam, a decaying learning rate,
    target refreshes): the flat path and torch.optim.Adam's stay together, and a resume state of either
    continues in the other."""
    cfg = DQNConfig(hidden=(64, 64), dueling=dueling, target_update_interval=3, max_grad_norm=0.4,
                    lr_end_fraction=0.1)
    flat, ref = QNetworks((5, 5), 3, cfg, seed=4, total_updates=20), QNetworks((5, 5), 3, cfg, seed=4, total_updates=20,
                                                                             flat=False)
    assert isinstance(flat.opt, FlatAdam) and isinstance(ref.opt, torch.optim.Adam)
    rng = np.random.default_rng(3)
    norms = []
    for _ in range(10):
        b = _batch(rng)
        got, want = flat.update(b), ref.update(b)
        for key in ("losses/td_loss", "losses/q_values", "losses/grad_norm"):
            assert got[key] == pytest.approx(want[key], rel=1e-4, abs=1e-6), key
        norms.append(got["losses/grad_norm"])
    assert max(norms) > 0.4 > min(norms)  # the clipping bound in some updates and not in others

    def moved(src, dst):
        state = ResumeState()
        state.add_module("q", src.q)
        state.add_module("q_target", src.q_target)
        state.add_optimizer("opt", src.opt)
        state.load_module("q", dst.q)
        state.load_module("q_target", dst.q_target)
        state.load_optimizer("opt", dst.opt)
        dst.updates = src.updates

    flat2, ref2 = (QNetworks((5, 5), 3, cfg, seed=9, total_updates=20),
                   QNetworks((5, 5), 3, cfg, seed=9, total_updates=20, flat=False))
    moved(ref, flat2)  # torch's Adam state continues in the flat path, and the other way round
    moved(flat, ref2)
    for _ in range(5):
        b = _batch(rng)
        outs = [n.update(b)["losses/td_loss"] for n in (flat, ref, flat2, ref2)]
        assert outs == pytest.approx([outs[1]] * 4, rel=1e-4)
    for nets in (flat, flat2, ref2):
        for a, b in zip(list(nets.q.parameters()) + list(nets.q_target.parameters()),
                        list(ref.q.parameters()) + list(ref.q_target.parameters())):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
