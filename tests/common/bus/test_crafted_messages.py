"""Crafted arrays and contents: every decode failure is a WireError with a kind, never numpy's bare ValueError; a
finite but huge reward or observation is refused by the run's bounds; a weights version the run cannot reach is
refused."""

import numpy as np
import pytest

from lanebus.common.bus import wire
from lanebus.common.bus.validation import (
    MAX_VERSION_STEP,
    RolloutLimits,
    check_rollout_contents,
    check_weights,
    version_ceiling,
)
from lanebus.common.config import ConfigError, DQNConfig, LimitsConfig, RunConfig
from tests.helpers import crafted_arrays

CRAFTED = crafted_arrays()


def _rollout(t=3, reward=0.5, obs=0.1, episode_return=0.0):
    return wire.Rollout(
        actor_id=0, seq=0, episode_return=episode_return,
        observations=wire.from_numpy(np.full((t + 1, 4), obs, np.float32)),
        actions=wire.from_numpy(np.zeros(t, np.int64)),
        rewards=wire.from_numpy(np.full(t, reward, np.float32)),
        log_probs=wire.from_numpy(np.full(t, -0.5, np.float32)))


def _weights(array: wire.Array, version=1):
    return wire.Weights(version=version, algo="dqn", tensors=[wire.Tensor(name="w", array=array)])


@pytest.mark.parametrize("name", sorted(CRAFTED))
def test_a_crafted_array_is_a_wire_error_with_a_kind(name):
    with pytest.raises(wire.WireError) as exc:
        wire.to_numpy(wire.Array(**CRAFTED[name]))
    assert exc.value.kind in ("bad_shape", "bad_dtype")
    assert type(exc.value) is wire.WireError


@pytest.mark.parametrize("name", sorted(CRAFTED))
def test_a_crafted_array_in_any_field_of_a_rollout_or_weights_is_a_wire_error(name):
    for field in ("observations", "actions", "rewards", "log_probs", "action_masks"):
        msg = _rollout()
        getattr(msg, field).CopyFrom(wire.Array(**CRAFTED[name]))
        decoded = wire.decode("Rollout", wire.encode(msg))  # it crossed the bus
        with pytest.raises(wire.WireError):
            wire.check_rollout(decoded)
    weights = wire.decode("Weights", wire.encode(_weights(wire.Array(**CRAFTED[name]))))
    with pytest.raises(wire.WireError):
        check_weights(weights, {"w": (1,)}, None, "dqn")


def test_empty_and_scalar_arrays_still_decode():
    assert wire.to_numpy(wire.Array(dtype="float32", shape=[0, 1000], data=b"")).shape == (0, 1000)
    assert wire.to_numpy(wire.from_numpy(np.float32(2.5))) == np.float32(2.5)


def _limits(**kw):
    return RolloutLimits((4,), 2, 1, 8, 100, **kw)


def test_rewards_and_observations_beyond_the_bounds_are_refused_by_reason():
    limits = _limits()  # the defaults: 1e6 each
    check_rollout_contents(m := _rollout(reward=1e5, obs=-1e5), wire.rollout_arrays(m), limits)
    for msg, kind in [(_rollout(reward=1e30), "reward_out_of_range"), (_rollout(reward=-2e6), "reward_out_of_range"),
                      (_rollout(obs=1e30), "obs_out_of_range"), (_rollout(obs=float("nan")), "not_finite"),
                      (_rollout(reward=float("inf")), "not_finite"),
                      (_rollout(episode_return=1e30), "reward_out_of_range")]:
        with pytest.raises(wire.WireError) as exc:
            check_rollout_contents(msg, wire.rollout_arrays(msg), limits)
        assert exc.value.kind == kind, msg
    tight = _limits(max_reward=1.0, max_observation=0.05)
    for msg, kind in [(_rollout(reward=2.0, obs=0.01), "reward_out_of_range"), (_rollout(obs=0.1), "obs_out_of_range")]:
        with pytest.raises(wire.WireError, match="--limits.max-") as exc:
            check_rollout_contents(msg, wire.rollout_arrays(msg), tight)
        assert exc.value.kind == kind


def test_the_bounds_come_from_the_runs_limits_options():
    cfg = RunConfig(limits=LimitsConfig(max_reward=10.0, max_observation=5.0))
    limits = RolloutLimits.for_run(cfg, (4,), 2, 100, 8)
    assert (limits.max_reward, limits.max_observation) == (10.0, 5.0)
    assert RolloutLimits.for_run(RunConfig(), (4,), 2, 100, 8).max_reward == 1e6
    with pytest.raises(ConfigError, match="--limits.max-reward 0.0 is out of range"):
        LimitsConfig(max_reward=0.0)


def test_a_weights_version_above_the_runs_ceiling_is_refused():
    cfg = RunConfig(steps=1000, dqn=DQNConfig(updates_per_step=4.0))
    assert version_ceiling(cfg) == 4000 + MAX_VERSION_STEP
    assert version_ceiling(RunConfig(algo="ppo", steps=1000)) == 1000 + MAX_VERSION_STEP
    ok = _weights(wire.from_numpy(np.zeros(1, np.float32)), version=version_ceiling(cfg))
    check_weights(ok, {"w": (1,)}, None, "dqn", ceiling=version_ceiling(cfg))
    ok.version += 1
    with pytest.raises(wire.WireError, match="reaches at most") as exc:
        check_weights(ok, {"w": (1,)}, None, "dqn", ceiling=version_ceiling(cfg))
    assert exc.value.kind == "bad_version"
