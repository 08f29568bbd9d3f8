"""The networks of common/networks.py, forward only and in numpy, for one observation: what actors and
evaluations run. Nothing here imports torch.

An actor computes its network's output for the one observation of each env step. For a batch of one, most
of a torch forward is per-op dispatch, and numpy's is much cheaper (``bench/policy_forward.py``); an actor
that never imports torch also starts faster and holds less memory. Each network keeps its parameters under
the names, shapes and order of the torch module it mirrors (``networks.mlp``'s ``1.weight``, ``1.bias``,
...; ``DuelingQ``'s ``trunk.*``, ``value.*``, ``advantage.*``), so the learner's Weights messages and
checkpoints load into either, and :meth:`NumpyNetwork.flat` is torch's ``parameters_to_vector`` order.
The parameters start at zero: an actor acts only once weights have arrived.

    >>> net = numpy_q_network((4,), 2, (8,))
    >>> net(np.zeros(4, np.float32))
    array([0., 0.], dtype=float32)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MASKED_LOGIT", "NumpyNetwork", "numpy_q_network", "numpy_policy_network", "masked", "log_softmax"]

# what a ruled-out action's logit becomes: exp() of it is 0 and 0 * it is 0 (with -inf the entropy would be NaN)
MASKED_LOGIT = -1e9


def _linears(prefix: str, width: int, sizes: tuple[int, ...]) -> list[tuple[str, int, int]]:
    """(name, in, out) of each Linear of ``networks.mlp`` (a Flatten at index 0, a ReLU after each hidden one)."""
    out = []
    for i, size in enumerate(sizes):
        out.append((f"{prefix}{1 + 2 * i}", width, size))
        width = size
    return out


class NumpyNetwork:
    """An MLP (``dueling``: a trunk, then V and A heads, Q = V + A - mean A) over the flattened observation."""

    def __init__(self, obs_shape: tuple[int, ...], n_out: int, hidden: tuple[int, ...], dueling: bool = False):
        width, self.dueling = int(math.prod(obs_shape)), dueling
        if dueling:
            if not hidden:
                raise ValueError("dqn.dueling needs at least one hidden layer (dqn.hidden is empty)")
            self.trunk = _linears("trunk.", width, tuple(hidden))
            self.heads = [("value", hidden[-1], 1), ("advantage", hidden[-1], n_out)]
        else:
            self.trunk = _linears("", width, (*hidden, n_out))
            self.heads = []
        self.params: dict[str, np.ndarray] = {}
        for name, n_in, n in (*self.trunk, *self.heads):
            self.params[f"{name}.weight"] = np.zeros((n, n_in), np.float32)
            self.params[f"{name}.bias"] = np.zeros(n, np.float32)

    def state_dict(self) -> dict[str, np.ndarray]:
        """The parameters by name, in torch's order (the arrays themselves)."""
        return dict(self.params)

    def load_state_dict(self, state: dict) -> None:
        """Copies ``state`` (numpy arrays, or anything ``np.asarray`` takes, such as torch CPU tensors) in;
        ValueError naming the first tensor whose name or shape does not match."""
        if set(state) != set(self.params):
            raise ValueError(f"tensors {sorted(state)} != network's {sorted(self.params)}")
        arrays = {k: np.asarray(v, dtype=np.float32) for k, v in state.items()}
        for k, v in arrays.items():
            if v.shape != self.params[k].shape:
                raise ValueError(f"{k}: shape {v.shape} != {self.params[k].shape}")
        for k, v in arrays.items():
            self.params[k] = np.ascontiguousarray(v)

    def flat(self) -> np.ndarray:
        """Every parameter in one new float32 vector, in torch's ``parameters()`` order."""
        return np.concatenate([p.reshape(-1) for p in self.params.values()]).astype(np.float32)

    def load_flat(self, theta: np.ndarray) -> None:
        """Writes ``theta`` into the parameters (the inverse of :meth:`flat`)."""
        theta = np.asarray(theta, np.float32)
        n = sum(p.size for p in self.params.values())
        if theta.size != n:
            raise ValueError(f"theta has {theta.size} entries, the network has {n} parameters")
        at = 0
        for k, p in self.params.items():
            self.params[k] = theta[at:at + p.size].reshape(p.shape).copy()
            at += p.size

    def _linear(self, name: str, h: np.ndarray) -> np.ndarray:
        return h @ self.params[f"{name}.weight"].T + self.params[f"{name}.bias"]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The outputs for one observation (float32)."""
        h = np.asarray(obs, np.float32).reshape(-1)
        last = len(self.trunk) - 1
        for i, (name, _, _) in enumerate(self.trunk):
            h = self._linear(name, h)
            if i < last or self.dueling:  # the dueling trunk's last layer has its ReLU in DuelingQ.forward
                np.maximum(h, 0.0, out=h)
        if not self.dueling:
            return h
        adv = self._linear("advantage", h)
        return self._linear("value", h) + adv - adv.mean(dtype=np.float32)


def numpy_q_network(obs_shape: tuple[int, ...], n_actions: int, hidden: tuple[int, ...],
                    dueling: bool = False) -> NumpyNetwork:
    """``networks.q_network``'s forward: one output per action."""
    return NumpyNetwork(obs_shape, n_actions, hidden, dueling)


def numpy_policy_network(obs_shape: tuple[int, ...], n_actions: int, hidden: tuple[int, ...]) -> NumpyNetwork:
    """``networks.policy_network``'s forward: the logits of pi(.|x)."""
    return NumpyNetwork(obs_shape, n_actions, hidden)


def masked(logits: np.ndarray, mask) -> np.ndarray:
    """``logits`` with the actions ``mask`` rules out (False/0) set to MASKED_LOGIT; ``mask`` None: unchanged."""
    if mask is None:
        return logits
    return np.where(np.asarray(mask, bool), logits, np.float32(MASKED_LOGIT)).astype(np.float32)


def log_softmax(logits: np.ndarray) -> np.ndarray:
    """log pi over the last axis, computed in float64 for a stable sum."""
    z = np.asarray(logits, np.float64)
    z = z - z.max(axis=-1, keepdims=True)
    return z - np.log(np.exp(z).sum(axis=-1, keepdims=True))
