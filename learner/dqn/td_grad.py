"""The TD loss's gradient written out by hand for lanebus's Q-networks, without autograd.

On the lane-switch network (an MLP 256-256 over 25 numbers, batches of 32) an update does little
arithmetic, and autograd's graph, its engine and ``nn.Module`` calls are a large share of its time
(``bench/learner_throughput.py``). For the two shapes :func:`lanebus.common.networks.q_network` builds, the
backward pass is short enough to write down. :class:`TDGradient` computes it, and the forward passes
it needs, in numpy on the parameters' own memory (views, no copies), and writes it into each
parameter's ``.grad``; the optimizer then steps as usual, in torch. At these sizes most of a torch op's
time is its dispatch, several times numpy's, while the products take the same time in either BLAS
(``bench/learner_throughput.py``'s "lanebus, one update a call" line times an update taken alone, with
FlatAdam's direct kernel call; docs/results.md, "Speed", has the current updates/s beside SB3's).
numpy's BLAS runs on one thread, as torch does: :func:`lanebus.common.threads.set_single_thread` sets both.

Shapes, with h_0 = x flattened, z_i = h_i W_i^T + b_i and h_{i+1} = relu(z_i) for the trunk:

    MLP:      Q = h_k W^T + b
    dueling:  Q = V + A - mean_a A,  V = h_k W_v^T + b_v,  A = h_k W_a^T + b_a

and with g = dL/dQ (the loss's derivative at the chosen actions, zero elsewhere):

    MLP head:      dW = g^T h_k,  db = sum_batch g,  dh_k = g W
    dueling heads: g_V = sum_a g,  g_A = g - mean_a g,  dh_k = g_V W_v + g_A W_a  (and dW, db as above)
    trunk layer i: dz = dh_{i+1} * [h_{i+1} > 0],  dW_i = dz^T h_i,  db_i = sum_batch dz,  dh_i = dz W_i

Huber (smooth L1, beta 1): dL/dQ(x, a) = clamp(Q - target, -1, 1) / B; MSE: 2 (Q - target) / B; with
prioritized replay's importance weights w, each sample's term times its w.
``tests/learner/dqn/test_td_grad.py`` checks the gradients, the loss and whole updates against autograd.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from lanebus.common.networks import DuelingQ

__all__ = ["Layers", "layers_of", "TDGradient"]


def _array(x) -> np.ndarray:
    """The numpy view of a tensor (no copy), or an array as it is."""
    return x if isinstance(x, np.ndarray) else x.detach().numpy()


class Layers:
    """A supported Q-network seen as its trunk's Linear layers (each followed by ReLU) and its head(s).

    The weights are numpy views of the parameters' memory, made again whenever a parameter's memory
    moved (``p.data = ...``, as ES's ``vector_to_parameters`` does); in-place loads are seen as they are.
    """

    def __init__(self, trunk: list[nn.Linear], head: nn.Linear | None = None,
                 value: nn.Linear | None = None, advantage: nn.Linear | None = None):
        self.trunk, self.head, self.value, self.advantage = trunk, head, value, advantage
        self.heads = [head] if head is not None else [value, advantage]
        self._params = [p for layer in self.trunk + self.heads for p in (layer.weight, layer.bias)]
        self._where: tuple[int, ...] = ()
        self._views = None

    def weights(self) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[tuple[np.ndarray, np.ndarray]]]:
        """(W, b) of each trunk layer and of each head, as numpy views."""
        where = tuple(p.data_ptr() for p in self._params)
        if where != self._where:  # a view holds its memory alive, so the same address is the same memory
            def wb(layer: nn.Linear):
                return layer.weight.detach().numpy(), layer.bias.detach().numpy()
            self._views = [wb(layer) for layer in self.trunk], [wb(layer) for layer in self.heads]
            self._where = where
        return self._views

    def forward(self, x, keep: list[np.ndarray] | None = None, weights=None) -> np.ndarray:
        """Q(x, .) as a float32 array; with ``keep``, every trunk activation h_0..h_k is appended to it."""
        trunk, heads = self.weights() if weights is None else weights
        h = _array(x).reshape(len(x), -1)
        if keep is not None:
            keep.append(h)
        for w, b in trunk:
            h = np.matmul(h, w.T)
            h += b
            np.maximum(h, 0.0, out=h)
            if keep is not None:
                keep.append(h)
        if self.head is not None:
            q = np.matmul(h, heads[0][0].T)
            q += heads[0][1]
            return q
        (wv, bv), (wa, ba) = heads
        q = np.matmul(h, wa.T)
        q += ba
        q -= q.mean(axis=1, keepdims=True)
        q += np.matmul(h, wv.T)
        q += bv
        return q

    def backward(self, g: np.ndarray, acts: list[np.ndarray], grads: dict[int, np.ndarray], weights=None) -> None:
        """Write dL/dtheta into ``grads`` (each parameter's gradient array, by ``id`` of the parameter) from
        g = dL/dQ and the kept activations."""
        trunk, heads = self.weights() if weights is None else weights
        h = acts[-1]
        if self.head is not None:
            np.matmul(g.T, h, out=grads[id(self.head.weight)])
            g.sum(axis=0, out=grads[id(self.head.bias)])
            dh = np.matmul(g, heads[0][0])
        else:
            gv = g.sum(axis=1, keepdims=True)
            ga = g - g.mean(axis=1, keepdims=True)
            np.matmul(gv.T, h, out=grads[id(self.value.weight)])
            gv.sum(axis=0, out=grads[id(self.value.bias)])
            np.matmul(ga.T, h, out=grads[id(self.advantage.weight)])
            ga.sum(axis=0, out=grads[id(self.advantage.bias)])
            dh = np.matmul(gv, heads[0][0])
            dh += np.matmul(ga, heads[1][0])
        for i in range(len(self.trunk) - 1, -1, -1):
            layer = self.trunk[i]
            dh *= acts[i + 1] > 0  # dz = dh * [h > 0], ReLU's backward
            np.matmul(dh.T, acts[i], out=grads[id(layer.weight)])
            dh.sum(axis=0, out=grads[id(layer.bias)])
            if i > 0:
                dh = np.matmul(dh, trunk[i][0])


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
    """The :class:`Layers` of an MLP or dueling network from :func:`lanebus.common.networks.q_network`; None
    for any other network (the caller then uses autograd)."""
    if isinstance(net, DuelingQ):
        trunk = _mlp_linears(net.trunk)
        return None if trunk is None else Layers(trunk, value=net.value, advantage=net.advantage)
    linears = _mlp_linears(net)
    return None if linears is None else Layers(linears[:-1], head=linears[-1])


class TDGradient:
    """Writes the TD loss's gradient into the online network's ``.grad`` (the target is
    ``lanebus.learner.dqn.trainer.td_target_array`` on ``target.forward(x')`` and, for Double DQN, ``online.forward(x')``;
    the loss's value is ``chosen_td_loss`` on the chosen Q-values a call returns).

    ``q`` and ``q_target`` are the online and target networks; they must have the shape
    :func:`layers_of` supports. The gradient goes into ``grads`` (one tensor per parameter of ``q``, in
    its order: :class:`lanebus.learner.dqn.flat_adam.FlatAdam`'s views of its flat buffer), allocated here if not given.
    """

    def __init__(self, q: nn.Module, q_target: nn.Module, loss: str, grads: list[torch.Tensor] | None = None):
        if loss not in ("huber", "mse"):
            raise ValueError(f"loss={loss!r} is not valid; choose one of ['huber', 'mse']")
        self.online, self.target = layers_of(q), layers_of(q_target)
        if self.online is None or self.target is None:
            raise ValueError("TDGradient supports the MLP and dueling networks of lanebus.common.networks.q_network")
        self.loss = loss
        self.params = list(q.parameters())
        self.grads = [torch.zeros_like(p) for p in self.params] if grads is None else list(grads)
        self.grad_arrays = {id(p): buf.numpy() for p, buf in zip(self.params, self.grads)}  # views, no copies

    def __call__(self, obs, actions, target, weights=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Q(x, .; theta) of the batch and Q(x, a; theta) at its actions (``lanebus.learner.dqn.trainer.chosen_td_loss``'s
        input); the TD loss's gradient toward ``target`` (each sample's term times its importance weight,
        prioritized replay) is left in the parameters' ``.grad``. Tensors or arrays."""
        acts: list[np.ndarray] = []
        weights_now = self.online.weights()
        q = self.online.forward(obs, keep=acts, weights=weights_now)
        n = len(q)
        rows, index = np.arange(n), _array(actions).astype(np.intp, copy=False)
        chosen = q[rows, index]
        diff = chosen - _array(target)
        if self.loss == "huber":
            grad = np.clip(diff, -1.0, 1.0, out=diff)
            grad /= np.float32(n)
        else:
            grad = diff * np.float32(2.0 / n)
        if weights is not None:
            grad *= _array(weights)
        g = np.zeros_like(q)
        g[rows, index] = grad
        for p, buf in zip(self.params, self.grads):
            if p.grad is not buf:
                p.grad = buf
        self.online.backward(g, acts, self.grad_arrays, weights=weights_now)
        return torch.from_numpy(q), torch.from_numpy(chosen)
