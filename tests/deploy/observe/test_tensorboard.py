"""`lanebus tensorboard`: event files written from synthetic archives (the project's ArchiveWriter, wire Metrics
messages) and from a live run on a real router, read back with TensorBoard's own EventAccumulator: every value
and step the archive's, to float32; the tags, the run subfolders, the evaluation and config as text; the
tensorboard package missing is one line and exit code 2."""

from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.archive.run_folder import ARCHIVE_NAME, SUMMARY_NAME
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.deploy.cli.commands import main
from lanebus.deploy.observe.tensorboard_events import RunWriter
from lanebus.deploy.observe.tensorboard_export import LiveConfig, export_live
from tests.helpers import wait_until

T0 = 1_765_000_000_000_000_000  # ns
S = 1_000_000_000


def learner_values(i: int) -> dict[str, float]:
    return {"learner/env_steps": 100.0 * i, "charts/mean_return": 0.1 * i + 1 / 3, "charts/crash_rate": 1 / (3 + i),
            "losses/td_loss": 2.0 / (7 + i), "policy/lag_mean": 0.5, "policy/version": float(i),
            "bus/dropped": 0.0, "select/best_score": float("nan") if i < 5 else 1.25}


def actor_values(a: int, i: int) -> dict[str, float]:
    return {"charts/episodic_return": 10.0 * a + i / 7, "actor/env_steps": 50.0 * i + a, "policy/version": float(i)}


def write_run(folder, run: str = "demo", n: int = 20, summary: bool = True):
    """A run folder: one learner message a second, each of two actors an episode half a second later, the
    recorder once at the end, and a summary.json with an evaluation."""
    folder.mkdir(parents=True)
    meta = {"config": {"json": json.dumps({"run": run, "algo": "dqn", "dqn": {"lr": 0.0005, "gamma": 0.99}})}}
    with ArchiveWriter(folder / ARCHIVE_NAME, metadata=meta) as w:
        for i in range(n):
            t = T0 + i * S
            w.add(keys.metrics(run, "learner", 0), wire.encode(wire.Metrics(
                role="learner", id=0, wall_time=t / 1e9, values=learner_values(i))), t)
            for a in range(2):
                ta = t + S // 2 + a
                w.add(keys.metrics(run, "actor", a), wire.encode(wire.Metrics(
                    role="actor", id=a, wall_time=ta / 1e9, values=actor_values(a, i))), ta)
            w.add(keys.weights(run), wire.encode(wire.Weights(version=i, algo="dqn")), t + 1)  # not a metric
        w.add(keys.metrics(run, "recorder", 0), wire.encode(wire.Metrics(
            role="recorder", id=0, wall_time=(T0 + n * S) / 1e9, values={"recorder/bytes": 1234.5, "bus/dropped": 2.0})),
            T0 + n * S)
    if summary:
        rows = [{"policy": "dqn (greedy)", "episodes": 5, "mean_return": 123.456, "std_return": 1.0, "stderr_return": 0.5,
                 "crash_rate": 0.2, "mean_speed": float("nan"), "lane_changes": 0.0, "mean_length": 200.0},
                {"policy": "expert", "episodes": 5, "mean_return": 150.0, "std_return": 2.0, "stderr_return": 1.0,
                 "crash_rate": 0.0, "mean_speed": 25.0, "lane_changes": 1.5, "mean_length": 210.0}]
        (folder / SUMMARY_NAME).write_text(json.dumps({"eval": rows}))
    return folder


def read(folder) -> EventAccumulator:
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0, "tensors": 0})
    acc.Reload()
    return acc


def points(acc, tag):
    return [(e.step, e.value) for e in acc.Scalars(tag)]


def _written(folder, tag) -> int:
    """How many points of ``tag`` the event files in ``folder`` hold so far."""
    try:
        return len(points(read(folder), tag)) if folder.is_dir() else 0
    except KeyError:
        return 0


def f32(x: float) -> float:
    return float(np.float32(x))


def text(acc, tag) -> str:
    (event,) = acc.Tensors(tag)
    return event.tensor_proto.string_val[0].decode()


def test_a_run_folders_metrics_are_its_archives_at_the_learners_env_steps(tmp_path, capsys):
    run = write_run(tmp_path / "runs" / "demo-20261214-120000")
    assert main(["tensorboard", str(run), "--logdir", str(tmp_path / "tb"), "--quiet"]) == 0
    assert [p.name for p in (tmp_path / "tb").iterdir()] == ["demo-20261214-120000"]
    acc = read(tmp_path / "tb" / "demo-20261214-120000")
    learner = {k for k in learner_values(5)}
    assert set(acc.Tags()["scalars"]) == learner | {
        "charts/SPS", "charts/episodic_return", "actor0/actor/env_steps", "actor1/actor/env_steps",
        "actor0/policy/version", "actor1/policy/version", "recorder0/recorder/bytes", "recorder0/bus/dropped",
        "eval/mean_return", "eval/mean_return/dqn (greedy)", "eval/mean_return/expert"}
    for name in ("charts/mean_return", "charts/crash_rate", "losses/td_loss", "policy/version", "learner/env_steps"):
        assert points(acc, name) == [(100 * i, f32(learner_values(i)[name])) for i in range(20)], name
    assert [e.wall_time for e in acc.Scalars("charts/mean_return")] == [(T0 + i * S) / 1e9 for i in range(20)]
    assert points(acc, "select/best_score") == [(100 * i, 1.25) for i in range(5, 20)]  # NaN: not measured yet
    # every actor's episodes on one tag, each at the learner's count of its moment
    assert points(acc, "charts/episodic_return") == [(100 * i, f32(actor_values(a, i)["charts/episodic_return"]))
                                                     for i in range(20) for a in range(2)]
    assert [e.wall_time for e in acc.Scalars("charts/episodic_return")][:2] == [(T0 + S // 2 + a) / 1e9 for a in (0, 1)]
    assert points(acc, "actor1/actor/env_steps") == [(100 * i, 50.0 * i + 1) for i in range(20)]
    assert points(acc, "recorder0/recorder/bytes") == [(1900, 1234.5)]
    # 100 env steps a second, over the last 10 s (since the first count, before 10 s)
    assert points(acc, "charts/SPS") == [(100 * i, 100.0) for i in range(1, 20)]
    assert points(acc, "eval/mean_return") == [(1900, f32(123.456))]
    assert points(acc, "eval/mean_return/expert") == [(1900, 150.0)]
    table = text(acc, "eval/table")
    assert "evaluation over 5 fixed seeds" in table and "| policy | mean return |" in table
    assert "| dqn (greedy) | 123.46 | 1.00 | 0.50 | 0.20 | - | 0.0 | 200.0 |" in table
    hyper = text(acc, "hyperparameters")
    assert "| algo | dqn |" in hyper and "| dqn.lr | 0.0005 |" in hyper and "| run | demo |" in hyper
    out = capsys.readouterr().out
    assert "demo-20261214-120000: " in out and "steps 0 to 1,900" in out and "tensorboard --logdir" in out


def test_each_source_gets_its_own_subfolder_and_an_earlier_export_is_not_mixed_in(tmp_path, capsys):
    a = write_run(tmp_path / "a" / "same", run="one", n=3)
    b = write_run(tmp_path / "b" / "same", run="two", n=4, summary=False)
    loose = tmp_path / "loose.mcap"
    (b / ARCHIVE_NAME).rename(loose)
    logdir = tmp_path / "tb"
    assert main(["tensorboard", str(a), str(a / ARCHIVE_NAME), str(loose), "--logdir", str(logdir), "--quiet"]) == 0
    assert sorted(p.name for p in logdir.iterdir()) == ["loose", "same", "same-2"]
    assert points(read(logdir / "loose"), "charts/mean_return")[-1] == (300, f32(learner_values(3)["charts/mean_return"]))
    assert "eval/mean_return" not in read(logdir / "loose").Tags()["scalars"]  # no summary.json beside it
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["tensorboard", str(loose), "--logdir", str(logdir), "--quiet"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "already holds TensorBoard event files" in err and "--overwrite" in err
    assert main(["tensorboard", str(loose), "--logdir", str(logdir), "--quiet", "--overwrite"]) == 0
    assert len(list((logdir / "loose").glob("events.out.tfevents.*"))) == 1
    with pytest.raises(SystemExit) as exc:
        main(["tensorboard", str(loose), "--run", "x", "--logdir", str(logdir)])
    assert exc.value.code == 2 and "not both" in capsys.readouterr().err


def test_an_offline_run_steps_at_its_updates(tmp_path):
    path = tmp_path / "offline.mcap"
    with ArchiveWriter(path) as w:
        for u in (100, 200):
            w.add(keys.metrics("off", "learner", 0), wire.encode(wire.Metrics(
                role="learner", id=0, wall_time=T0 / 1e9 + u, values={"learner/updates": float(u),
                                                                       "losses/td_loss": 1 / u})), T0 + u * S)
    assert main(["tensorboard", str(path), "--logdir", str(tmp_path / "tb"), "--quiet"]) == 0
    acc = read(tmp_path / "tb" / "offline")
    assert points(acc, "losses/td_loss") == [(100, f32(0.01)), (200, f32(0.005))]
    assert "charts/SPS" not in acc.Tags()["scalars"]


def test_sps_is_the_learners_env_steps_over_the_last_10_s(tmp_path):
    steps = [100.0 * t if t <= 15 else 1500.0 + 300.0 * (t - 15) for t in range(31)]  # 100/s, then 300/s
    writer = RunWriter(tmp_path / "run")
    for t, s in enumerate(steps):
        writer.metrics("learner", 0, {"learner/env_steps": s}, wall_time=1000.0 + t)
    writer.close()
    sps = dict(points(read(tmp_path / "run"), "charts/SPS"))
    assert len(sps) == 30 and sps[int(steps[5])] == 100.0 and sps[int(steps[20])] == 200.0
    assert sps[int(steps[25])] == sps[int(steps[30])] == 300.0


def test_without_the_tensorboard_package_it_is_one_line_and_exit_code_2(tmp_path, monkeypatch, capsys):
    run = write_run(tmp_path / "run", n=2)
    for name in [m for m in sys.modules if m == "tensorboard" or m.startswith("tensorboard.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "tensorboard", None)
    assert main(["tensorboard", str(run), "--logdir", str(tmp_path / "tb")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'lanebus[tensorboard]'" in err and "Traceback" not in err
    assert not (tmp_path / "tb").exists()


def test_live_it_writes_each_message_as_it_comes_and_stops_when_the_run_ends(router, tmp_path):
    lines: list[str] = []
    done: list = []
    stop = threading.Event()
    thread = threading.Thread(target=lambda: done.append(export_live(
        LiveConfig(run="live", bus=router), tmp_path / "tb", out=lines.append, stop=stop)), daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 20
        while not any(line.startswith("lanebus tensorboard: run 'live'") for line in lines):
            assert time.monotonic() < deadline, lines
            time.sleep(0.05)
        with Bus(router, "live", "learner", 0) as learner, Bus(router, "live", "actor", 0) as actor:
            pubs = {"learner": learner.publisher(keys.metrics("live", "learner", 0)),
                    "actor": actor.publisher(keys.metrics("live", "actor", 0))}
            time.sleep(0.5)
            folder = tmp_path / "tb" / "live"
            for i in range(4):
                pubs["learner"].put(wire.encode(wire.Metrics(role="learner", id=0, wall_time=1000.0 + i,
                                                             values=learner_values(i))))
                # two sessions keep no order between them: the actor's message i goes once the learner's is in,
                # as an actor's metrics follow the learner's count of that moment
                assert wait_until(lambda: _written(folder, "charts/mean_return") > i, 20)
                pubs["actor"].put(wire.encode(wire.Metrics(role="actor", id=0, wall_time=1000.5 + i,
                                                           values=actor_values(0, i))))
                time.sleep(0.05)
            while len(read(folder).Tags()["scalars"]) < 1 or len(points(read(folder), "actor0/actor/env_steps")) < 4:
                assert time.monotonic() < deadline + 20, "the live events were not flushed"
                time.sleep(0.1)
        thread.join(timeout=20)  # the run's tokens went: it ends by itself
        assert not thread.is_alive(), lines
    finally:
        stop.set()
        thread.join(timeout=10)
    acc = read(tmp_path / "tb" / "live")
    assert points(acc, "charts/mean_return") == [(100 * i, f32(learner_values(i)["charts/mean_return"])) for i in range(4)]
    assert [e.wall_time for e in acc.Scalars("charts/mean_return")] == [1000.0 + i for i in range(4)]
    assert points(acc, "charts/episodic_return") == [(100 * i, f32(actor_values(0, i)["charts/episodic_return"]))
                                                     for i in range(4)]
    assert done and done[0].points > 0 and "live" in done[0].describe()
