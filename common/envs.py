"""The env factory: lane switching on a 3-lane highway, or any gymnasium id.

``lanebus/LaneSwitch-v0`` is highway-env's highway scenario with 3 lanes and
lateral control only: a cruise control keeps the ego car's speed (see
common/lane_switch.py) and the policy picks left / stay / right. Importing this
module registers it.

    >>> env = make_env(EnvConfig(id="CartPole-v1"), seed=0)
    >>> env_spec(env)
    ((4,), 2)
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from common.config import EnvConfig

__all__ = ["LANE_SWITCH_ID", "make_env", "lane_switch_kwargs", "env_spec", "stay_action", "crashed"]

LANE_SWITCH_ID = "lanebus/LaneSwitch-v0"


def _make_lane_switch(base: str = "highway-fast-v0", render_mode=None, variant: str = "mixed",
                      actions: str = "lateral", **options):
    """The lane-switch env of one variant; ``options`` are :func:`common.lane_switch.lane_switch_config`'s."""
    from highway_env.envs.highway_env import HighwayEnv, HighwayEnvFast

    from common.lane_switch import LaneSwitchEnv, LaneSwitchFastEnv, lane_switch_config

    classes = {"highway-fast-v0": (LaneSwitchFastEnv, HighwayEnvFast), "highway-v0": (LaneSwitchEnv, HighwayEnv)}
    if base not in classes:
        raise ValueError(f"base={base!r} is not valid; choose one of {list(classes)}")
    if actions not in ("lateral", "primitives"):
        raise ValueError(f"actions={actions!r} is not valid; choose one of ['lateral', 'primitives']")
    config = lane_switch_config(variant=variant, primitives=actions == "primitives", **options)
    cls = classes[base][1] if variant == "stock" else classes[base][0]
    return cls(config=config, render_mode=render_mode)


def lane_switch_kwargs(cfg: EnvConfig) -> dict:
    """The gymnasium.make kwargs of a lane-switch EnvConfig."""
    return dict(observation=cfg.observation, vehicles=cfg.vehicles, base=cfg.base, variant=cfg.variant,
                actions=cfg.actions, traffic_speeds=tuple(cfg.traffic_speeds), density=cfg.density, cars=cfg.cars, duration=cfg.duration,
                set_speed=cfg.set_speed, crash_penalty=cfg.crash_penalty, lane_change_cost=cfg.lane_change_cost)


if LANE_SWITCH_ID not in gym.registry:
    gym.register(id=LANE_SWITCH_ID, entry_point="common.envs:_make_lane_switch")


def make_env(cfg: EnvConfig, seed: int | None = None, render_mode=None) -> gym.Env:
    """The env a config names, reset once with ``seed``; ValueError naming the id if unknown."""
    if cfg.id == LANE_SWITCH_ID:
        env = gym.make(cfg.id, render_mode=render_mode, **lane_switch_kwargs(cfg))
    else:
        if cfg.id not in gym.registry:
            close = [k for k in gym.registry if cfg.id.lower().split("-")[0] in k.lower()][:5]
            raise ValueError(f"env id {cfg.id!r} is not registered with gymnasium"
                             + (f"; did you mean one of {close}?" if close else ""))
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


def crashed(info: dict) -> bool:
    return bool(np.any(info.get("crashed", False)))
