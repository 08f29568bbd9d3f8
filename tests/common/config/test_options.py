import pytest

from lanebus.common.config import RunConfig
from lanebus.common.config.options import ConfigError, from_dict, overrides_from_args
from lanebus.deploy.cli.commands import build_parser, resolve_config


def test_flags_override_the_toml_file_which_overrides_defaults(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('steps = 123\nenv.id = "CartPole-v1"\n[dqn]\nlr = 0.01\nhidden = [32, 32]\n')
    args = build_parser().parse_args(["train", "--config", str(path), "--dqn.lr", "0.02", "--actors", "3"])
    cfg = resolve_config(args)
    assert (cfg.steps, cfg.env.id, cfg.dqn.lr, cfg.dqn.hidden, cfg.actors) == (123, "CartPole-v1", 0.02, (32, 32), 3)
    assert cfg.dqn.gamma == RunConfig().dqn.gamma


def test_unknown_keys_and_bad_choices_name_themselves_and_the_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown config key 'dqn.lrr'; valid keys here: \[.*'lr'"):
        from_dict(RunConfig, {"dqn": {"lrr": 1}})
    with pytest.raises(ConfigError, match=r"dqn.loss='l1' is not valid; choose one of \['huber', 'mse'\]"):
        from_dict(RunConfig, {"dqn": {"loss": "l1"}})
    with pytest.raises(ConfigError, match="steps: expected int"):
        from_dict(RunConfig, {"steps": "many"})


def test_cli_rejects_a_bad_algo_with_the_choices(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["train", "--algo", "sarsa"])
    assert exc.value.code == 2
    assert "invalid choice: 'sarsa'" in capsys.readouterr().err


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--help"])
    out = capsys.readouterr().out
    for flag in ("--steps", "--actors", "--env", "--algo", "--seed", "--run", "--dqn.lr", "--dqn.double",
                 "--dqn.target-update-interval", "--bus.connect", "--config"):
        assert flag in out
    assert "(default: " in out


def test_a_value_of_the_wrong_type_names_its_flag_and_range():
    with pytest.raises(ConfigError, match=r"^--dqn\.lr: expected float, got 'abc'; it must be > 0$"):
        resolve_config(build_parser().parse_args(["train", "--dqn.lr", "abc"]))
    with pytest.raises(ConfigError, match=r"^--env\.cars: expected an integer, got 1\.5; it must be >= 1$"):
        from_dict(RunConfig, {"env": {"cars": 1.5}})


def test_every_hidden_layer_size_must_be_positive_and_commas_separate_them_too():
    for algo, flag in (("dqn", "--dqn.hidden"), ("ppo", "--ppo.hidden")):
        with pytest.raises(ConfigError, match=rf"^{flag} 64 0: 0 is out of range: each must be >= 1$"):
            resolve_config(build_parser().parse_args(["train", "--algo", algo, flag, "64", "0"]))
    with pytest.raises(ConfigError, match="each must be >= 1"):
        from_dict(RunConfig, {"reinforce": {"hidden": [-3]}})  # a TOML file is checked the same way
    cfg = resolve_config(build_parser().parse_args(["train", "--dqn.hidden", "128,64"]))
    assert cfg.dqn.hidden == (128, 64)


def test_inf_nan_and_booleans_are_no_numbers():
    for flag in ("--dqn.lr", "--record.split-s", "--dqn.max-grad-norm"):
        for bad in ("inf", "nan", "-inf"):
            with pytest.raises(ConfigError, match=rf"^{flag}: expected a finite number, got '{bad}'"):
                resolve_config(build_parser().parse_args(["train", f"{flag}={bad}"]))
    with pytest.raises(ConfigError, match=r"^--env\.traffic-speeds: expected a finite number, got 'nan'"):
        resolve_config(build_parser().parse_args(["train", "--env.traffic-speeds", "1", "20", "nan"]))
    with pytest.raises(ConfigError, match=r"^--steps: expected int, got True"):
        from_dict(RunConfig, {"steps": True})  # TOML's `steps = true`
    with pytest.raises(ConfigError, match=r"^--dqn\.lr: expected float, got False"):
        from_dict(RunConfig, {"dqn": {"lr": False}})
    # inf stays valid where it is the default: replay's --end (inf: at the archive's last message)
    from lanebus.deploy.archive.replay import ReplayConfig
    args = build_parser().parse_args(["replay", "a.mcap", "--end", "inf"])
    assert from_dict(ReplayConfig, overrides_from_args(args)).end == float("inf")
    with pytest.raises(ConfigError, match=r"^--end: expected a finite number, got 'nan'"):
        from_dict(ReplayConfig, {"end": "nan"})


def test_an_endpoint_that_is_not_protocol_slash_address_is_named():
    for bad in ("garbage", "tcp/", ":7450", "tcp/ 127.0.0.1:7450"):
        with pytest.raises(ConfigError, match=r"^--bus\.listen .* is not a Zenoh endpoint: <protocol>/<address>"):
            resolve_config(build_parser().parse_args(["train", "--bus.listen", bad]))
    ok = resolve_config(build_parser().parse_args(["train", "--bus.connect", "tls/host.example:7447?iface=eth0"]))
    assert ok.bus.connect == "tls/host.example:7447?iface=eth0"


def test_collect_with_a_checkpoint_drives_on_the_env_it_was_trained_on_unless_told_otherwise(tmp_path):
    from lanebus.common.bus.weights import save_checkpoint
    from lanebus.common.config import EnvConfig
    from lanebus.common.config.options import to_dict
    from lanebus.common.networks import q_network

    path = tmp_path / "checkpoint.safetensors"
    trained = RunConfig(env=EnvConfig(id="CartPole-v1"), steps=40000)
    save_checkpoint(path, q_network((4,), 2, (8,)).state_dict(), {"algo": "dqn", "config": to_dict(trained)})
    cfg = resolve_config(build_parser().parse_args(["collect", str(path), "--steps", "500"]))
    assert (cfg.env.id, cfg.steps, cfg.collect.policy, cfg.collect.checkpoint) == ("CartPole-v1", 500, "trained",
                                                                                   str(path))
    cfg = resolve_config(build_parser().parse_args(["collect", str(path), "--env.id", "Acrobot-v1"]))
    assert cfg.env.id == "Acrobot-v1"  # a flag still wins
    assert resolve_config(build_parser().parse_args(["collect", "expert"])).env.id == RunConfig().env.id
