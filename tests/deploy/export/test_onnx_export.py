"""`lanebus export --onnx`: the graph, run in ONNX Runtime, acts as lanebus's own greedy policy
(``greedy_policy_from_checkpoint``) on observations recorded from the real envs, for every algorithm whose policy
is a network, one observation at a time or many; a mask it is given is honoured; its metadata says what a stack
needs; bad files and a missing onnx package are named in one line. The checkpoints are made here, with random
weights (no training run)."""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np
import onnx
import onnxruntime
import pytest

from lanebus.actors.evaluation.evaluate import greedy_policy_from_checkpoint
from lanebus.actors.rollout.policies import EnvMasked
from lanebus.common.bus.weights import save_checkpoint
from lanebus.common.config import EnvConfig, RunConfig
from lanebus.common.config.algorithms import ALGORITHMS, hidden_sizes
from lanebus.common.config.options import from_dict, to_dict
from lanebus.common.envs.factory import action_mask, env_spec, make_env
from lanebus.common.networks import policy_network, q_network
from lanebus.deploy.cli.commands import main
from lanebus.deploy.export.interface import INSTALL, METADATA_KEYS
from lanebus.deploy.export.onnx_policy import ExportMismatch, check_graph, export_onnx, record_observations
from tests.deploy.export.record_observations import PATH as RECORDED

LANE_RUNS = {  # name: run config overrides (small networks: the graph is the same whatever their size)
    "dqn": {"algo": "dqn", "dqn": {"hidden": [64, 32]}},
    "dqn-dueling": {"algo": "dqn", "dqn": {"hidden": [64, 32], "dueling": True}},
    "reinforce": {"algo": "reinforce", "reinforce": {"hidden": [32]}},
    "ppo-masked": {"algo": "ppo", "ppo": {"hidden": [64, 64]}, "env": {"mask_no_ops": True}},
    "hillclimb": {"algo": "hillclimb", "search": {"hidden": [16]}},
    "es": {"algo": "es", "search": {"hidden": [16]}},
}
CARTPOLE_RUNS = {"dqn": {"algo": "dqn", "dqn": {"hidden": [32, 32]}}, "es": {"algo": "es"}}


def test_every_algorithm_is_exported_here():
    assert {r["algo"] for r in LANE_RUNS.values()} == set(ALGORITHMS)


def checkpoint(path, overrides: dict, env, seed: int = 0, observations=None):
    """A checkpoint as the learner writes it, of ``overrides``' run config, with random weights: the first from
    torch seed ``seed`` on whose argmax every action is on some of ``observations`` (a comparison of actions that
    are all the same would say little)."""
    import torch

    cfg = from_dict(RunConfig, {**overrides, "env": {"id": env.spec.id, **overrides.get("env", {})}})
    obs_shape, n_actions = env_spec(env)
    for seed in range(seed, seed + 100):
        torch.manual_seed(seed)
        net = (q_network(obs_shape, n_actions, hidden_sizes(cfg), cfg.dqn.dueling) if cfg.algo == "dqn"
               else policy_network(obs_shape, n_actions, hidden_sizes(cfg)))
        if observations is None or len(set(net(torch.from_numpy(observations)).argmax(1).tolist())) == n_actions:
            break
    save_checkpoint(path, net.state_dict(), {"algo": cfg.algo, "version": 7, "config": to_dict(cfg)})
    return cfg


@pytest.fixture(scope="module")
def lane_env():
    env = make_env(RunConfig().env)
    yield env
    env.close()


@pytest.fixture(scope="module")
def lane_observations(lane_env):
    data = np.load(RECORDED)
    observations, masks = data["observations"], data["masks"]
    assert len(observations) >= 1000 and observations.dtype == np.float32 and masks.dtype == bool
    obs_shape, n_actions = env_spec(lane_env)  # what the env gives today: else run record_observations.py again
    assert observations.shape[1:] == obs_shape and masks.shape[1:] == (n_actions,)
    assert 0 < (~masks).sum() and masks.any(axis=1).all()  # some lane changes ruled out, never every action
    return observations, masks


def _session(path) -> onnxruntime.InferenceSession:
    return onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _lanebus(cfg, path, env, observations, masks):
    """lanebus's greedy actions on ``observations`` (with the recorded ``masks`` where the policy masks, as
    ``EnvMasked`` reads them from the env) and its network's outputs."""
    policy = greedy_policy_from_checkpoint(cfg, path, env)
    if isinstance(policy, EnvMasked):
        actions = [policy.policy.select_action(o, m)[0] for o, m in zip(observations, masks)]
    else:
        actions = [policy.select_action(o)[0] for o in observations]
    return np.array(actions), np.stack([policy.net(o) for o in observations])


@pytest.mark.parametrize("name", LANE_RUNS)
def test_the_graph_acts_as_lanebus_on_recorded_lane_switching_observations(name, lane_env, lane_observations, tmp_path):
    observations, masks = lane_observations
    cfg = checkpoint(tmp_path / "c.safetensors", LANE_RUNS[name], lane_env, observations=observations)
    done = export_onnx(tmp_path / "c.safetensors", tmp_path / "p.onnx", env=lane_env, check_steps=4)
    session = _session(done.path)
    assert [i.name for i in session.get_inputs()] == ["observation", "action_mask"]
    values_name = "q_values" if cfg.algo == "dqn" else "logits"
    assert [o.name for o in session.get_outputs()] == ["action", values_name]
    want_actions, want_values = _lanebus(cfg, tmp_path / "c.safetensors", lane_env, observations, masks)
    fed = masks if cfg.env.mask_no_ops else np.ones_like(masks)  # what lanebus's own greedy policy is given
    actions, values = session.run(None, {"observation": observations, "action_mask": fed})
    assert actions.dtype == np.int64 and values.dtype == np.float32 and values.shape == want_values.shape
    np.testing.assert_allclose(values, want_values, rtol=0, atol=1e-5)
    assert (actions == want_actions).all() and len(set(want_actions.tolist())) > 1
    for i in range(5):  # a batch of one
        one, one_values = session.run(None, {"observation": observations[i:i + 1], "action_mask": fed[i:i + 1]})
        assert one.shape == (1,) and one[0] == want_actions[i]
        np.testing.assert_allclose(one_values[0], want_values[i], rtol=0, atol=1e-5)


def test_a_masked_action_is_never_chosen(lane_env, lane_observations, tmp_path):
    observations, recorded = lane_observations
    checkpoint(tmp_path / "c.safetensors", LANE_RUNS["dqn"], lane_env, observations=observations)
    session = _session(export_onnx(tmp_path / "c.safetensors", tmp_path / "p.onnx", env=lane_env, check_steps=4).path)
    free, values = session.run(None, {"observation": observations, "action_mask": np.ones_like(recorded)})
    rng = np.random.default_rng(0)
    for masks in (recorded, rng.random(recorded.shape) < 0.5, ~np.eye(3, dtype=bool)[free]):  # the last: no argmax
        masks = masks.copy()
        masks[~masks.any(axis=1), 1] = True  # at least one action allowed
        actions, _ = session.run(None, {"observation": observations, "action_mask": masks})
        assert masks[np.arange(len(actions)), actions].all()
        assert (actions == np.where(masks, values, -np.inf).argmax(axis=1)).all()
    assert (actions != free).all()  # the last masks ruled out each row's unmasked choice


@pytest.mark.parametrize("name", CARTPOLE_RUNS)
def test_cartpole_graphs_have_no_mask_and_act_as_lanebus(name, tmp_path):
    env = make_env(EnvConfig(id="CartPole-v1"))
    observations, masks = record_observations(env, 1000, seed=3)
    assert masks is None
    cfg = checkpoint(tmp_path / "c.safetensors", CARTPOLE_RUNS[name], env, observations=observations)
    session = _session(export_onnx(tmp_path / "c.safetensors", tmp_path / "p.onnx", env=env).path)
    assert [i.name for i in session.get_inputs()] == ["observation"]
    want_actions, want_values = _lanebus(cfg, tmp_path / "c.safetensors", env, observations, None)
    actions, values = session.run(None, {"observation": observations})
    np.testing.assert_allclose(values, want_values, rtol=0, atol=1e-5)
    assert (actions == want_actions).all() and len(set(actions.tolist())) == 2
    assert session.run(None, {"observation": observations[:1]})[0].tolist() == [want_actions[0]]
    env.close()


def test_a_live_masked_episode_acts_as_lanebus_reading_the_env(lane_env, tmp_path):
    cfg = checkpoint(tmp_path / "c.safetensors", LANE_RUNS["ppo-masked"], lane_env, seed=1)
    session = _session(export_onnx(tmp_path / "c.safetensors", tmp_path / "p.onnx", env=lane_env, check_steps=4).path)
    policy = greedy_policy_from_checkpoint(cfg, tmp_path / "c.safetensors", lane_env)
    obs, _ = lane_env.reset(seed=10000)
    for _ in range(15):
        (action,), _ = session.run(None, {"observation": obs[None], "action_mask": action_mask(lane_env)[None]})
        assert action == policy.select_action(obs)[0]
        obs, _, terminated, truncated, _ = lane_env.step(int(action))
        if terminated or truncated:
            break


def test_the_metadata_says_what_a_stack_needs(lane_env, tmp_path):
    cfg = checkpoint(tmp_path / "c.safetensors", LANE_RUNS["dqn-dueling"], lane_env)
    export_onnx(tmp_path / "c.safetensors", tmp_path / "p.onnx", env=lane_env, check_steps=4)
    model = onnx.load(tmp_path / "p.onnx")
    meta = {p.key: p.value for p in model.metadata_props}
    assert set(meta) == set(METADATA_KEYS) and model.producer_name == "lanebus"
    assert meta["algorithm"] == "dqn" and meta["env_id"] == "lanebus/LaneSwitch-v0"
    assert json.loads(meta["observation_shape"]) == [5, 5] and meta["observation_dtype"] == "float32"
    assert meta["observation_kind"] == "kinematics"
    observation = json.loads(meta["observation_config"])
    assert observation["vehicles"] == 5 and observation["near_gap_m"] == 0.0
    assert observation["highway_env"]["normalize"] is True and observation["highway_env"]["features_range"]["x"]
    assert json.loads(meta["action_names"]) == ["LANE_LEFT", "IDLE", "LANE_RIGHT"] and meta["n_actions"] == "3"
    assert meta["action_mask"].startswith("input action_mask: bool [N, 3]") and meta["mask_no_ops"] == "false"
    assert from_dict(RunConfig, json.loads(meta["run_config"])) == cfg
    source = json.loads(meta["checkpoint"])
    assert source["sha256"] == hashlib.sha256((tmp_path / "c.safetensors").read_bytes()).hexdigest()
    assert source["version"] == 7 and meta["lanebus_version"] == model.producer_version != ""
    assert [(d.dim_param, d.dim_value) for d in model.graph.input[0].type.tensor_type.shape.dim] == [("N", 0), ("", 5),
                                                                                                    ("", 5)]


def test_the_verb_writes_the_graph_and_says_what_it_is(tmp_path, capsys):
    env = make_env(EnvConfig(id="CartPole-v1"))
    checkpoint(tmp_path / "c.safetensors", {"algo": "ppo", "ppo": {"hidden": [8]}}, env)
    env.close()
    out = tmp_path / "deep" / "policy.onnx"
    assert main(["export", str(tmp_path / "c.safetensors"), "--onnx", str(out), "--opset", "13"]) == 0
    said = capsys.readouterr().out
    assert f"wrote {out}: the ppo greedy policy for CartPole-v1 (ONNX opset 13)" in said
    assert "observation float32 [N, 4]" in said and "logits float32 [N, 2]" in said and "actions: 0, 1" in said
    assert onnx.load(out).opset_import[0].version == 13 and not list(out.parent.glob("*.partial"))


def _fails(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("lanebus: error: ") and err.count("\n") == 1
    return err


def test_bad_checkpoints_are_named_in_one_line_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "p.onnx"
    assert "checkpoint 'nowhere.safetensors' does not exist" in _fails(
        ["export", "nowhere.safetensors", "--onnx", str(out)], capsys)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint at all")
    assert f"'{junk}' is not a safetensors checkpoint" in _fails(["export", str(junk), "--onnx", str(out)], capsys)
    bare = tmp_path / "bare.safetensors"
    save_checkpoint(bare, q_network((4,), 2, (8,)).state_dict(), {"algo": "dqn"})
    assert "has no run config in its header" in _fails(["export", str(bare), "--onnx", str(out)], capsys)
    assert "is a folder" in _fails(["export", str(bare), "--onnx", str(tmp_path)], capsys)
    assert not out.exists()


def test_without_onnx_the_verb_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # `import onnxruntime` fails as if not installed
    out = tmp_path / "p.onnx"
    assert main(["export", "any.safetensors", "--onnx", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lanebus export: error: the onnx and onnxruntime packages are needed") and INSTALL in err
    assert err.count("\n") == 1 and "Traceback" not in err and not out.exists()


def test_a_graph_that_does_not_act_as_lanebus_is_refused(tmp_path):
    env = make_env(EnvConfig(id="CartPole-v1"))
    cfg = checkpoint(tmp_path / "a.safetensors", CARTPOLE_RUNS["dqn"], env, seed=0)
    checkpoint(tmp_path / "b.safetensors", CARTPOLE_RUNS["dqn"], env, seed=1)
    export_onnx(tmp_path / "a.safetensors", tmp_path / "a.onnx", env=env)
    from lanebus.common.bus.weights import load_checkpoint

    other = load_checkpoint(tmp_path / "b.safetensors", arrays=True)[0]
    with pytest.raises(ExportMismatch, match="q_values differ from lanebus's"):
        check_graph((tmp_path / "a.onnx").read_bytes(), cfg, other, env, *record_observations(env, 8))
    env.close()


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    text = capsys.readouterr().out
    for needed in ("checkpoint", "--onnx FILE", "--opset N", "action_mask", "q_values", "logits", INSTALL,
                   "metadata_props"):
        assert needed in text
