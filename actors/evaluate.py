"""Evaluation over fixed seeds: the trained greedy policy and a baseline, on the same episodes.

    result = evaluate(make_env(cfg.env), greedy_policy_from_checkpoint(cfg, path), episodes=10, seed=10_000)
    print(result.mean_return, result.crash_rate)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from actors.policies import ConstantPolicy, RandomPolicy, behaviour_policy
from common.config import RunConfig
from common.envs import crashed, env_spec, make_env, stay_action
from common.weights import load_checkpoint

__all__ = ["EvalResult", "play_episode", "evaluate", "greedy_policy_from_checkpoint", "baseline_policy", "evaluate_run"]


@dataclass(frozen=True)
class EvalResult:
    policy: str
    episodes: int
    mean_return: float
    std_return: float
    crash_rate: float
    mean_length: float

    def as_dict(self) -> dict:
        return asdict(self)


def play_episode(env, policy, seed: int) -> tuple[float, int, bool]:
    """One episode reset with ``seed``: (return, length, crashed)."""
    obs, _ = env.reset(seed=seed)
    total, length, done, info = 0.0, 0, False, {}
    while not done:
        action, _ = policy.select_action(np.asarray(obs, dtype=np.float32))
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        length += 1
        done = terminated or truncated
    return total, length, crashed(info)


def evaluate(env, policy, episodes: int, seed: int, name: str = "policy", progress=None) -> EvalResult:
    """Run ``episodes`` episodes, episode k reset with ``seed + k``."""
    returns, lengths, crashes = [], [], []
    for k in range(episodes):
        total, length, crash = play_episode(env, policy, seed + k)
        returns.append(total)
        lengths.append(length)
        crashes.append(crash)
        if progress is not None:
            progress(1)
    r = np.asarray(returns)
    return EvalResult(name, episodes, float(r.mean()), float(r.std()), float(np.mean(crashes)),
                      float(np.mean(lengths)))


def greedy_policy_from_checkpoint(cfg: RunConfig, path: str | Path, env):
    state, _meta = load_checkpoint(path)
    obs_shape, n_actions = env_spec(env)
    policy = behaviour_policy(cfg, obs_shape, n_actions, seed=cfg.eval.seed, greedy=True)
    policy.net.load_state_dict(state)
    return policy


def baseline_policy(env, seed: int = 0):
    """Always-stay for lane switching; uniform random for envs without a 'stay' action."""
    stay = stay_action(env)
    if stay is not None:
        return "always-stay", ConstantPolicy(stay)
    return "random", RandomPolicy(env_spec(env)[1], seed)


def evaluate_run(cfg: RunConfig, checkpoint: str | Path, progress=None) -> list[EvalResult]:
    """The trained policy and the baseline beside it, on the same seeds."""
    env = make_env(cfg.env)
    trained = evaluate(env, greedy_policy_from_checkpoint(cfg, checkpoint, env), cfg.eval.episodes,
                       cfg.eval.seed, f"{cfg.algo} (greedy)", progress)
    name, base = baseline_policy(env, cfg.eval.seed)
    baseline = evaluate(env, base, cfg.eval.episodes, cfg.eval.seed, name, progress)
    env.close()
    return [trained, baseline]
