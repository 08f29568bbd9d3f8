"""`lanebus export CHECKPOINT --onnx FILE`: a checkpoint's greedy policy as one ONNX graph, for a stack that runs it
with ONNX Runtime (or any ONNX runtime) and without lanebus, torch or gymnasium.

The graph is the policy ``lanebus eval`` plays (actors/evaluation/evaluate.py ``greedy_policy``): the network of
the checkpoint's algorithm (DQN's Q, dueling or not; the logits of REINFORCE, PPO, hill-climbing and ES), then the
argmax over the allowed actions (the actions a mask rules out get MASKED_LOGIT, as in common/numpy_networks.py).
Its inputs and outputs are in deploy/export/interface.py. The network scales nothing: lane switching's
observations come normalised from the env (its observation config is in the metadata), so the graph takes them
exactly as the env returns them.

The export is checked before the file is written: ONNX Runtime runs the graph on observations of the env, with
the env's masks and with all actions allowed, and must give lanebus's own greedy actions and values.

    done = export_onnx("runs/demo-.../checkpoint.safetensors", "policy.onnx")
    print(done.describe())
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from lanebus.actors.evaluation.evaluate import check_checkpoint_fits
from lanebus.actors.rollout.policies import behaviour_policy
from lanebus.common.bus.weights import load_checkpoint
from lanebus.common.config import LANE_SWITCH_ID, RunConfig
from lanebus.common.config.algorithms import algorithm, hidden_sizes
from lanebus.common.config.options import from_dict, to_dict
from lanebus.common.envs.factory import action_mask, env_spec, make_env
from lanebus.common.numpy_networks import MASKED_LOGIT, masked
from lanebus.deploy.export.interface import (
    ACTION,
    ACTION_MASK,
    INSTALL,
    LOGITS,
    MASK_DESIGN,
    OBSERVATION,
    OPSET,
    OPSETS,
    Q_VALUES,
)

__all__ = ["OnnxMissing", "ExportMismatch", "Exported", "require_onnx", "read_checkpoint", "has_masks",
           "values_name", "action_names", "record_observations", "policy_metadata", "check_graph", "export_onnx"]

CHECK_STEPS = 32  # env observations the graph is checked on before it is written
RTOL, ATOL = 1e-4, 1e-5  # ONNX Runtime's float32 against numpy's: the same sums in another order


class OnnxMissing(ImportError):
    """The onnx or onnxruntime package is not installed."""


class ExportMismatch(RuntimeError):
    """The graph does not act as lanebus's greedy policy on the env's observations."""


@dataclass(frozen=True)
class Exported:
    path: Path
    algo: str
    env_id: str
    opset: int
    inputs: tuple[str, ...]  # "name dtype [N, ...]" each
    outputs: tuple[str, ...]
    actions: tuple[str, ...]
    checked: int  # env observations ONNX Runtime ran the graph on, each with the env's mask and with none

    def describe(self) -> str:
        return (f"wrote {self.path}: the {self.algo} greedy policy for {self.env_id} (ONNX opset {self.opset})\n"
                f"  inputs:  {', '.join(self.inputs)}\n  outputs: {', '.join(self.outputs)}\n"
                f"  actions: {', '.join(self.actions)}\n"
                f"  checked: ONNX Runtime gives lanebus's greedy actions and values on {self.checked} env observations")


def require_onnx() -> None:
    """OnnxMissing, one line naming the install command, unless both onnx and onnxruntime import."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise OnnxMissing(f"the onnx and onnxruntime packages are needed ({exc}): {INSTALL}") from None


def read_checkpoint(path: str | Path) -> tuple[RunConfig, dict[str, np.ndarray], dict]:
    """(run config of its header, tensors, header) of a learner's checkpoint; FileNotFoundError for none,
    ValueError for a file that is not a safetensors checkpoint or has no run config in its header."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    state, header = load_checkpoint(path, arrays=True)
    if not isinstance(header.get("config"), dict):
        raise ValueError(f"{str(path)!r} has no run config in its header: not a checkpoint written by lanebus")
    cfg = from_dict(RunConfig, header["config"])
    algorithm(cfg.algo)
    return cfg, state, header


def has_masks(env) -> bool:
    """Whether the env says which actions do something (lane switching with lanebus's ego): the graph's mask input."""
    return hasattr(env.unwrapped, "action_mask")


def values_name(cfg: RunConfig) -> str:
    return Q_VALUES if algorithm(cfg.algo).acting == "epsilon-greedy" else LOGITS


def action_names(env) -> list[str]:
    """The env's names of its actions in index order (lane switching: LANE_LEFT, IDLE, LANE_RIGHT); else '0', '1', ..."""
    indexes = getattr(getattr(env.unwrapped, "action_type", None), "actions_indexes", None)
    if indexes:
        return [name for name, _ in sorted(indexes.items(), key=lambda kv: kv[1])]
    return [str(a) for a in range(env_spec(env)[1])]


def record_observations(env, steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray | None]:
    """``steps`` observations (float32, stacked) of a uniform random policy's episodes, and the env's action masks
    at each (None for an env without them)."""
    rng, n_actions, maskable = np.random.default_rng(seed), env_spec(env)[1], has_masks(env)
    obs, _ = env.reset(seed=seed)
    observations, masks = [], []
    while len(observations) < steps:
        observations.append(np.asarray(obs, np.float32))
        if maskable:
            masks.append(action_mask(env))
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(n_actions)))
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + len(observations))
    return np.stack(observations), (np.stack(masks) if maskable else None)


def _torch_graph(cfg: RunConfig, obs_shape: tuple[int, ...], n_actions: int, state: dict):
    """The network with the checkpoint's weights, then the masked argmax: a torch module to export."""
    import torch

    from lanebus.common.networks import policy_network, q_network

    hidden = hidden_sizes(cfg)
    net = (q_network(obs_shape, n_actions, hidden, cfg.dqn.dueling) if values_name(cfg) == Q_VALUES
           else policy_network(obs_shape, n_actions, hidden))
    net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in state.items()})

    class GreedyGraph(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net = net

        def forward(self, observation, mask=None):
            values = self.net(observation)
            allowed = values if mask is None else values.masked_fill(~mask, MASKED_LOGIT)
            return allowed.argmax(dim=1), values

    return GreedyGraph().eval()


def _onnx_bytes(graph, obs_shape: tuple[int, ...], n_actions: int, with_mask: bool, values: str, opset: int) -> bytes:
    """torch's TorchScript-based exporter (``dynamo=False``): it needs no onnxscript, and these graphs of
    Gemm and ReLU are what it was built for."""
    import torch

    names = [OBSERVATION, ACTION_MASK] if with_mask else [OBSERVATION]
    example = (torch.zeros(2, *obs_shape), torch.ones(2, n_actions, dtype=torch.bool))[:len(names)]
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore", DeprecationWarning)  # the exporter's notice that dynamo is the default
        torch.onnx.export(graph, example, buf, dynamo=False, input_names=names, output_names=[ACTION, values],
                          dynamic_axes={name: {0: "N"} for name in (*names, ACTION, values)}, opset_version=opset)
    return buf.getvalue()


def _version() -> str:
    try:
        return metadata.version("lanebus")
    except metadata.PackageNotFoundError:
        return "unknown"


def _observation(cfg: RunConfig, env) -> tuple[str, dict]:
    """(kind, config) of the observation: lane switching's option and the scaling its env applies; else the space."""
    if cfg.env.id == LANE_SWITCH_ID:
        return cfg.env.observation, {"observation": cfg.env.observation, "vehicles": cfg.env.vehicles,
                                     "near_gap_m": cfg.env.near_gap_m,
                                     "highway_env": env.unwrapped.config.get("observation", {})}
    return "gymnasium", {"observation_space": str(env.observation_space)}


def policy_metadata(cfg: RunConfig, header: dict, env, checkpoint: str | Path) -> dict[str, str]:
    """The model's metadata_props: what a stack needs to feed the graph and read its answer, and where it came from."""
    obs_shape, n_actions = env_spec(env)
    kind, observation = _observation(cfg, env)
    values = values_name(cfg)
    source = {k: v for k, v in header.items() if k != "config"}
    source.update(file=Path(checkpoint).name, sha256=hashlib.sha256(Path(checkpoint).read_bytes()).hexdigest())
    return {
        "lanebus_version": _version(), "algorithm": cfg.algo, "env_id": cfg.env.id,
        "observation_shape": json.dumps(list(obs_shape)), "observation_dtype": "float32",
        "observation_kind": kind, "observation_config": json.dumps(observation, sort_keys=True, default=str),
        "n_actions": str(n_actions), "action_names": json.dumps(action_names(env)),
        "action_mask": (f"input {ACTION_MASK}: bool [N, {n_actions}], true = allowed, required. " + MASK_DESIGN
                        if has_masks(env) else "none: the env has no action masks"),
        "mask_no_ops": json.dumps(cfg.env.mask_no_ops),
        "outputs": json.dumps({ACTION: f"int64 [N]: argmax of the allowed actions' {values}",
                               values: f"float32 [N, {n_actions}]: the network's output, unmasked"}),
        "run_config": json.dumps(to_dict(cfg), sort_keys=True),
        "checkpoint": json.dumps(source, sort_keys=True, default=str),
    }


def _mismatches(got: np.ndarray, want: np.ndarray, values: np.ndarray) -> int:
    """Rows where the actions differ and so do their values (a tie within float error may go either way)."""
    rows = np.flatnonzero(got != want)
    a, b = values[rows, got[rows]], values[rows, want[rows]]
    return int((np.abs(a - b) > ATOL + RTOL * np.abs(b)).sum())


def check_graph(model: bytes, cfg: RunConfig, state: dict, env, observations: np.ndarray,
                masks: np.ndarray | None) -> None:
    """ExportMismatch unless ONNX Runtime's actions and values on ``observations`` (with ``masks``, and with every
    action allowed) are lanebus's greedy policy's (actors/rollout/policies.py, numpy)."""
    import onnxruntime

    session = onnxruntime.InferenceSession(model, providers=["CPUExecutionProvider"])
    obs_shape, n_actions = env_spec(env)
    policy = behaviour_policy(cfg, obs_shape, n_actions, greedy=True)
    policy.net.load_state_dict(state)
    want_values = np.stack([policy.net(o) for o in observations])
    for mask in ([None] if masks is None else [masks, np.ones_like(masks)]):
        feeds = {OBSERVATION: observations, **({} if mask is None else {ACTION_MASK: mask})}
        actions, values = session.run(None, feeds)
        rows = [None] * len(observations) if mask is None else mask
        want = np.array([policy.select_action(o, m)[0] for o, m in zip(observations, rows)])
        if not np.allclose(values, want_values, rtol=RTOL, atol=ATOL):
            raise ExportMismatch(f"the graph's {values_name(cfg)} differ from lanebus's by up to "
                                 f"{np.abs(values - want_values).max():.3g}")
        bad = _mismatches(actions, want, masked(want_values, mask))
        if bad:
            raise ExportMismatch(f"the graph's action differs from lanebus's greedy policy's on {bad} of "
                                 f"{len(observations)} observations")


def _annotate(model, meta: dict[str, str], values: str) -> None:
    import onnx

    model.producer_name, model.producer_version = "lanebus", meta["lanebus_version"]
    model.doc_string = f"the greedy {meta['algorithm']} policy of a lanebus checkpoint for {meta['env_id']}"
    onnx.helper.set_model_props(model, meta)
    docs = {OBSERVATION: "the raw observations as the env returns them", ACTION: "the greedy action",
            ACTION_MASK: "true = allowed; all true allows every action", values: "the network's output, unmasked"}
    for value in (*model.graph.input, *model.graph.output):
        value.doc_string = docs[value.name]


def _shape(value) -> str:
    from onnx import TensorProto

    dims = [d.dim_param or str(d.dim_value) for d in value.type.tensor_type.shape.dim]
    dtype = TensorProto.DataType.Name(value.type.tensor_type.elem_type).lower()
    return f"{value.name} {'float32' if dtype == 'float' else dtype} [{', '.join(dims)}]"


def _write(path: Path, data: bytes) -> None:
    """Whole or not at all: into a file beside it, then renamed over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_bytes(data)
    os.replace(partial, path)


def export_onnx(checkpoint: str | Path, out: str | Path, opset: int = OPSET, env=None,
                check_steps: int = CHECK_STEPS) -> Exported:
    """Writes the greedy policy of ``checkpoint`` to ``out`` as ONNX; ``env``: the checkpoint's env, made here if
    None (observations for the check and the metadata come from it)."""
    require_onnx()
    import onnx

    if opset not in OPSETS:
        raise ValueError(f"--opset {opset}: choose one of {OPSETS[0]}..{OPSETS[-1]}")
    if Path(out).is_dir():
        raise ValueError(f"--onnx {str(out)!r} is a folder; give the file to write")
    cfg, state, header = read_checkpoint(checkpoint)
    own = env is None
    env = make_env(cfg.env) if own else env
    try:
        check_checkpoint_fits(cfg, checkpoint, env)
        (obs_shape, n_actions), with_mask, values = env_spec(env), has_masks(env), values_name(cfg)
        graph, names = _torch_graph(cfg, obs_shape, n_actions, state), tuple(action_names(env))
        model = onnx.load_from_string(_onnx_bytes(graph, obs_shape, n_actions, with_mask, values, opset))
        _annotate(model, policy_metadata(cfg, header, env, checkpoint), values)
        onnx.checker.check_model(model, full_check=True)
        data = model.SerializeToString()
        check_graph(data, cfg, state, env, *record_observations(env, check_steps))
    finally:
        if own:
            env.close()
    _write(Path(out), data)
    return Exported(Path(out), cfg.algo, cfg.env.id, opset, tuple(_shape(v) for v in model.graph.input),
                    tuple(_shape(v) for v in model.graph.output), names, check_steps)
