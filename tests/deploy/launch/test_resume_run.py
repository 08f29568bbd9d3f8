"""A whole run killed (SIGKILL of `lanebus train`) and continued with `lanebus train --resume RUN_DIR` reaches the
quality of an uninterrupted one: DQN on CartPole, the learning test's config and threshold."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from lanebus import deploy
from lanebus.learner.resume import ResumeError, ResumeState

CONFIG = Path(deploy.__file__).parent / "configs" / "cartpole_dqn.toml"


def _env_steps(run_dir: Path) -> int:
    try:
        return int(ResumeState.load(run_dir / "resume.safetensors").meta["learner"]["env_steps"])
    except (ResumeError, KeyError):
        return 0


def _roles_alive(run_dir: Path) -> bool:
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if b"lanebus.deploy.cli" in cmd and str(run_dir).encode() in cmd:
                return True
    return False


def _killed_and_resumed(root: Path, endpoint: str, seed: int) -> dict:
    """A run of the learning test's config killed after 16k steps and resumed to its end: its summary."""
    flags = ["--out", str(root), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"]
    launcher = subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "train", "--config", str(CONFIG), "--run", "res",
                                 "--resume-every", "1", "--seed", str(seed), *flags],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while not list(root.glob("res-*")) and time.monotonic() < deadline:
        time.sleep(0.2)
    (run_dir,) = root.glob("res-*")
    while _env_steps(run_dir) < 16000 and launcher.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert launcher.poll() is None, "the run ended before it could be killed"
    os.kill(launcher.pid, signal.SIGKILL)
    launcher.communicate(timeout=60)
    while _roles_alive(run_dir) and time.monotonic() < deadline:  # the roles notice and stop
        time.sleep(0.2)
    assert not _roles_alive(run_dir)
    assert not (run_dir / "summary.json").exists()
    stopped_at = _env_steps(run_dir)
    assert 16000 <= stopped_at < 40000

    res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "train", "--resume", str(run_dir), *flags],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    learner = summary["learner"]
    assert learner["learner/restarts"] == 1 and learner["learner/env_steps"] >= 40000
    assert learner["catch_up/refilled_steps"] > 0
    return summary


def test_a_killed_run_resumes_and_learns_as_far(tmp_path, endpoint):
    # "as far" as tests/system/test_cartpole_learning.py's uninterrupted run, under the same rule: DQN on CartPole
    # now and then ends a run short of 400 (one CI run here ended at 341.7), so a second seed is tried then,
    # and its run must pass every check.
    summary = _killed_and_resumed(tmp_path / "seed0", endpoint, seed=0)
    if summary["eval"][0]["mean_return"] < 400:
        first = summary["eval"][0]["mean_return"]
        summary = _killed_and_resumed(tmp_path / "seed1", endpoint, seed=1)
        print(f"seed 0 ended at {first:.1f}; seed 1 at {summary['eval'][0]['mean_return']:.1f}")
    trained = summary["eval"][0]
    assert trained["episodes"] == 100 and trained["mean_return"] >= 400, summary["eval"]
