"""`lanebus train` on lane switching with a tiny budget, as a user runs it, then `lanebus inspect`."""

import json
import os
import subprocess
import sys

LANEBUS = [sys.executable, "-m", "lanebus.deploy.cli"]


def test_lane_switch_train_smoke_run(tmp_path, endpoint):
    res = subprocess.run(
        LANEBUS + ["train", "--steps", "60", "--actors", "1", "--run", "smoke", "--out", str(tmp_path),
                   "--dqn.learning-starts", "20", "--dqn.weights-every", "10", "--eval.episodes", "2",
                   "--bus.listen", endpoint, "--bus.connect", endpoint],
        capture_output=True, text=True, timeout=300, env={**os.environ, "COLUMNS": "120"})
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert "evaluation over 2 fixed seeds" in res.stdout
    assert "always-stay" in res.stdout and "dqn (greedy)" in res.stdout
    (run_dir,) = list(tmp_path.glob("smoke-*"))
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["learner"]["learner/env_steps"] >= 60 and summary["learner"]["learner/updates"] > 0
    names = [r["policy"] for r in summary["eval"]]
    assert names == ["dqn (greedy)", "random", "always-left", "always-stay", "always-right", "expert", "farthest-gap",
                     "guard-decides", "planner"]
    assert all(0.0 <= r["crash_rate"] <= 1.0 and r["episodes"] == 2 for r in summary["eval"])
    assert (run_dir / "checkpoint.safetensors").is_file() and (run_dir / "config.json").is_file()

    shown = subprocess.run(LANEBUS + ["inspect", str(run_dir / "archive.mcap")], capture_output=True, text=True)
    assert shown.returncode == 0, shown.stderr
    for channel in ("lanebus/smoke/rollout/0", "lanebus/smoke/weights", "lanebus/smoke/metrics/learner/0",
                    "lanebus/smoke/control"):
        assert channel in shown.stdout
    assert "lanebus.Rollout" in shown.stdout and "metadata:  config" in shown.stdout

    # eval reads the run's config from the checkpoint's header
    evaluated = subprocess.run(LANEBUS + ["eval", str(run_dir / "checkpoint.safetensors"), "--eval.episodes", "1",
                                          "--json"], capture_output=True, text=True, timeout=120)
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    results = json.loads(evaluated.stdout)
    assert [r["policy"] for r in results][:4] == ["dqn (greedy)", "random", "always-left", "always-stay"]
    assert results[0]["mean_length"] > 0 and results[0]["mean_speed"] > 10

    # see it drive: one episode of the expert into a GIF
    video = run_dir / "expert.gif"
    shown = subprocess.run(LANEBUS + ["eval", str(run_dir / "checkpoint.safetensors"), "--video", str(video),
                                      "--video-policy", "expert", "--no-table"],
                           capture_output=True, text=True, timeout=300)
    assert shown.returncode == 0, shown.stderr[-2000:]
    from PIL import Image

    with Image.open(video) as gif:
        assert gif.n_frames >= 100  # 40 s at 5 frames a second, plus the first
    bad = subprocess.run(LANEBUS + ["eval", str(run_dir / "checkpoint.safetensors"), "--video", str(run_dir / "x.avi")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and ".gif" in bad.stderr


def test_bad_options_name_themselves_and_the_choices(tmp_path):
    res = subprocess.run(LANEBUS + ["train", "--dqn.loss", "l3"], capture_output=True, text=True)
    assert res.returncode == 2 and "invalid choice: 'l3'" in res.stderr and "huber" in res.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[dqn]\nlearning_rate = 1\n")
    res = subprocess.run(LANEBUS + ["train", "--config", str(bad)], capture_output=True, text=True)
    assert res.returncode == 2 and "unknown config key 'dqn.learning_rate'" in res.stderr and "'lr'" in res.stderr
    res = subprocess.run(LANEBUS + ["inspect", str(tmp_path / "missing.mcap")], capture_output=True, text=True)
    assert res.returncode == 2 and "does not exist" in res.stderr


def test_an_actor_with_no_router_says_where_it_looked(tmp_path, endpoint):
    cfg = tmp_path / "c.toml"
    cfg.write_text('env.id = "CartPole-v1"\n')
    res = subprocess.run(LANEBUS + ["actor", "--config", str(cfg), "--id", "0", "--bus.connect", endpoint],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert f"could not reach the lanebus router at {endpoint}" in res.stderr


def test_a_masked_ppo_run_archives_every_mask_and_acts_within_them(tmp_path, endpoint):
    """--env.mask-no-ops through the whole path: the actors' pieces carry their masks, the learner drops
    none of them, every archived action is one its mask allowed, and outer lanes were masked."""
    import numpy as np

    from lanebus.common.archive.mcap_file import read_messages
    from lanebus.common.bus import wire

    res = subprocess.run(
        LANEBUS + ["train", "--algo", "ppo", "--steps", "600", "--actors", "2", "--ppo.steps-per-update", "128",
                   "--env.mask-no-ops", "true", "--eval.episodes", "2", "--run", "masked", "--out", str(tmp_path),
                   "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-4000:]
    (run_dir,) = list(tmp_path.glob("masked-*"))
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["learner"]["learner/updates"] >= 3 and summary["rejected"] == {}
    assert all(role.get("bus/dropped", 0) == 0 for role in summary["roles"].values())
    pieces = [wire.decode("Rollout", m.data) for m in read_messages(run_dir / "archive.mcap")
              if m.type_name == "Rollout"]
    assert sum(len(wire.rollout_arrays(p)["actions"]) for p in pieces) >= 600
    ruled_out = 0
    for piece in pieces:
        arrays = wire.rollout_arrays(piece)
        masks, actions = arrays["action_masks"], arrays["actions"]
        assert masks[np.arange(len(actions)), actions].all()
        ruled_out += int((masks == 0).sum())
    assert ruled_out > 0  # the ego was in an outer lane at some point, and its outward change was masked
    bad = subprocess.run(LANEBUS + ["train", "--algo", "dqn", "--env.mask-no-ops", "true", "--steps", "10"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "env.mask_no_ops" in bad.stderr and "Traceback" not in bad.stderr
