"""What a well-formed message must also mean before a role uses it.

Decoding (common/bus/wire.py) proves the bytes parse and the arrays hold together;
these checks prove the contents fit the run: actions in the env's range, every
float finite, rewards and observations within the run's bounds (``--limits.*``),
dtypes and shapes the env's, pieces no longer than a piece can be, actor ids the run
assigned, weights with the network's names and shapes and a version that can follow
the current one (or, for a late joiner's first, one the run can reach), generations
that match the run's config. Each raises :class:`~lanebus.common.bus.wire.WireError` with a ``kind``, which the
Bus counts by reason (``bus/dropped/<kind>``) and the message is never used.

    limits = RolloutLimits.for_run(cfg, obs_shape, n_actions, max_episode_steps)
    check_rollout_contents(msg, arrays, limits)
    check_weights(msg, reference_shapes, held_version)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lanebus.common.bus.wire import WireError, to_numpy
from lanebus.common.config.run import LimitsConfig

__all__ = ["RolloutLimits", "accepted_actor_ids", "MAX_SEQ_JUMP", "check_rollout_contents", "check_weights",
           "check_generation", "MAX_VERSION_STEP", "max_episode_steps", "version_ceiling"]

# A broadcast may skip versions (a chunk of updates can cross several), but never by more than this.
MAX_VERSION_STEP = 10_000
# Pieces an actor's sequence number may skip at once (lost in transit); a bigger jump is forged or garbage.
MAX_SEQ_JUMP = 1000
# Episode length when the env declares none.
DEFAULT_EPISODE_LIMIT = 100_000
# Magnitude bounds of rewards and observations when no run config gives them (--limits.*'s defaults).
DEFAULT_MAX_REWARD = LimitsConfig().max_reward
DEFAULT_MAX_OBSERVATION = LimitsConfig().max_observation


def accepted_actor_ids(cfg) -> int:
    """How many actor ids (0..N-1) a run takes data from: ``--actor-ids``, else its actor count."""
    from lanebus.common.config import auto_actor_count

    return cfg.actor_ids or auto_actor_count(cfg.actors)


def version_ceiling(cfg) -> int:
    """The highest policy version a run of ``cfg.steps`` env steps can publish, MAX_VERSION_STEP to spare: every
    algorithm's version counts updates, batches or generations, each of at least one env step, except DQN's,
    at most ``dqn.updates_per_step`` updates per env step. What bounds the first weights a late joiner is
    given, which no version held bounds."""
    per_step = max(1.0, float(cfg.dqn.updates_per_step)) if cfg.algo == "dqn" else 1.0
    return int(cfg.steps * per_step) + MAX_VERSION_STEP


def max_episode_steps(env) -> int:
    """The env's time limit in steps (its spec's, or lane switching's duration), else DEFAULT_EPISODE_LIMIT."""
    spec = getattr(env, "spec", None)
    if spec is not None and spec.max_episode_steps:
        return int(spec.max_episode_steps)
    config = getattr(env.unwrapped, "config", None)
    if isinstance(config, dict) and config.get("duration"):
        return int(config["duration"] * config.get("policy_frequency", 1))
    return DEFAULT_EPISODE_LIMIT


@dataclass(frozen=True)
class RolloutLimits:
    obs_shape: tuple[int, ...]
    n_actions: int
    actors: int             # actor ids are 0..actors-1 (the launcher assigns them)
    piece_steps: int        # the most transitions one piece may hold
    episode_steps: int      # the most steps an episode may have
    masks: bool | None = None  # pieces must carry action masks (True), must not (False), or either (None)
    max_reward: float = DEFAULT_MAX_REWARD            # |reward| of every step (--limits.max-reward)
    max_observation: float = DEFAULT_MAX_OBSERVATION  # |value| of every observation (--limits.max-observation)

    @classmethod
    def for_run(cls, cfg, obs_shape, n_actions: int, episode_steps: int, unroll: int) -> "RolloutLimits":
        return cls(tuple(obs_shape), int(n_actions), accepted_actor_ids(cfg),
                   unroll if unroll > 0 else episode_steps, episode_steps, bool(cfg.env.mask_no_ops),
                   float(cfg.limits.max_reward), float(cfg.limits.max_observation))


_FLOAT32 = np.dtype(np.float32)


def _finite(name: str, a: np.ndarray) -> None:
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise WireError("not_finite", f"{name} holds NaN or infinite values")


def _bounded(name: str, a: np.ndarray, bound: float, kind: str, flag: str) -> None:
    """WireError ``not_finite`` for NaN or inf, ``kind`` for a magnitude above ``bound``."""
    if a.size == 0:
        return
    lo, hi = float(a.min()), float(a.max())  # NaN anywhere makes both NaN
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise WireError("not_finite", f"{name} holds NaN or infinite values")
    if lo < -bound or hi > bound:
        raise WireError(kind, f"{name} in [{lo:.3g}, {hi:.3g}]; at most {bound:g} in magnitude ({flag})")


def check_rollout_contents(msg, arrays: dict[str, np.ndarray], limits: RolloutLimits) -> None:
    """WireError unless the Rollout's contents fit the run (its arrays already hold together)."""
    if msg.actor_id >= limits.actors:
        raise WireError("unknown_actor", f"actor_id {msg.actor_id}; this run's actors are 0..{limits.actors - 1}")
    t = len(arrays["actions"])
    if t > limits.piece_steps:
        raise WireError("piece_too_long", f"{t} steps in one piece; at most {limits.piece_steps}")
    if msg.step_offset + t > limits.episode_steps:
        raise WireError("piece_too_long", f"steps {msg.step_offset}..{msg.step_offset + t} beyond an episode's "
                                          f"{limits.episode_steps}")
    actions = arrays["actions"]
    if actions.dtype.kind not in "iu":
        raise WireError("bad_dtype", f"actions are {actions.dtype.name}, not integers")
    if actions.min() < 0 or actions.max() >= limits.n_actions:
        raise WireError("bad_action", f"actions in [{actions.min()}, {actions.max()}]; the env has "
                                      f"{limits.n_actions} (0..{limits.n_actions - 1})")
    masks = arrays.get("action_masks")
    if limits.masks is not None and (masks is not None) != limits.masks:
        raise WireError("bad_mask", "a piece without action masks in a run that masks (env.mask_no_ops)" if limits.masks
                        else "a piece with action masks in a run that does not mask (env.mask_no_ops false)")
    if masks is not None:
        if masks.dtype.name != "uint8" or masks.shape[1] != limits.n_actions:
            raise WireError("bad_mask", f"action_masks are {masks.dtype.name} of shape {masks.shape}; expected "
                                        f"uint8 of shape ({t + 1}, {limits.n_actions})")
        if masks.max() > 1 or not masks.any(axis=1).all():
            raise WireError("bad_mask", "action_masks must be 0/1 with at least one allowed action per step")
        if not masks[np.arange(t), actions].all():
            raise WireError("bad_mask", "an action its own step's mask rules out")
    for name in ("observations", "rewards", "log_probs"):
        if arrays[name].dtype != _FLOAT32:  # not dtype.name, which builds a string (5 µs) on every call
            raise WireError("bad_dtype", f"{name} are {arrays[name].dtype.name}, not float32")
    _bounded("observations", arrays["observations"], limits.max_observation, "obs_out_of_range",
             "--limits.max-observation")
    _bounded("rewards", arrays["rewards"], limits.max_reward, "reward_out_of_range", "--limits.max-reward")
    _finite("log_probs", arrays["log_probs"])
    if (arrays["log_probs"] > 1e-6).any():
        raise WireError("bad_log_prob", "a behaviour log-probability above 0")
    if not math.isfinite(msg.episode_return):
        raise WireError("not_finite", f"episode_return {msg.episode_return}")
    if abs(msg.episode_return) > limits.max_reward * limits.episode_steps:
        raise WireError("reward_out_of_range", f"episode_return {msg.episode_return:.3g}; at most "
                                               f"{limits.episode_steps} steps of --limits.max-reward {limits.max_reward:g}")
    if msg.terminated and msg.truncated:
        raise WireError("bad_rollout", "a piece cannot be both terminated and truncated")


def check_weights(msg, reference: dict[str, tuple[int, ...]], held_version: int | None,
                  algo: str | None = None, ceiling: int | None = None) -> None:
    """WireError unless ``msg`` has the network's tensor names and shapes, finite float32 values, the run's
    algo, and (when ``held_version`` is given) a version at most MAX_VERSION_STEP above it (older
    versions are the caller's to ignore), and (when ``ceiling`` is given: :func:`version_ceiling`) one at
    most that."""
    if algo is not None and msg.algo != algo:
        raise WireError("weights_mismatch", f"weights for algo {msg.algo!r}, this run trains {algo!r}")
    if held_version is not None and msg.version > held_version + MAX_VERSION_STEP:
        raise WireError("bad_version", f"version {msg.version} cannot follow {held_version} "
                                       f"(at most {MAX_VERSION_STEP} ahead)")
    if ceiling is not None and msg.version > ceiling:
        raise WireError("bad_version", f"version {msg.version}; a run of this budget reaches at most {ceiling}")
    names = [t.name for t in msg.tensors]
    if sorted(names) != sorted(reference) or len(set(names)) != len(names):
        raise WireError("weights_mismatch", f"tensors {sorted(names)} != network's {sorted(reference)}")
    for t in msg.tensors:
        a = to_numpy(t.array)
        if tuple(a.shape) != tuple(reference[t.name]):
            raise WireError("weights_mismatch", f"{t.name}: shape {tuple(a.shape)} != {tuple(reference[t.name])}")
        if a.dtype.name != "float32":
            raise WireError("bad_dtype", f"{t.name} is {a.dtype.name}, not float32")
        _finite(t.name, a)


def check_generation(msg, expected: dict, base_seed: int, prev_base_seed: int, newest: int) -> None:
    """WireError unless a Generation matches the run's search config (``expected``: population, sigma,
    antithetic, actors, episodes_per_candidate, evaluate_center), carries the seeds the run's seed
    gives its number, finite coefficients of the right length, and is at most MAX_VERSION_STEP ahead."""
    for name, value in expected.items():
        got = getattr(msg, name)
        if (abs(got - value) > 1e-6 * max(1.0, abs(value))) if isinstance(value, float) else got != value:
            raise WireError("bad_generation", f"{name} {got!r}; this run's is {value!r}")
    if msg.generation > max(newest, 0) + MAX_VERSION_STEP:
        raise WireError("bad_version", f"generation {msg.generation}, the newest seen is {newest}")
    if msg.base_seed != base_seed or (msg.generation > 0 and msg.prev_base_seed != prev_base_seed):
        raise WireError("bad_generation", f"seeds {msg.base_seed}/{msg.prev_base_seed} are not generation "
                                          f"{msg.generation}'s")
    c = np.asarray(msg.prev_coefficients, np.float64)
    if msg.generation > 0 and c.size != expected["population"]:
        raise WireError("bad_generation", f"{c.size} coefficients for a population of {expected['population']}")
    if not (np.isfinite(c).all() and math.isfinite(msg.prev_decay) and 0 <= msg.prev_decay < 1):
        raise WireError("not_finite", "coefficients or decay are not finite numbers (decay in [0, 1))")
