"""Encoding and decoding of bus messages: the only code that turns arrays into bytes.

Every message type is a protobuf class from ``lanebus.proto``; arrays travel as
raw little-endian bytes with dtype and shape.

    >>> a = np.arange(6, dtype=np.float32).reshape(2, 3)
    >>> np.array_equal(to_numpy(from_numpy(a)), a)
    True
    >>> decode("Control", encode(Control(command=Control.STOP))).command == Control.STOP
    True
"""

from __future__ import annotations

import math

import numpy as np
from google.protobuf.message import DecodeError

from lanebus.common.bus.lanebus_pb2 import (
    Array,
    Control,
    Credit,
    Fitness,
    Generation,
    Metrics,
    Rollout,
    Tensor,
    Weights,
)

__all__ = [
    "Array", "Control", "Credit", "Fitness", "Generation", "Metrics", "Rollout", "Tensor", "Weights",
    "MESSAGE_TYPES", "MAX_DIMS", "MAX_ELEMENTS", "WireError", "from_numpy", "to_numpy", "encode", "decode",
    "check_rollout", "rollout_arrays",
]

MESSAGE_TYPES = {cls.DESCRIPTOR.name: cls for cls in (Rollout, Weights, Metrics, Credit, Control, Generation,
                                                       Fitness)}

# dtypes allowed on the wire; anything else is a malformed message.
_DTYPES = {"float32", "float64", "float16", "int8", "int16", "int32", "int64", "uint8",
           "uint16", "uint32", "uint64", "bool"}
_LITTLE = {name: np.dtype(name).newbyteorder("<") for name in _DTYPES}  # each as the wire's bytes hold it
# An array's bounds, checked before numpy sees its shape: numpy takes at most 64 dimensions and raises a
# ValueError, not a WireError, for more, or for a shape whose element count overflows.
MAX_DIMS = 32
MAX_ELEMENTS = 2**40


class WireError(ValueError):
    """A message that cannot be decoded or does not hold together; ``kind`` names why."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


def from_numpy(array) -> Array:
    a = np.asarray(array)
    if a.dtype.name not in _DTYPES:
        raise WireError("bad_dtype", f"dtype {a.dtype.name} cannot travel; use one of {sorted(_DTYPES)}")
    little = a.astype(a.dtype.newbyteorder("<"), copy=False)
    return Array(dtype=a.dtype.name, shape=list(a.shape), data=np.ascontiguousarray(little).tobytes())


def to_numpy(msg: Array) -> np.ndarray:
    """A read-only view (no copy) of the array's bytes; WireError, never another error, if they do not fit.

    The shape is bounded before numpy sees it (at most MAX_DIMS dimensions, at most MAX_ELEMENTS elements
    even when one dimension is 0), so a crafted one ("array is too big", 65 dimensions) is a WireError too.
    Every piece's four arrays come through here on the learner's delivery thread, so it keeps to
    Python ints and a looked-up dtype (``np.prod`` and ``np.dtype(name)`` took 2/3 of its 22 µs).
    """
    dtype = _LITTLE.get(msg.dtype)
    if dtype is None:
        raise WireError("bad_dtype", f"unknown dtype {msg.dtype[:40]!r}")
    shape = tuple(msg.shape)  # unsigned on the wire: no negative dimension gets here
    if len(shape) > MAX_DIMS:
        raise WireError("bad_shape", f"{len(shape)} dimensions; at most {MAX_DIMS}")
    data = msg.data
    n = math.prod(shape)
    if len(data) != n * dtype.itemsize:
        raise WireError("bad_shape", f"{len(data)} bytes for shape {shape[:8]} of {msg.dtype}")
    if n == 0 and math.prod(d or 1 for d in shape) > MAX_ELEMENTS:  # empty, yet numpy would overflow on it
        raise WireError("bad_shape", f"shape {shape[:8]} holds more than {MAX_ELEMENTS} elements")
    try:
        return np.frombuffer(data, dtype=dtype).reshape(shape)
    except ValueError as exc:  # nothing known reaches here; a crafted array must never raise anything else
        raise WireError("bad_shape", f"shape {shape[:8]} of {msg.dtype}: {exc}") from None


def encode(message) -> bytes:
    return message.SerializeToString()


def decode(type_name: str, payload: bytes):
    """Parse ``payload`` as the named message type; WireError if it does not parse."""
    cls = MESSAGE_TYPES.get(type_name)
    if cls is None:
        raise WireError("unknown_type", f"{type_name!r} is not one of {sorted(MESSAGE_TYPES)}")
    msg = cls()
    try:
        msg.ParseFromString(bytes(payload))
    except (DecodeError, RuntimeWarning, ValueError) as exc:
        raise WireError("undecodable", f"{type_name}: {exc}") from exc
    return msg


def rollout_arrays(msg: Rollout) -> dict[str, np.ndarray]:
    """The arrays of a rollout, checked to hold together (T actions, T+1 observations, and, when the piece has
    them, T+1 rows of action masks)."""
    arrays = {
        "observations": to_numpy(msg.observations),
        "actions": to_numpy(msg.actions),
        "rewards": to_numpy(msg.rewards),
        "log_probs": to_numpy(msg.log_probs),
    }
    t = arrays["actions"].shape[0] if arrays["actions"].ndim == 1 else -1
    if t < 1:
        raise WireError("bad_rollout", f"actions must be a non-empty vector, got {arrays['actions'].shape}")
    if arrays["observations"].ndim < 1 or arrays["observations"].shape[0] != t + 1:
        raise WireError("bad_rollout", f"{arrays['observations'].shape[:1]} observations for {t} actions")
    for name in ("rewards", "log_probs"):
        if arrays[name].shape != (t,):
            raise WireError("bad_rollout", f"{name} has shape {arrays[name].shape}, expected ({t},)")
    if msg.HasField("action_masks"):
        masks = to_numpy(msg.action_masks)
        if masks.ndim != 2 or masks.shape[0] != t + 1:
            raise WireError("bad_rollout", f"action_masks has shape {masks.shape}, expected ({t + 1}, n_actions)")
        arrays["action_masks"] = masks
    return arrays


def check_rollout(msg: Rollout, obs_shape: tuple[int, ...] | None = None) -> dict[str, np.ndarray]:
    """:func:`rollout_arrays` plus an observation-shape check against the learner's env."""
    arrays = rollout_arrays(msg)
    if obs_shape is not None and tuple(arrays["observations"].shape[1:]) != tuple(obs_shape):
        raise WireError("obs_mismatch",
                        f"observation shape {arrays['observations'].shape[1:]} != env's {tuple(obs_shape)}")
    return arrays
