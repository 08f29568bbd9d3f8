"""Parameter vectors and seeded perturbations: what every process of a policy search derives alike.

A network's parameters flatten to one float32 vector theta. Perturbation k of a
generation is eps_k ~ N(0, I) drawn by a ``torch.Generator`` seeded with
``base_seed + k``, so learner and actors rebuild the same eps_k, bit for bit,
from the seed alone; a generation moves theta by a coefficient vector
(:func:`advance`), and only seeds and scalars cross the bus.

    >>> net = torch.nn.Linear(3, 2)
    >>> theta = flatten(net)
    >>> theta.shape
    torch.Size([8])
    >>> moved = advance(theta, base_seed=7, coefficients=[0.0, 0.5])
    >>> torch.equal(moved, theta + 0.5 * noise(8, theta.numel()))
    True
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from lanebus.common.config.seeds import train_seed

__all__ = ["SEED_SPACE", "flatten", "load_flat", "noise", "candidate", "advance", "generation_seed", "env_seeds",
           "items", "owner", "assigned"]

# torch's CPU generator keeps only the low 32 bits of a seed: seeds stay below 2**32 so none alias.
SEED_SPACE = 2**32


def flatten(module: torch.nn.Module) -> torch.Tensor:
    """The module's parameters, in ``parameters()`` order, as one new float32 vector."""
    return parameters_to_vector(module.parameters()).detach().to(torch.float32).clone()


@torch.no_grad()
def load_flat(module: torch.nn.Module, theta: torch.Tensor) -> None:
    """Write ``theta`` into the module's parameters (the inverse of :func:`flatten`)."""
    n = sum(p.numel() for p in module.parameters())
    if theta.numel() != n:
        raise ValueError(f"theta has {theta.numel()} entries, the network has {n} parameters")
    vector_to_parameters(theta, module.parameters())


def noise(seed: int, dim: int) -> torch.Tensor:
    """eps ~ N(0, I) of ``dim`` float32 entries from ``seed``: the same in every process."""
    if not 0 <= seed < SEED_SPACE:
        raise ValueError(f"seed {seed} is outside [0, 2**32)")
    return torch.randn(dim, generator=torch.Generator().manual_seed(int(seed)), dtype=torch.float32)


def candidate(theta: torch.Tensor, seed: int, sign: int, sigma: float) -> torch.Tensor:
    """theta + sign * sigma * eps(seed); sign 0 is theta itself."""
    if sign == 0:
        return theta.clone()
    return theta + (float(sign) * float(sigma)) * noise(seed, theta.numel())


def advance(theta: torch.Tensor, base_seed: int, coefficients: Sequence[float], decay: float = 0.0) -> torch.Tensor:
    """(1 - decay) * theta + sum_k coefficients[k] * eps(base_seed + k), as a new vector.

    Learner and actors call this with the float32 values of one Generation message,
    in the same order, so their thetas stay bit-identical.
    """
    out = theta * (1.0 - float(decay)) if decay else theta.clone()
    for k, c in enumerate(coefficients):
        if c != 0.0:  # hill-climbing moves along one eps: skip drawing the others
            out.add_(noise(base_seed + k, theta.numel()), alpha=float(c))
    return out


def generation_seed(run_seed: int, generation: int, population: int) -> int:
    """The base seed of a generation: a hash of (run seed, generation), with room for ``population`` seeds."""
    state = np.random.SeedSequence([int(run_seed) % SEED_SPACE, int(generation)]).generate_state(1, np.uint64)[0]
    return int(state) % (SEED_SPACE - int(population))


def env_seeds(run_seed: int, generation: int, episodes: int) -> list[int]:
    """Env reset seeds shared by every candidate of a generation (common random numbers).

    Hashed from the generation number, apart from the perturbation seeds, and mapped into the training
    seeds (common/config/seeds.py), so training never sees a test or development episode by design.
    """
    ss = np.random.SeedSequence([int(run_seed) % SEED_SPACE, int(generation), 0xE5])
    return [train_seed(int(s)) for s in ss.generate_state(int(episodes), np.uint32)]


def items(gen) -> list[tuple[int, int]]:
    """Every candidate (k, sign) of a Generation message; the centre theta is (0, 0)."""
    signs = (1, -1) if gen.antithetic else (1,)
    out = [(k, s) for k in range(gen.population) for s in signs]
    return out + [(0, 0)] if gen.evaluate_center else out


def owner(gen, k: int, sign: int) -> int:
    """The actor that evaluates candidate (k, sign): k % actors; the centre rotates with the generation."""
    actors = max(int(gen.actors), 1)
    return int(gen.generation) % actors if sign == 0 else int(k) % actors


def assigned(gen, actor_id: int) -> list[tuple[int, int]]:
    """The candidates (k, sign) that ``actor_id`` evaluates in this generation, in order."""
    return [(k, s) for k, s in items(gen) if owner(gen, k, s) == actor_id]
