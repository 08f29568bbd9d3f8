"""The TD loss's gradient written out by hand for lanebus's Q-networks, without autograd.

On the lane-switch network (an MLP 256-256 over 25 numbers, batches of 32) an update does little
arithmetic, and autograd's graph, its engine and ``nn.Module`` calls took a third of its time
(``bench/learner_throughput.py``). For the two shapes :func:`common.networks.q_network` builds, the
backward pass is short enough to write down; :class:`TDGradient` does it with the same torch kernels
(``addmm``/``mm``/``sum``) into each parameter's ``.grad``, then the optimizer steps as usual.

Shapes, with h_0 = x flattened, z_i = h_i W_i^T + b_i and h_{i+1} = relu(z_i) for the trunk:

    MLP:      Q = h_k W^T + b
    dueling:  Q = V + A - mean_a A,  V = h_k W_v^T + b_v,  A = h_k W_a^T + b_a

and with g = dL/dQ (the loss's derivative at the chosen actions, zero elsewhere):

    MLP head:      dW = g^T h_k,  db = sum_batch g,  dh_k = g W
    dueling heads: g_V = sum_a g,  g_A = g - mean_a g,  dh_k = g_V W_v + g_A W_a  (and dW, db as above)
    trunk layer i: dz = dh_{i+1} * [h_{i+1} > 0],  dW_i = dz^T h_i,  db_i = sum_batch dz,  dh_i = dz W_i

Huber (smooth L1, beta 1): dL/dQ(x, a) = clamp(Q - target, -1, 1) / B; MSE: 2 (Q - target) / B; with
prioritized replay's importance weights w, each sample's term times its w.
``tests/unit/test_td_grad.py`` checks the gradients, the loss and whole updates against autograd.
"""

from __future__ import annotations

import torch
from torch import nn

from common.networks import DuelingQ

__all__ = ["Layers", "layers_of", "TDGradient"]


class Layers:
    """A supported Q-network seen as its trunk's Linear layers (each followed by ReLU) and its head(s)."""

    def __init__(self, trunk: list[nn.Linear], head: nn.Linear | None = None,
                 value: nn.Linear | None = None, advantage: nn.Linear | None = None):
        self.trunk, self.head, self.value, self.advantage = trunk, head, value, advantage

    @torch.no_grad()
    def forward(self, x: torch.Tensor, keep: list[torch.Tensor] | None = None) -> torch.Tensor:
        """Q(x, .); with ``keep``, every trunk activation h_0..h_k is appended to it."""
        h = x.reshape(len(x), -1)
        if keep is not None:
            keep.append(h)
        for layer in self.trunk:
            h = torch.addmm(layer.bias, h, layer.weight.t()).relu_()
            if keep is not None:
                keep.append(h)
        if self.head is not None:
            return torch.addmm(self.head.bias, h, self.head.weight.t())
        v = torch.addmm(self.value.bias, h, self.value.weight.t())
        a = torch.addmm(self.advantage.bias, h, self.advantage.weight.t())
        return a.sub_(a.mean(dim=1, keepdim=True)).add_(v)

    @torch.no_grad()
    def backward(self, g: torch.Tensor, acts: list[torch.Tensor]) -> None:
        """Write dL/dtheta into each parameter's ``.grad`` from g = dL/dQ and the kept activations."""
        h = acts[-1]
        if self.head is not None:
            torch.mm(g.t(), h, out=self.head.weight.grad)
            torch.sum(g, 0, out=self.head.bias.grad)
            dh = g @ self.head.weight
        else:
            gv = g.sum(dim=1, keepdim=True)
            ga = g - g.mean(dim=1, keepdim=True)
            torch.mm(gv.t(), h, out=self.value.weight.grad)
            torch.sum(gv, 0, out=self.value.bias.grad)
            torch.mm(ga.t(), h, out=self.advantage.weight.grad)
            torch.sum(ga, 0, out=self.advantage.bias.grad)
            dh = torch.addmm(gv @ self.value.weight, ga, self.advantage.weight)
        for i in range(len(self.trunk) - 1, -1, -1):
            layer = self.trunk[i]
            dz = torch.ops.aten.threshold_backward(dh, acts[i + 1], 0.0)  # dh * [h > 0], ReLU's own backward
            torch.mm(dz.t(), acts[i], out=layer.weight.grad)
            torch.sum(dz, 0, out=layer.bias.grad)
            if i > 0:
                dh = dz @ layer.weight


def _mlp_linears(seq: nn.Module) -> list[nn.Linear] | None:
    """The Linear layers of Flatten, (Linear, ReLU)*, Linear, or None for any other module."""
    if not isinstance(seq, nn.Sequential):
        return None
    mods = [m for m in seq if not isinstance(m, nn.Flatten)]
    if not mods or len(mods) % 2 == 0 or any(isinstance(m, nn.Flatten) for m in list(seq)[1:]):
        return None
    linears = mods[0::2]
    if not all(type(m) is nn.Linear for m in linears) or not all(type(m) is nn.ReLU for m in mods[1::2]):
        return None
    return linears


def layers_of(net: nn.Module) -> Layers | None:
    """The :class:`Layers` of an MLP or dueling network from :func:`common.networks.q_network`; None
    for any other network (the caller then uses autograd)."""
    if isinstance(net, DuelingQ):
        trunk = _mlp_linears(net.trunk)
        return None if trunk is None else Layers(trunk, value=net.value, advantage=net.advantage)
    linears = _mlp_linears(net)
    return None if linears is None else Layers(linears[:-1], head=linears[-1])


class TDGradient:
    """Writes the TD loss's gradient into the online network's ``.grad`` (the target and the loss's value are
    ``learner.dqn.td_target`` on :meth:`next_q`, and ``chosen_td_loss`` on the chosen Q-values a call returns).

    ``q`` and ``q_target`` are the online and target networks; they must have the shape
    :func:`layers_of` supports. The gradient goes into ``grads`` (one tensor per parameter of ``q``, in
    its order: :class:`learner.flat_adam.FlatAdam`'s views of its flat buffer), allocated here if not given.
    """

    def __init__(self, q: nn.Module, q_target: nn.Module, loss: str, grads: list[torch.Tensor] | None = None):
        if loss not in ("huber", "mse"):
            raise ValueError(f"loss={loss!r} is not valid; choose one of ['huber', 'mse']")
        self.online, self.target = layers_of(q), layers_of(q_target)
        if self.online is None or self.target is None:
            raise ValueError("TDGradient supports the MLP and dueling networks of common.networks.q_network")
        self.loss = loss
        self.params = list(q.parameters())
        self.grads = [torch.zeros_like(p) for p in self.params] if grads is None else list(grads)

    @torch.no_grad()
    def next_q(self, next_obs: torch.Tensor, double: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Q(x', .; theta_old), and Q(x', .; theta) for Double DQN: the inputs of ``td_target``."""
        return self.target.forward(next_obs), self.online.forward(next_obs) if double else None

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor, actions: torch.Tensor, target: torch.Tensor,
                 weights: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Q(x, .; theta) of the batch and Q(x, a; theta) at its actions (``learner.dqn.chosen_td_loss``'s
        input); the TD loss's gradient toward ``target`` (each sample's term times its importance weight,
        prioritized replay) is left in the parameters' ``.grad``."""
        acts: list[torch.Tensor] = []
        q = self.online.forward(obs, keep=acts)
        index = actions.long().view(-1, 1)
        chosen = q.gather(1, index).squeeze_(1)
        diff = chosen - target
        n = len(actions)
        grad = diff.clamp_(-1.0, 1.0).div_(n) if self.loss == "huber" else diff.mul_(2.0 / n)
        g = torch.zeros_like(q).scatter_(1, index, (grad if weights is None else grad.mul_(weights)).unsqueeze_(1))
        for p, buf in zip(self.params, self.grads):
            if p.grad is not buf:
                p.grad = buf
        self.online.backward(g, acts)
        return q, chosen
