import numpy as np
import pytest

from lanebus.common.bus import wire
from lanebus.common.bus.wire import WireError


def _rollout(t=3, obs_shape=(5, 5)):
    return wire.Rollout(
        actor_id=2, episode_id=7, seq=11, policy_version=4, step_offset=8,
        observations=wire.from_numpy(np.random.rand(t + 1, *obs_shape).astype(np.float32)),
        actions=wire.from_numpy(np.arange(t, dtype=np.int64)),
        rewards=wire.from_numpy(np.linspace(0, 1, t, dtype=np.float32)),
        log_probs=wire.from_numpy(np.full(t, -0.1, np.float32)),
        terminated=True, episode_return=3.5, crashed=True, wall_time=1.5, actor_env_steps=99)


@pytest.mark.parametrize("dtype", ["float32", "float64", "int64", "uint8", "bool", "int32"])
def test_array_round_trip_keeps_dtype_shape_and_values(dtype):
    a = (np.arange(24).reshape(2, 3, 4) % 2).astype(dtype)
    back = wire.to_numpy(wire.decode("Rollout", wire.encode(wire.Rollout(observations=wire.from_numpy(a))))
                         .observations)
    assert back.dtype == a.dtype and back.shape == a.shape and np.array_equal(back, a)


def test_big_endian_input_travels_as_little_endian():
    a = np.arange(4, dtype=">f4")
    msg = wire.from_numpy(a)
    assert msg.data == np.arange(4, dtype="<f4").tobytes()
    assert np.array_equal(wire.to_numpy(msg), a)


def test_every_message_type_round_trips():
    msgs = {
        "Rollout": _rollout(),
        "Weights": wire.Weights(version=3, algo="dqn", learner_updates=150, wall_time=2.0,
                                tensors=[wire.Tensor(name="0.weight", array=wire.from_numpy(np.eye(2, dtype=np.float32)))]),
        "Metrics": wire.Metrics(role="actor", id=1, wall_time=3.0, values={"charts/episodic_return": 12.5}),
        "Credit": wire.Credit(insert_limit=1200, inserted=1000, wall_time=4.0),
        "Control": wire.Control(command=wire.Control.FINISHED, reason="budget", wall_time=5.0),
        "Generation": wire.Generation(generation=4, base_seed=123, population=8, sigma=0.05, antithetic=True,
                                      actors=2, episodes_per_candidate=1, prev_base_seed=99,
                                      prev_coefficients=[0.5, -0.25], wall_time=6.0),
        "Fitness": wire.Fitness(actor_id=1, generation=4, perturbation=3, sign=-1, episode_return=21.5,
                                env_steps=30, seq=9, wall_time=7.0, crashed=True),
    }
    assert set(msgs) == set(wire.MESSAGE_TYPES)
    for name, msg in msgs.items():
        back = wire.decode(name, wire.encode(msg))
        assert back == msg, name
    r = wire.rollout_arrays(wire.decode("Rollout", wire.encode(msgs["Rollout"])))
    assert r["observations"].shape == (4, 5, 5) and r["actions"].tolist() == [0, 1, 2]


def test_garbage_bytes_raise_wire_error_with_a_kind():
    with pytest.raises(WireError) as exc:
        wire.decode("Rollout", b"\xff\xff\xff\xff not protobuf")
    assert exc.value.kind == "undecodable"
    with pytest.raises(WireError, match="unknown_type"):
        wire.decode("Nope", b"")


def test_inconsistent_rollouts_are_rejected():
    bad = _rollout()
    bad.observations.CopyFrom(wire.from_numpy(np.zeros((3, 5, 5), np.float32)))  # T, not T+1
    with pytest.raises(WireError, match="observations for 3 actions"):
        wire.check_rollout(bad)
    short = wire.Array(dtype="float32", shape=[4], data=b"\x00" * 8)
    with pytest.raises(WireError) as exc:
        wire.to_numpy(short)
    assert exc.value.kind == "bad_shape"
    with pytest.raises(WireError) as exc:
        wire.check_rollout(_rollout(), obs_shape=(4,))
    assert exc.value.kind == "obs_mismatch"
    with pytest.raises(WireError, match="bad_dtype"):
        wire.to_numpy(wire.Array(dtype="object", shape=[1], data=b"x"))
