"""Networks shared by actors and learners: an MLP over the flattened observation.

    >>> net = mlp((5, 5), 3, hidden=(16,))
    >>> net(torch.zeros(2, 5, 5)).shape
    torch.Size([2, 3])
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["mlp", "q_network", "policy_network", "value_network", "set_single_thread"]


def set_single_thread() -> None:
    """Processes are the unit of parallelism: one torch thread each."""
    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set once in this process
        pass


def mlp(obs_shape: tuple[int, ...], out_dim: int, hidden: tuple[int, ...] = (256, 256)) -> nn.Sequential:
    """Flatten, then Linear+ReLU per hidden size, then a linear head of ``out_dim``."""
    layers: list[nn.Module] = [nn.Flatten()]
    width = int(math.prod(obs_shape))
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


def q_network(obs_shape: tuple[int, ...], n_actions: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """Q(x, .; theta): one output per action."""
    return mlp(obs_shape, n_actions, hidden)


def policy_network(obs_shape: tuple[int, ...], n_actions: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """Logits of pi(.|x; theta); the actors' network for REINFORCE, PPO, hill-climbing and ES."""
    return mlp(obs_shape, n_actions, hidden)


def value_network(obs_shape: tuple[int, ...], hidden: tuple[int, ...]) -> nn.Sequential:
    """V(x; phi), the learner's baseline; it never crosses the bus."""
    return mlp(obs_shape, 1, hidden)

