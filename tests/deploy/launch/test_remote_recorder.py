"""A coordinator with only its learner (`train --roles learner`): it waits for a recorder started by hand, which
fetches the run's config from it and archives the run elsewhere, and says it cannot check that archive itself."""

import json
import subprocess
import sys
import time

from lanebus.common.archive.mcap_file import read_metadata


def test_a_recorder_and_an_actor_started_by_hand_serve_a_learner_only_coordinator(tmp_path, router):
    connect = ["--bus.connect", router.connect, "--run", "split"]
    train = subprocess.Popen(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "3000", "--dqn.hidden", "16",
         "--eval.episodes", "2", "--eval.select-every", "0", "--out", str(tmp_path / "coordinator"),
         "--roles", "learner", "--actor-ids", "1", *connect],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    others = []
    try:
        time.sleep(2)  # the coordinator is up and waiting for a recorder
        archive = tmp_path / "elsewhere" / "archive.mcap"
        others.append(subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "record", *connect, "--archive",
                                        str(archive)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        others.append(subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "actor", *connect],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        out, err = train.communicate(timeout=300)
        assert train.returncode == 0, err[-3000:]
        assert [p.wait(60) for p in others] == [0, 0]  # both heard STOP
    finally:
        for p in [train, *others]:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert "waiting up to 120 s for a recorder: lanebus record --bus.connect" in out
    assert "written by the recorder on another host" in out and "not checked here" in out
    (run_dir,) = (tmp_path / "coordinator").glob("split-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["archive_check"]["remote"] and summary["archive_check"]["complete"] is None
    assert not (run_dir / "archive.mcap").exists()
    # the archive elsewhere: the run's config as the coordinator wrote it, and every rollout the learner took in
    recorded = json.loads((archive.parent / "recorder_summary.json").read_text())
    assert recorded["counts"]["lanebus/split/rollout/0"] == summary["learner"]["ingest/rollouts/0"] > 0
    assert not recorded["seq_gaps"]
    assert summary["archive_check"]["messages"] > 0
    written = json.loads((run_dir / "config.json").read_text())
    stored = json.loads(read_metadata(archive)["config"]["json"])  # what the recorder fetched from the coordinator
    assert stored["bus"]["connect"] == router.connect  # its bus options are its own (the same router here)
    assert {k: v for k, v in stored.items() if k != "bus"} == {k: v for k, v in written.items() if k != "bus"}
