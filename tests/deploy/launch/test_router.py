"""`lanebus router` on its own: two `lanebus train` runs one after the other use it (--bus.connect, no router of
their own), it stays up across them, and Ctrl-C stops it with a clear line."""

import json
import signal
import subprocess
import sys
import time

from lanebus.common.config import BusConfig
from lanebus.deploy.launch.launcher import external_router


def _start_router(tmp_path, endpoint):
    """`lanebus router` with its output in a file (a pipe nobody reads could fill and block it)."""
    log = tmp_path / "router.log"
    with open(log, "w") as out:
        router = subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "router", "--bus.listen", endpoint],
                                  stdout=out, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while "listening on" not in log.read_text() and router.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert "listening on" in log.read_text(), log.read_text()
    return router, log


def test_which_router_train_uses():
    assert not external_router(BusConfig())  # the local default: its own
    assert external_router(BusConfig(connect="tcp/10.0.0.5:7450"))  # --bus.connect alone: that one
    assert not external_router(BusConfig(connect="tcp/127.0.0.1:7460", listen="tcp/127.0.0.1:7460"))
    assert external_router(BusConfig(router="external"))
    assert not external_router(BusConfig(connect="tcp/10.0.0.5:7450", router="embed"))


def test_runs_use_a_standalone_router_that_outlives_them(tmp_path, endpoint):
    router, log = _start_router(tmp_path, endpoint)
    try:
        for run in ("first", "second"):
            res = subprocess.run(
                [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "1500", "--actors", "1",
                 "--dqn.hidden", "16", "--eval.episodes", "2", "--eval.select-every", "0", "--run", run,
                 "--out", str(tmp_path), "--bus.connect", endpoint, "--quiet"],
                capture_output=True, text=True, timeout=300)
            assert res.returncode == 0, res.stderr[-3000:]
            (run_dir,) = tmp_path.glob(f"{run}-*")
            summary = json.loads((run_dir / "summary.json").read_text())
            assert summary["learner"]["learner/env_steps"] >= 1500 and summary["archive_check"]["complete"]
            assert router.poll() is None  # still up for the next run
        router.send_signal(signal.SIGINT)
        assert router.wait(30) == 130
        assert "lanebus router: stopped" in log.read_text()
    finally:
        if router.poll() is None:
            router.kill()
            router.wait()


def test_an_actor_started_by_hand_joins_a_running_run(tmp_path, endpoint):
    """The run's launcher starts one actor; a second one, started by hand with the run's config.json (as on
    another host), joins through the same router, gets the weights and is learned from and archived.
    (20k steps: with 6000, one CI run's learner had nothing from actor 0, most likely because on the
    loaded machine the hand-started actor used the whole budget before the launcher's had started.)"""
    router, log = _start_router(tmp_path, endpoint)
    extra = None
    try:
        launcher = subprocess.Popen(
            [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "20000", "--actors", "1",
             "--actor-ids", "2", "--dqn.hidden", "16", "--eval.episodes", "2", "--eval.select-every", "0",
             "--run", "joined", "--out", str(tmp_path), "--bus.connect", endpoint, "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob("joined-*/config.json")) and time.monotonic() < deadline:
            time.sleep(0.2)
        (config,) = tmp_path.glob("joined-*/config.json")
        extra = subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "actor", "--config", str(config), "--id", "1"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        _, err = launcher.communicate(timeout=300)
        assert launcher.returncode == 0, err[-3000:]
        assert extra.wait(60) == 0  # it heard the run's STOP for actors
        summary = json.loads((config.parent / "summary.json").read_text())
        learner = summary["learner"]
        assert learner["ingest/rollouts/1"] > 0 and learner["ingest/rollouts/0"] > 0
        assert summary["archive_check"]["complete"] and learner["ingest/seq_gaps"] == 0
        assert summary["roles"]["actor/1"]["actor/weights_received"] >= 1
    finally:
        for p in (extra, router):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
