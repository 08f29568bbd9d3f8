"""`import lanebus`: train, evaluate and the config classes from Python, with the command line's checks."""

from __future__ import annotations

import pytest
import torch

import lanebus
from lanebus.common.bus.weights import save_checkpoint
from lanebus.common.config.options import to_dict
from lanebus.common.networks import q_network
from tests.helpers import free_port


def test_import_lanebus_gives_the_api_and_the_config_classes():
    for name in ("train", "evaluate", "config", "RunConfig", "EnvConfig", "DQNConfig", "ConfigError", "TrainResult"):
        assert hasattr(lanebus, name), name
        assert getattr(lanebus, name).__doc__, name
    import lanebus.common.config as below  # the layers stay reachable under the one name

    assert below.RunConfig is lanebus.RunConfig


def test_config_merges_a_file_a_dict_and_options_and_names_a_bad_option(tmp_path):
    cfg = lanebus.config("deploy/configs/cartpole_dqn.toml", steps=1234, dqn={"lr": 3e-4})
    assert (cfg.env.id, cfg.steps, cfg.dqn.lr, cfg.dqn.hidden) == ("CartPole-v1", 1234, 3e-4, (128, 128))
    assert lanebus.config(lanebus.RunConfig(steps=7), seed=3).steps == 7
    assert lanebus.config({"env": {"id": "CartPole-v1"}}, eval={"episodes": 3}).eval.episodes == 3
    with pytest.raises(lanebus.ConfigError, match="steps"):
        lanebus.config(steps=0)
    with pytest.raises(lanebus.ConfigError, match="algo"):
        lanebus.config(algo="sarsa")
    with pytest.raises(lanebus.ConfigError, match="does not exist"):
        lanebus.config(tmp_path / "missing.toml")


def test_evaluate_plays_a_checkpoint_beside_the_references_on_the_seeds_asked(tmp_path):
    cfg = lanebus.config(env={"id": "CartPole-v1"}, dqn={"hidden": [8]})
    torch.manual_seed(0)
    path = tmp_path / "checkpoint.safetensors"
    save_checkpoint(path, q_network((4,), 2, (8,)).state_dict(), {"algo": "dqn", "version": 1, "config": to_dict(cfg)})
    results = lanebus.evaluate(path, episodes=3, seed=20_000)
    assert list(results) == ["dqn (greedy)", "random", "always-0", "always-1"]
    assert all(r.episodes == 3 and len(r.returns) == 3 for r in results.values())
    with pytest.raises(ValueError, match="hidden|shape|tensor"):
        lanebus.evaluate(path, episodes=1, dqn={"hidden": [16]})  # not the network the header built


def test_train_returns_the_runs_result_and_its_paths(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    result = lanebus.train(env={"id": "CartPole-v1"}, steps=400, actors=1, run="api", out=str(tmp_path),
                           dqn={"hidden": [16]}, eval={"episodes": 2, "select_every": 0},
                           bus={"listen": endpoint, "connect": endpoint})
    assert result.run_dir.parent == tmp_path and result.checkpoint.is_file() and result.archive.exists()
    assert result.trained.policy == "dqn (greedy)" and result.trained.episodes == 2
    assert result.mean_return == result.eval["dqn (greedy)"].mean_return and "always-1" in result.eval
    assert result.summary["learner"]["learner/env_steps"] >= 400
    with pytest.raises(lanebus.ConfigError, match="actors"):
        lanebus.train(env={"id": "CartPole-v1"}, actors=-1)


def test_every_docstring_example_of_the_api_and_its_config_classes_runs():
    import doctest

    from lanebus.common.config import env, learning, run

    for module in (lanebus, env, learning, run):
        assert doctest.testmod(module).failed == 0, module.__name__
