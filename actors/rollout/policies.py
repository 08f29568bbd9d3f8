"""Behaviour policies: ``select_action(obs) -> (action, log_prob)`` and ``load(weights)``.

The learned ones also take ``mask`` (bools, one per action; env.mask_no_ops): they then choose only
among the allowed actions, and the log-probability is that of the masked distribution. Their networks
are common/numpy_networks.py's: acting never imports torch.

    >>> pol = EpsilonGreedyPolicy(numpy_q_network((4,), 2, (8,)), 2, Constant(0.0), seed=0)
    >>> a, logp = pol.select_action(np.zeros(4, np.float32)); logp
    0.0
"""

from __future__ import annotations

import math

import numpy as np

from lanebus.actors.rollout.exploration import Constant
from lanebus.common.bus.weights import load_into
from lanebus.common.config.algorithms import algorithm, hidden_sizes
from lanebus.common.envs.factory import action_mask
from lanebus.common.numpy_networks import (
    NumpyNetwork,
    log_softmax,
    masked,
    numpy_policy_network,
    numpy_q_network,
)

__all__ = ["EpsilonGreedyPolicy", "SoftmaxPolicy", "ConstantPolicy", "RandomPolicy", "EnvMasked",
           "behaviour_policy"]


class EpsilonGreedyPolicy:
    """argmax_a Q(x, a; theta) with probability 1-eps, else a uniform action."""

    def __init__(self, net: NumpyNetwork, n_actions: int, epsilon, seed: int = 0):
        self.net, self.n_actions, self.epsilon = net, n_actions, epsilon
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.version = -1

    def load(self, weights) -> None:
        load_into(self.net, weights)
        self.version = int(weights.version)

    def greedy(self, obs: np.ndarray, mask: np.ndarray | None = None) -> int:
        return int(masked(self.net(obs), mask).argmax())

    def select_action(self, obs: np.ndarray, mask: np.ndarray | None = None) -> tuple[int, float]:
        eps = float(self.epsilon(self.steps))
        self.steps += 1
        greedy = self.greedy(obs, mask)
        allowed = np.flatnonzero(mask) if mask is not None else np.arange(self.n_actions)
        action = int(allowed[self.rng.integers(len(allowed))]) if self.rng.random() < eps else greedy
        p = eps / len(allowed) + (1.0 - eps) * (action == greedy)
        return action, math.log(p)


class SoftmaxPolicy:
    """Samples a ~ pi(.|x; theta) = softmax(logits); ``greedy`` takes the argmax (evaluation, ES)."""

    def __init__(self, net: NumpyNetwork, seed: int = 0, greedy: bool = False):
        self.net, self.greedy_mode = net, greedy
        self.rng = np.random.default_rng(seed)
        self.version = -1

    def load(self, weights) -> None:
        load_into(self.net, weights)
        self.version = int(weights.version)

    def select_action(self, obs: np.ndarray, mask: np.ndarray | None = None) -> tuple[int, float]:
        logits = masked(self.net(obs), mask)
        logp = log_softmax(logits)
        if self.greedy_mode:
            action = int(logits.argmax())
        else:
            p = np.exp(logp)
            action = int(self.rng.choice(len(p), p=p / p.sum()))
        return action, float(logp[action])


class ConstantPolicy:
    """Always the same action (the always-stay baseline of lane switching)."""

    version = 0

    def __init__(self, action: int):
        self.action = action

    def select_action(self, obs) -> tuple[int, float]:
        return self.action, 0.0


class RandomPolicy:
    """Uniform actions: the baseline for envs that have no 'stay' action."""

    version = 0

    def __init__(self, n_actions: int, seed: int = 0):
        self.n_actions, self.rng = n_actions, np.random.default_rng(seed)

    def select_action(self, obs) -> tuple[int, float]:
        return int(self.rng.integers(self.n_actions)), -math.log(self.n_actions)


class EnvMasked:
    """A learned policy that reads its action mask from the env it plays (evaluation and videos of a run
    trained with env.mask_no_ops): ``select_action(obs)`` as every policy's."""

    def __init__(self, policy, env):
        self.policy, self.env, self.net = policy, env, getattr(policy, "net", None)
        self.version = getattr(policy, "version", 0)

    def select_action(self, obs) -> tuple[int, float]:
        return self.policy.select_action(obs, action_mask(self.env))


def behaviour_policy(cfg, obs_shape, n_actions: int, epsilon=Constant(0.0), seed: int = 0, greedy: bool = False):
    """The acting policy of ``cfg.algo`` (its registry entry's ``acting``; weights arrive later through ``load``).

    ``greedy``: the evaluation form (epsilon-greedy: epsilon 0; softmax: argmax).
    """
    hidden, acting = hidden_sizes(cfg), algorithm(cfg.algo).acting
    if acting == "epsilon-greedy":
        return EpsilonGreedyPolicy(numpy_q_network(obs_shape, n_actions, hidden, cfg.dqn.dueling), n_actions,
                                   Constant(0.0) if greedy else epsilon, seed)
    # 'argmax': gradient-free search evaluates deterministic policies, as Salimans et al. do
    return SoftmaxPolicy(numpy_policy_network(obs_shape, n_actions, hidden), seed,
                         greedy=greedy or acting == "argmax")
