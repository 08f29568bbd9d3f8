"""Network weights <-> the Weights message, and safe checkpoints (safetensors).

No pickle: weights cross the bus as raw tensors in the schema and are saved
with safetensors. torch is imported only by what makes or returns torch tensors:
an actor loads weights (:func:`load_into`, :func:`arrays_from_message`) and reads
checkpoints (``load_checkpoint(path, arrays=True)``) in numpy.

    >>> net = torch.nn.Linear(2, 1)
    >>> msg = to_message(net.state_dict(), version=3, algo="dqn")
    >>> sorted(from_message(msg)), msg.version
    (['bias', 'weight'], 3)
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lanebus.common.bus.wire import Tensor, Weights, WireError, from_numpy, to_numpy

if TYPE_CHECKING:
    import torch

__all__ = ["to_message", "from_message", "arrays_from_message", "load_into", "save_checkpoint", "load_checkpoint"]


def to_message(state_dict: dict[str, torch.Tensor], version: int, algo: str, updates: int = 0) -> Weights:
    """``state_dict``: torch tensors (a learner's) or numpy arrays (an actor's numpy network's)."""
    tensors = [Tensor(name=k, array=from_numpy(v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v)))
               for k, v in state_dict.items()]
    return Weights(version=version, algo=algo, tensors=tensors, wall_time=time.time(), learner_updates=updates)


def from_message(msg: Weights) -> dict[str, torch.Tensor]:
    import torch

    return {k: torch.from_numpy(v) for k, v in arrays_from_message(msg).items()}


def arrays_from_message(msg: Weights) -> dict[str, np.ndarray]:
    """The message's tensors as numpy arrays of their own (writable), by name."""
    return {t.name: np.array(to_numpy(t.array)) for t in msg.tensors}


def load_into(net, msg: Weights) -> None:
    """Load a Weights message into ``net`` (a common/numpy_networks.py network, or a torch module); WireError if
    names or shapes do not match."""
    state = arrays_from_message(msg) if not hasattr(net, "parameters") else from_message(msg)
    own = net.state_dict()
    if set(state) != set(own):
        raise WireError("weights_mismatch", f"tensors {sorted(state)} != network's {sorted(own)}")
    for k, v in state.items():
        if tuple(v.shape) != tuple(own[k].shape):
            raise WireError("weights_mismatch", f"{k}: shape {tuple(v.shape)} != {tuple(own[k].shape)}")
    net.load_state_dict(state)


def save_checkpoint(path: str | Path, state_dict: dict[str, torch.Tensor], meta: dict) -> None:
    """A safetensors file; ``meta`` (JSON-able) goes in its header. Written atomically: into a temporary file in
    the same folder, flushed to disk, then renamed onto ``path`` (the launcher takes a checkpoint that exists
    as a finished run's, so a crash or a full disk mid-write must leave none, or the one before, there)."""
    from safetensors.torch import save_file

    path = Path(path)
    tensors = {k: v.detach().cpu().contiguous() for k, v in state_dict.items()}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        save_file(tensors, str(tmp), metadata={"lanebus": json.dumps(meta, sort_keys=True)})
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # the rename itself, on disk
        folder = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(folder)
    except OSError:
        pass
    finally:
        os.close(folder)


def load_checkpoint(path: str | Path, arrays: bool = False) -> tuple[dict, dict]:
    """The tensors (``arrays``: numpy arrays, torch not imported) and lanebus's header of a safetensors
    checkpoint; ValueError, one line, for a file that is not one (FileNotFoundError for none)."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="np" if arrays else "pt") as f:
            meta = json.loads((f.metadata() or {}).get("lanebus", "{}"))
            return {k: f.get_tensor(k) for k in f.keys()}, meta
    except SafetensorError as exc:
        raise ValueError(f"{str(path)!r} is not a safetensors checkpoint ({exc})") from None
