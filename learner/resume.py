"""The learner's resume state: everything it needs to come back after a crash, in one safetensors file.

Networks, optimizers (Adam's moments and step counts), the torch and numpy random states and
the learner's counters, written atomically (a temporary file, then ``os.replace``) so a crash
while writing leaves the previous state whole. Tensors go in the safetensors body, everything
else in its JSON header: no pickle.

    state = ResumeState()
    state.add_module("q", net); state.add_optimizer("opt", adam); state.meta["updates"] = 12
    state.save("runs/x/resume.safetensors")
    back = ResumeState.load("runs/x/resume.safetensors")
    back.load_module("q", net); back.load_optimizer("opt", adam)
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

__all__ = ["ResumeState", "ResumeError"]

FORMAT = 1


class ResumeError(RuntimeError):
    """A resume file that is missing, truncated or from another run shape."""


class ResumeState:
    def __init__(self, tensors: dict[str, torch.Tensor] | None = None, meta: dict | None = None):
        self.tensors: dict[str, torch.Tensor] = dict(tensors or {})
        self.meta: dict = dict(meta or {})

    # --- writing -------------------------------------------------------------------------------
    def add_module(self, name: str, module: torch.nn.Module) -> None:
        self.add_tensors(name, module.state_dict())

    def add_tensors(self, name: str, tensors: dict[str, torch.Tensor]) -> None:
        for k, v in tensors.items():
            self.tensors[f"{name}/{k}"] = v.detach().cpu().clone().contiguous()
        self.meta.setdefault("_groups", {})[name] = sorted(tensors)

    def add_optimizer(self, name: str, opt: torch.optim.Optimizer) -> None:
        """Per-parameter state tensors in the body; param_groups and scalar state in the header."""
        sd = opt.state_dict()
        scalars: dict[str, dict] = {}
        for idx, per_param in sd["state"].items():
            for k, v in per_param.items():
                if torch.is_tensor(v):
                    self.tensors[f"{name}/state/{idx}/{k}"] = v.detach().cpu().clone().contiguous()
                else:
                    scalars.setdefault(str(idx), {})[k] = v
        self.meta.setdefault("_optimizers", {})[name] = {"param_groups": sd["param_groups"], "scalars": scalars,
                                                         "params": sorted(int(i) for i in sd["state"])}

    def add_torch_rng(self) -> None:
        self.tensors["_rng/torch"] = torch.get_rng_state()

    def save(self, path: str | Path) -> None:
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        save_file(self.tensors, str(tmp), metadata={"lanebus_resume": json.dumps({**self.meta, "_format": FORMAT})})
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)

    # --- reading -------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> "ResumeState":
        path = Path(path)
        if not path.is_file():
            raise ResumeError(f"no resume state at {path}")
        try:
            with safe_open(str(path), framework="pt") as f:
                meta = json.loads((f.metadata() or {}).get("lanebus_resume", "null"))
            tensors = load_file(str(path))
        except Exception as exc:  # safetensors raises its own errors for truncated or garbage files
            raise ResumeError(f"{path} is not a readable resume state ({exc})") from exc
        if not isinstance(meta, dict) or meta.get("_format") != FORMAT:
            raise ResumeError(f"{path} is not a lanebus resume state of format {FORMAT}")
        return cls(tensors, meta)

    def group(self, name: str) -> dict[str, torch.Tensor]:
        names = self.meta.get("_groups", {}).get(name)
        if names is None:
            raise ResumeError(f"the resume state has no {name!r}")
        return {k: self.tensors[f"{name}/{k}"] for k in names}

    def load_module(self, name: str, module: torch.nn.Module) -> None:
        try:
            module.load_state_dict(self.group(name))
        except RuntimeError as exc:  # names or shapes of another network
            raise ResumeError(f"the resume state's {name!r} does not fit this run's network: {exc}") from exc

    def load_optimizer(self, name: str, opt: torch.optim.Optimizer) -> None:
        info = self.meta.get("_optimizers", {}).get(name)
        if info is None:
            raise ResumeError(f"the resume state has no optimizer {name!r}")
        state: dict[int, dict] = {}
        for idx in info["params"]:
            per = dict(info["scalars"].get(str(idx), {}))
            prefix = f"{name}/state/{idx}/"
            per.update({k[len(prefix):]: v for k, v in self.tensors.items() if k.startswith(prefix)})
            state[idx] = per
        opt.load_state_dict({"state": state, "param_groups": info["param_groups"]})

    def load_torch_rng(self) -> None:
        if "_rng/torch" in self.tensors:
            torch.set_rng_state(self.tensors["_rng/torch"])


def numpy_rng_state(rng: np.random.Generator) -> dict:
    """A Generator's state as JSON (PCG64's integers are Python ints, which JSON keeps exact)."""
    return rng.bit_generator.state


def set_numpy_rng_state(rng: np.random.Generator, state: dict) -> None:
    rng.bit_generator.state = state


__all__ += ["numpy_rng_state", "set_numpy_rng_state"]
