"""The learners' networks, in torch: an MLP over the flattened observation (the actors run the same networks'
forward in numpy: common/numpy_networks.py).

    >>> net = mlp((5, 5), 3, hidden=(16,))
    >>> net(torch.zeros(2, 5, 5)).shape
    torch.Size([2, 3])
"""

from __future__ import annotations

import math

import torch
from torch import nn

from lanebus.common.numpy_networks import MASKED_LOGIT
from lanebus.common.threads import limit_torch, single_thread_requested

__all__ = ["MASKED_LOGIT", "mlp", "DuelingQ", "q_network", "policy_network", "value_network", "masked_logits"]

if single_thread_requested():  # a role asked for one thread before torch came in
    limit_torch()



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
