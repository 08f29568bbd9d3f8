"""Network weights <-> the Weights message, and safe checkpoints (safetensors).

No pickle: weights cross the bus as raw tensors in the schema and are saved
with safetensors.

    >>> net = torch.nn.Linear(2, 1)
    >>> msg = to_message(net.state_dict(), version=3, algo="dqn")
    >>> sorted(from_message(msg)), msg.version
    (['bias', 'weight'], 3)
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from lanebus.common.bus.wire import Tensor, Weights, WireError, from_numpy, to_numpy

__all__ = ["to_message", "from_message", "load_into", "save_checkpoint", "load_checkpoint"]


def to_message(state_dict: dict[str, torch.Tensor], version: int, algo: str, updates: int = 0) -> Weights:
    tensors = [Tensor(name=k, array=from_numpy(v.detach().cpu().numpy())) for k, v in state_dict.items()]
    return Weights(version=version, algo=algo, tensors=tensors, wall_time=time.time(), learner_updates=updates)


def from_message(msg: Weights) -> dict[str, torch.Tensor]:
    return {t.name: torch.from_numpy(np.array(to_numpy(t.array))) for t in msg.tensors}


def load_into(module: torch.nn.Module, msg: Weights) -> None:
    """Load a Weights message into ``module``; WireError if names or shapes do not match."""
    state = from_message(msg)
    own = module.state_dict()
    if set(state) != set(own):
        raise WireError("weights_mismatch", f"tensors {sorted(state)} != network's {sorted(own)}")
    for k, v in state.items():
        if tuple(v.shape) != tuple(own[k].shape):
            raise WireError("weights_mismatch", f"{k}: shape {tuple(v.shape)} != {tuple(own[k].shape)}")
    module.load_state_dict(state)


def save_checkpoint(path: str | Path, state_dict: dict[str, torch.Tensor], meta: dict) -> None:
    """A safetensors file; ``meta`` (JSON-able) goes in its header."""
    tensors = {k: v.detach().cpu().contiguous() for k, v in state_dict.items()}
    save_file(tensors, str(path), metadata={"lanebus": json.dumps(meta, sort_keys=True)})


def load_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], dict]:
    """The tensors and lanebus's header of a safetensors checkpoint; ValueError, one line, for a file that is
    not one (FileNotFoundError for none)."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = json.loads((f.metadata() or {}).get("lanebus", "{}"))
        return load_file(str(path)), meta
    except SafetensorError as exc:
        raise ValueError(f"{str(path)!r} is not a safetensors checkpoint ({exc})") from None
