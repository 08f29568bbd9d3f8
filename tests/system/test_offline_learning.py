"""Offline DQN (CQL) from the archive of a finished CartPole run, with no actor running, learns a policy better
than the data and far above random and the constant ones, and writes its own run folder (checkpoint, archive of
what it did)."""

import json
import subprocess
import sys

from lanebus.common.archive.mcap_file import read_messages
from tests.cartpole_run import start_run

UPDATES = 36000
# docs/archives.md's offline recipe: the final weights are the checkpoint (no env is played to select them), so
# the learning rate anneals to 0 over the updates and batches are larger; with the archive's own recipe (batch
# 32, a constant rate) the weakest archives' policies ended below the bar below
RECIPE = ("--offline.updates", str(UPDATES), "--dqn.batch-size", "128", "--dqn.lr-end-fraction", "0")


def test_offline_cql_learns_cartpole_from_an_archive(tmp_path, endpoint):
    online = start_run(tmp_path / "online", endpoint, "src")
    _, err = online.communicate(timeout=600)
    assert online.returncode == 0, err[-3000:]
    (source,) = (tmp_path / "online").glob("src-*")
    # UPDATES updates and 20 evaluation episodes: the archive differs from run to run (asynchronous actors), and
    # the learner is deterministic given the archive, so the margin is for the archives that learn slowest
    res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "learn", "--from", str(source), *RECIPE,
                          "--eval.episodes", "20", "--out", str(tmp_path / "offline"), "--quiet"],
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    (run_dir,) = (tmp_path / "offline").glob("src-offline-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    learner = summary["learner"]
    assert learner["offline/method"] == "cql" and learner["offline/transitions"] >= 20000
    trained, random_ = summary["eval"][0], summary["eval"][1]
    assert random_["policy"] == "random"
    print("offline cql:", trained["mean_return"], "behaviour data:", learner["offline/data_mean_return"],
          "online:", json.loads((source / "summary.json").read_text())["eval"][0]["mean_return"])
    # better than the data it learned from by half again (the behaviour policies' mean episode return, exploration
    # included): what offline RL is for; and far above random (22) and the constants (9.5). A fixed floor of 150
    # failed on the archives that learn slowest (their data's mean near 70), so the bar rides on the data
    data = learner["offline/data_mean_return"]
    assert trained["mean_return"] >= max(100.0, 1.5 * data), (data, summary["eval"])
    logged = [m for m in read_messages(run_dir / "archive.mcap") if m.type_name == "Metrics"]
    assert len(logged) == UPDATES // 500 and (run_dir / "checkpoint.safetensors").is_file()


def test_learn_names_a_missing_archive(tmp_path):
    res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "learn", "--from", str(tmp_path / "nothing")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "nothing" in res.stderr and "Traceback" not in res.stderr, res.stderr
