"""Returns, advantages and importance ratios: pure functions of tensors.

    >>> returns_to_go(torch.tensor([1.0, 1.0, 1.0]), gamma=0.5)
    tensor([1.7500, 1.5000, 1.0000])
    >>> truncated_ratios(torch.log(torch.tensor([0.5])), torch.log(torch.tensor([0.25])), rho_clip=1.0)
    tensor([1.])
"""

from __future__ import annotations

import torch

__all__ = ["returns_to_go", "gae", "truncated_ratios", "normalize"]


def returns_to_go(rewards: torch.Tensor, gamma: float, bootstrap: float = 0.0) -> torch.Tensor:
    """Q_hat(x_t, a_t) = sum_{k>=t} gamma^(k-t) r_k (+ gamma^(T-t) * bootstrap), for one trajectory."""
    out = torch.empty_like(rewards)
    running = float(bootstrap)
    for t in range(len(rewards) - 1, -1, -1):
        running = float(rewards[t]) + gamma * running
        out[t] = running
    return out


def gae(rewards: torch.Tensor, values: torch.Tensor, last_value: float, terminated: bool, gamma: float,
        lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE(lambda) over one contiguous piece (Schulman et al. 2016): (advantages, value targets).

    ``last_value`` is V(x_T) after the last step; it is ignored when the piece ends in a
    terminal state (a truncated or cut piece bootstraps from it).
    """
    t_len = len(rewards)
    adv = torch.empty_like(rewards)
    next_value = 0.0 if terminated else float(last_value)
    running = 0.0
    for t in range(t_len - 1, -1, -1):
        delta = float(rewards[t]) + gamma * next_value - float(values[t])
        running = delta + gamma * lam * running
        adv[t] = running
        next_value = float(values[t])
    return adv, adv + values


def truncated_ratios(logp_new: torch.Tensor, logp_behaviour: torch.Tensor, rho_clip: float) -> torch.Tensor:
    """rho_t = min(rho_clip, pi(a_t|x_t) / mu(a_t|x_t)), as V-trace truncates its policy-gradient weights."""
    return torch.clamp(torch.exp(logp_new - logp_behaviour), max=rho_clip)


def normalize(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    if x.numel() < 2:
        return x - x.mean()
    return (x - x.mean()) / (x.std() + eps)
