"""The typed, frozen, documented configs of a run; every hyperparameter lives here.

A run's resolved config is one :class:`RunConfig`; it is written to the run
folder and into the MCAP archive's metadata, and every role process reads it.

    >>> cfg = RunConfig()
    >>> cfg.algo, cfg.env.id, cfg.dqn.hidden
    ('dqn', 'lanebus/LaneSwitch-v0', (256, 256))
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

from common.options import ConfigError, option

__all__ = ["ALGOS", "DEFAULT_ENDPOINT", "EnvConfig", "DQNConfig", "BusConfig", "EvalConfig",
           "RunConfig", "auto_actor_count", "ConfigError"]

ALGOS = ("dqn",)
# A local run listens here, and every role connects here by default (zenohd uses 7447).
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7450"


@dataclass(frozen=True)
class EnvConfig:
    id: str = option("lanebus/LaneSwitch-v0", "gymnasium env id (any registered id, e.g. CartPole-v1)",
                     flag="--env")
    observation: str = option("kinematics", "lane switching observation: K closest cars, or an occupancy grid",
                              choices=("kinematics", "occupancy"))
    vehicles: int = option(5, "lane switching: K, how many closest cars the kinematics observation holds")
    base: str = option("highway-fast-v0", "lane switching: the highway-env scenario underneath",
                       choices=("highway-fast-v0", "highway-v0"))


@dataclass(frozen=True)
class DQNConfig:
    hidden: tuple[int, ...] = option((256, 256), "hidden layer sizes of the Q-network MLP")
    lr: float = option(5e-4, "Adam learning rate")
    gamma: float = option(0.8, "discount factor")
    batch_size: int = option(32, "mini-batch size of each SGD update")
    buffer_size: int = option(15000, "replay buffer capacity, in transitions")
    learning_starts: int = option(200, "transitions in the buffer before the first update")
    updates_per_step: float = option(1.0, "SGD updates per env step inserted (the samples-per-insert knob)")
    target_update_interval: int = option(50, "updates between target-network refreshes (tau=1: hard copy)")
    tau: float = option(1.0, "target refresh: theta_old <- tau*theta + (1-tau)*theta_old")
    double: bool = option(False, "Double DQN: the online net picks a', the target net scores it")
    loss: str = option("huber", "TD loss", choices=("huber", "mse"))
    max_grad_norm: float = option(10.0, "clip the gradient's global norm to this (0: no clipping)")
    epsilon_start: float = option(1.0, "single actor: initial exploration epsilon")
    epsilon_final: float = option(0.05, "single actor: final exploration epsilon")
    exploration_fraction: float = option(0.1, "single actor: fraction of the budget over which epsilon decays")
    apex_epsilon: float = option(0.4, "several actors: Ape-X base epsilon, eps_i = eps^(1 + alpha*i/(N-1))")
    apex_alpha: float = option(7.0, "several actors: Ape-X alpha")
    unroll: int = option(8, "transitions per rollout message (short pieces: low latency)")
    weights_every: int = option(50, "publish weights every this many updates")
    credit_slack: int = option(1000, "env steps actors may run ahead of the update ratio before they wait")


@dataclass(frozen=True)
class BusConfig:
    connect: str = option(DEFAULT_ENDPOINT, "Zenoh endpoint of the run's router that roles connect to")
    listen: str = option(DEFAULT_ENDPOINT, "`train` only: endpoint its embedded router listens on")
    config_file: str = option("", "a Zenoh JSON5 config file applied first (TLS, auth, access control)")


@dataclass(frozen=True)
class EvalConfig:
    episodes: int = option(10, "evaluation episodes at the end of training")
    seed: int = option(10_000, "first evaluation seed; episode k uses seed+k")


@dataclass(frozen=True)
class RunConfig:
    run: str = option("local", "run name: the key prefix lanebus/<run>/ and the run folder name")
    algo: str = option("dqn", "learning algorithm", choices=ALGOS)
    steps: int = option(8000, "env-step budget of the whole run (all actors together)")
    actors: int = option(0, "actor processes (0: one per free core, by load average; at least one)")
    seed: int = option(0, "base random seed; actor i uses seed + 1000*(i+1)")
    out: str = option("runs", "folder that holds run folders")
    env: EnvConfig = option(EnvConfig(), "environment")
    dqn: DQNConfig = option(DQNConfig(), "DQN hyperparameters")
    bus: BusConfig = option(BusConfig(), "Zenoh wiring")
    eval: EvalConfig = option(EvalConfig(), "final evaluation")

    def __post_init__(self):
        if self.steps < 1:
            raise ConfigError(f"steps={self.steps} must be at least 1")
        if self.actors < 0:
            raise ConfigError(f"actors={self.actors} must be 0 (auto) or more")


def _busy_cores(cores: int, window: float = 0.5) -> float:
    """How many cores other processes keep busy right now (from /proc/stat; 0 where it is missing)."""
    def sample():
        with open("/proc/stat") as f:
            fields = [float(x) for x in f.readline().split()[1:]]
        return sum(fields), fields[3] + fields[4]  # total, idle + iowait

    try:
        total0, idle0 = sample()
        time.sleep(window)
        total1, idle1 = sample()
    except (OSError, ValueError, IndexError):
        return 0.0
    return cores * (1.0 - (idle1 - idle0) / max(total1 - total0, 1e-9))


def auto_actor_count(requested: int = 0) -> int:
    """Actors for ``requested``; 0 means one per free core (not kept busy by others), at least one.

    The learner gets no core of its own: for DQN on lane switching it needs about a tenth
    of one, and on 2 cores two actors gave 2.5x the env steps/s of one (see README).
    """
    if requested > 0:
        return requested
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, cores - round(_busy_cores(cores)))
