"""Networks shared by actors and learners: an MLP over the flattened observation.

    >>> net = mlp((5, 5), 3, hidden=(16,))
    >>> net(torch.zeros(2, 5, 5)).shape
    torch.Size([2, 3])
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from lanebus.common.threads import limit_torch, single_thread_requested

__all__ = ["mlp", "DuelingQ", "q_network", "policy_network", "value_network", "masked_logits",
           "OneObservation"]

if single_thread_requested():  # a role asked for one thread before torch came in
    limit_torch()

# what a ruled-out action's logit becomes: exp() of it is 0 and 0 * it is 0 (with -inf the entropy would be NaN)
MASKED_LOGIT = -1e9


def masked_logits(logits: torch.Tensor, mask) -> torch.Tensor:
    """``logits`` with the actions ``mask`` rules out (False/0; the mask has the logits' shape, or a batch
    of them) set to MASKED_LOGIT, so softmax gives them probability 0; ``mask`` None: unchanged."""
    if mask is None:
        return logits
    return logits.masked_fill(~torch.as_tensor(mask, dtype=torch.bool), MASKED_LOGIT)


def mlp(obs_shape: tuple[int, ...], out_dim: int, hidden: tuple[int, ...] = (256, 256)) -> nn.Sequential:
    """Flatten, then Linear+ReLU per hidden size, then a linear head of ``out_dim``."""
    layers: list[nn.Module] = [nn.Flatten()]
    width = int(math.prod(obs_shape))
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


class DuelingQ(nn.Module):
    """Wang et al. 2016: a shared trunk, then V(x) and A(x, a); Q = V + A - mean_a A.

    When most of a state's value does not depend on the action (lane switching: the reward is the
    speed, and one decision changes it little), V learns from every sample and A only the small
    differences between actions.
    """

    def __init__(self, obs_shape: tuple[int, ...], n_actions: int, hidden: tuple[int, ...]):
        super().__init__()
        if not hidden:
            raise ValueError("dqn.dueling needs at least one hidden layer (dqn.hidden is empty)")
        self.trunk = mlp(obs_shape, hidden[-1], hidden[:-1])
        self.value = nn.Linear(hidden[-1], 1)
        self.advantage = nn.Linear(hidden[-1], n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.trunk(x))
        adv = self.advantage(h)
        return self.value(h) + adv - adv.mean(dim=1, keepdim=True)


def q_network(obs_shape: tuple[int, ...], n_actions: int, hidden: tuple[int, ...],
              dueling: bool = False) -> nn.Module:
    """Q(x, .; theta): one output per action; ``dueling`` splits it into V and A heads."""
    return DuelingQ(obs_shape, n_actions, hidden) if dueling else mlp(obs_shape, n_actions, hidden)


def policy_network(obs_shape: tuple[int, ...], n_actions: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """Logits of pi(.|x; theta); the actors' network for REINFORCE, PPO, hill-climbing and ES."""
    return mlp(obs_shape, n_actions, hidden)


def value_network(obs_shape: tuple[int, ...], hidden: tuple[int, ...]) -> nn.Sequential:
    """V(x; phi), the learner's baseline; it never crosses the bus."""
    return mlp(obs_shape, 1, hidden)


class OneObservation:
    """``net(obs[None])[0]`` for one observation, computed in numpy: what an actor does every env step.

    torch spends most of a batch-of-one forward of these small MLPs in per-op dispatch (about 2.2x
    numpy's time for the lane-switch nets: ``bench/policy_forward.py``).
    It knows the networks of this module (:func:`mlp` and :class:`DuelingQ`); any other network runs
    through torch. The weights are read from the module at every call, so loads of any kind (
    ``load_state_dict``, ES's ``vector_to_parameters``) are always seen. The outputs equal torch's to
    float32 rounding (``tests/common/test_networks.py``).

        >>> net = mlp((2,), 3, hidden=(4,))
        >>> np.allclose(OneObservation(net)(np.ones(2, np.float32)), net(torch.ones(1, 2))[0].detach().numpy())
        True
    """

    def __init__(self, net: nn.Module):
        self.net, self.dueling = net, isinstance(net, DuelingQ)
        if self.dueling:
            trunk = self._plan(net.trunk)
            self.plan = None if trunk is None else (trunk, net.value, net.advantage)
        else:
            self.plan = self._plan(net)

    @staticmethod
    def _plan(net: nn.Module):
        """The Linear layers of an :func:`mlp`, each with whether a ReLU follows; None for another shape."""
        if not isinstance(net, nn.Sequential) or not len(net) or not isinstance(net[0], nn.Flatten):
            return None
        layers = list(net)[1:]
        plan = []
        for i, layer in enumerate(layers):
            if isinstance(layer, nn.Linear) and layer.bias is not None:
                plan.append([layer, False])
            elif isinstance(layer, nn.ReLU) and plan and isinstance(layers[i - 1], nn.Linear):
                plan[-1][1] = True
            else:
                return None
        return plan or None

    @staticmethod
    def _linear(layer: nn.Linear, h: np.ndarray) -> np.ndarray:
        return h @ layer.weight.detach().numpy().T + layer.bias.detach().numpy()

    @classmethod
    def _run(cls, plan, h: np.ndarray) -> np.ndarray:
        for linear, relu in plan:
            h = cls._linear(linear, h)
            if relu:
                np.maximum(h, 0.0, out=h)
        return h

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.plan is None:
            with torch.no_grad():
                return self.net(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].numpy()
        h = np.asarray(obs, np.float32).reshape(-1)
        if self.dueling:
            trunk, value, advantage = self.plan
            h = np.maximum(self._run(trunk, h), 0.0)
            adv = self._linear(advantage, h)
            return self._linear(value, h) + adv - adv.mean(dtype=np.float32)
        return self._run(self.plan, h)
