"""The env factory: lane switching on a 3-lane highway, or any gymnasium id.

``lanebus/LaneSwitch-v0`` is highway-env's highway scenario with 3 lanes and
lateral control only: a cruise control keeps the ego car's speed (see
common/envs/lane_switch.py) and the policy picks left / stay / right. Importing this
module registers it.

    >>> env = make_env(EnvConfig(id="CartPole-v1"), seed=0)
    >>> env_spec(env)
    ((4,), 2)
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from lanebus.common.config import LANE_SWITCH_ID, EnvConfig

__all__ = ["LANE_SWITCH_ID", "make_env", "check_env_id", "env_spec", "stay_action", "action_mask", "crashed"]



def _make_lane_switch(render_mode=None, **options):
    """The lane-switch env; ``options`` are :class:`EnvConfig` fields (``gym.make(LANE_SWITCH_ID, cars=20)``)."""
    from lanebus.common.envs import lane_switch as ls

    cfg = EnvConfig(**options)
    classes = {"highway-fast-v0": (ls.LaneSwitchFastEnv, ls.StockHighwayFastEnv),
               "highway-v0": (ls.LaneSwitchEnv, ls.StockHighwayEnv)}
    if cfg.base not in classes:
        raise ValueError(f"base={cfg.base!r} is not valid; choose one of {list(classes)}")
    lanebus_env, highway_env = classes[cfg.base]
    return (highway_env if cfg.variant == "stock" else lanebus_env)(config=ls.lane_switch_config(cfg),
                                                                     render_mode=render_mode)


if LANE_SWITCH_ID not in gym.registry:
    gym.register(id=LANE_SWITCH_ID, entry_point="lanebus.common.envs.factory:_make_lane_switch")


def check_env_id(env_id: str) -> None:
    """ValueError naming ``env_id`` (and the registered ids that look like it) if gymnasium does not know it."""
    if env_id not in gym.registry:
        close = [k for k in gym.registry if env_id.lower().split("-")[0] in k.lower()][:5]
        raise ValueError(f"--env {env_id!r} is not registered with gymnasium"
                         + (f"; did you mean one of {close}?" if close else ""))


def make_env(cfg: EnvConfig, seed: int | None = None, render_mode=None) -> gym.Env:
    """The env a config names, reset once with ``seed``; ValueError naming the id if unknown."""
    if cfg.id == LANE_SWITCH_ID:
        options = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name != "id"}
        env = gym.make(cfg.id, render_mode=render_mode, **options)
    else:
        check_env_id(cfg.id)
        env = gym.make(cfg.id, render_mode=render_mode)
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise ValueError(f"env {cfg.id!r} has action space {env.action_space}; lanebus needs Discrete actions")
    env.reset(seed=seed)
    return env


def env_spec(env: gym.Env) -> tuple[tuple[int, ...], int]:
    """(observation shape, number of actions)."""
    return tuple(env.observation_space.shape), int(env.action_space.n)


def stay_action(env: gym.Env) -> int | None:
    """The index of 'stay in lane' for lane switching; None for envs that have no such action."""
    action_type = getattr(env.unwrapped, "action_type", None)
    indexes = getattr(action_type, "actions_indexes", None)
    return int(indexes["IDLE"]) if indexes and "IDLE" in indexes else None


def action_mask(env: gym.Env) -> np.ndarray:
    """Which actions do something in the env's current state (bools, one per action): lane switching's
    :meth:`action_mask` (no lane change toward a side with no lane). ValueError for an env that has none."""
    fn = getattr(env.unwrapped, "action_mask", None)
    if fn is None:
        raise ValueError(f"env {env.spec.id if env.spec else env!r} has no action masks (env.mask_no_ops is for "
                         f"{LANE_SWITCH_ID} with env.variant 'mixed' or 'uniform')")
    return np.asarray(fn(), dtype=bool)


def crashed(info: dict) -> bool:
    return bool(np.any(info.get("crashed", False)))
