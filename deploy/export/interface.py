"""What an exported policy graph looks like from outside: its input and output names, types and shapes, its
opset, its metadata keys. Imports no third-party package, so `lanebus --help` reads it without torch or
ONNX."""

from __future__ import annotations

import textwrap

__all__ = ["OBSERVATION", "ACTION_MASK", "ACTION", "Q_VALUES", "LOGITS", "OPSET", "OPSETS", "INSTALL",
           "METADATA_KEYS", "MASK_DESIGN", "EPILOG"]

OBSERVATION, ACTION_MASK, ACTION = "observation", "action_mask", "action"
Q_VALUES, LOGITS = "q_values", "logits"  # DQN's output; the policy learners' (REINFORCE, PPO, hill-climbing, ES)
# 17: run by ONNX Runtime 1.12 and later; every operator of the graph (Flatten, Gemm, Relu, ReduceMean, Not, Where,
# ArgMax) is in opset 13, the oldest one offered
OPSET = 17
OPSETS = tuple(range(13, 21))  # what torch's TorchScript exporter writes
INSTALL = "pip install 'lanebus[onnx]'"

METADATA_KEYS = ("lanebus_version", "algorithm", "env_id", "observation_shape", "observation_dtype",
                 "observation_kind", "observation_config", "n_actions", "action_names", "action_mask",
                 "mask_no_ops", "outputs", "run_config", "checkpoint")

MASK_DESIGN = ("Where the task has action masks (lane switching with lanebus's ego), action_mask is a required "
               "input: ONNX has no optional input with a default (the nearest thing, a graph input backed by an "
               "initializer, is left out of ONNX Runtime's get_inputs() with a warning, and a converter may "
               "fold it into a constant), so one graph with an explicit input is the portable choice. Pass all true to "
               "allow every action; pass the env's action_mask() to act as lanebus does when the run trained "
               "with env.mask_no_ops (metadata mask_no_ops).")

_KEYS = textwrap.fill(', '.join(METADATA_KEYS), 100, initial_indent='  ', subsequent_indent='  ')
EPILOG = f"""The graph (opset {OPSET} by default) is the greedy policy `lanebus eval` plays:
  inputs   {OBSERVATION}  float32 [N, *obs_shape], the raw observations as the env returns them
           {ACTION_MASK}  bool [N, n_actions], true = allowed (lane switching only; required:
                        pass all true to allow every action)
  outputs  {ACTION}       int64 [N], argmax of the allowed actions' values (the first of equal ones)
           {Q_VALUES} (DQN) or {LOGITS} (REINFORCE, PPO, hill-climbing, ES)  float32 [N, n_actions],
                        the network's output, unmasked
The batch dimension N is dynamic. The model's metadata (metadata_props) holds
{_KEYS}.
Before it is written, ONNX Runtime runs the graph on observations of the env, which must give lanebus's
own greedy actions and values. Needs the onnx and onnxruntime packages: {INSTALL}.

  lanebus export runs/demo-*/checkpoint.safetensors --onnx runs/demo-policy.onnx"""
