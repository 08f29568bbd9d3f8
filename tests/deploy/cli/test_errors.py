"""Bad files given to `lanebus eval` and `lanebus learn` get one line that names them (exit code 2), before any
episode is played or any run folder is made."""

import pytest

from lanebus.common.archive.run_folder import RunFolder, RunFolderError
from lanebus.common.bus.weights import save_checkpoint
from lanebus.common.config import EnvConfig, RunConfig
from lanebus.common.config.options import to_dict
from lanebus.common.networks import q_network
from lanebus.deploy.cli.commands import main


def _fails(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("lanebus: error: ")
    return err


def test_eval_names_a_checkpoint_that_does_not_fit_the_env_or_is_none(tmp_path, capsys):
    cfg = RunConfig(env=EnvConfig(id="CartPole-v1"))
    path = tmp_path / "cartpole.safetensors"
    save_checkpoint(path, q_network((4,), 2, (256, 256)).state_dict(), {"algo": "dqn", "config": to_dict(cfg)})
    err = _fails(["eval", str(path), "--env", "Acrobot-v1", "--out", str(tmp_path)], capsys)
    assert ("holds a dqn network trained on CartPole-v1 (hidden sizes [256, 256]) that does not fit dqn on "
            "Acrobot-v1 (observations (6,), 3 actions): tensor '1.weight' is (256, 4) in the file, (256, 6) here") in err
    err = _fails(["eval", str(path), "--dqn.hidden", "64", "--out", str(tmp_path)], capsys)
    assert "that does not fit dqn on CartPole-v1" in err
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint at all")
    assert f"'{junk}' is not a safetensors checkpoint" in _fails(["eval", str(junk)], capsys)
    assert not list(tmp_path.glob("*/summary.json"))


def test_learn_names_a_source_that_is_not_an_archive_and_makes_no_run_folder(tmp_path, capsys):
    junk = tmp_path / "notes.mcap"
    junk.write_text("root:x:0:0\n")
    out = tmp_path / "runs"
    err = _fails(["learn", "--from", str(junk), "--out", str(out)], capsys)
    assert f"'{junk}' is not an MCAP file" in err
    assert not out.exists()


def test_train_names_an_unknown_env_a_bad_run_name_and_an_out_it_cannot_write_before_starting(tmp_path, capsys):
    out = tmp_path / "runs"
    err = _fails(["train", "--env", "cartpole-v1", "--out", str(out)], capsys)
    assert "--env 'cartpole-v1' is not registered with gymnasium; did you mean one of [" in err and "'CartPole-v1'" in err
    assert "run name 'a/b' must be" in _fails(["train", "--run", "a/b", "--out", str(out)], capsys)
    assert not out.exists()  # no process started, no folder made
    blocker = tmp_path / "file"
    blocker.write_text("")
    # --out where a file is: found when the run folder is made (after the router is up), and said in one line
    with pytest.raises(RunFolderError, match=rf"^--out '{blocker}': cannot make the run folder '{blocker}/r-.*' "
                                             r"there \(Not a directory\)$"):
        RunFolder.create(blocker, "r")


def test_a_role_started_by_hand_names_a_bad_run_name_before_looking_for_its_coordinator(capsys):
    err = _fails(["actor", "--run", "a/b", "--bus.connect", "tcp/127.0.0.1:1"], capsys)
    assert "run name 'a/b' must be non-empty and use only letters, digits" in err
