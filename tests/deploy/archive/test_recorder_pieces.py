"""The archive in pieces, on a real Zenoh router with real MCAP files: a split by size gives several finished
pieces that together hold every message; a recorder killed with SIGKILL and started again adds a piece and
leaves the old one as it was; --record.weights-every keeps the expected broadcasts and counts the rest."""

import hashlib
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from lanebus.common.archive.mcap_file import finished_cleanly, read_messages, read_metadata
from lanebus.common.archive.pieces import archive_pieces, load_index, piece_path, read_archive
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig, RecordConfig, RunConfig
from lanebus.common.config.options import dumps_json
from tests.deploy.archive.recorder_thread import RecorderThread
from tests.helpers import ROOT

RUN = "pieces"


def _cfg(router: BusConfig, **record) -> RunConfig:
    return RunConfig(run=RUN, actors=2, bus=router, record=RecordConfig(**record))


def _rollout(actor: int, seq: int, rng: np.random.Generator, t: int = 8, width: int = 64) -> bytes:
    return wire.encode(wire.Rollout(
        actor_id=actor, seq=seq, observations=wire.from_numpy(rng.standard_normal((t + 1, width), dtype=np.float32)),
        actions=wire.from_numpy(np.zeros(t, np.int64)), rewards=wire.from_numpy(np.ones(t, np.float32)),
        log_probs=wire.from_numpy(np.full(t, -0.69, np.float32))))


def _stop(bus: Bus) -> None:
    time.sleep(0.3)  # what was published is on its way before the STOP
    bus.publisher(keys.control(RUN)).put(wire.encode(wire.Control(command=wire.Control.STOP, reason="test")))


def _InThread(cfg, path):
    return RecorderThread(cfg, path, grace_s=0.5)


def _rollout_seqs(messages) -> dict[str, list[int]]:
    seqs: dict[str, list[int]] = {}
    for m in messages:
        if m.type_name == "Rollout":
            seqs.setdefault(m.topic, []).append(int(wire.decode("Rollout", m.data).seq))
    return seqs


def test_a_split_by_size_gives_finished_pieces_in_order_that_hold_every_message(tmp_path, router):
    cfg = _cfg(router, split_mb=0.1)
    base = tmp_path / "archive.mcap"
    rec = _InThread(cfg, base)
    rng = np.random.default_rng(0)
    n = 150
    with Bus(router, RUN, "tester", 0, token=False) as bus:
        pubs = [bus.publisher(keys.rollout(RUN, a)) for a in (0, 1)]
        for seq in range(n):
            for a in (0, 1):
                pubs[a].put(_rollout(a, seq, rng))
        _stop(bus)
        summary = rec.join()

    index = load_index(tmp_path / "archive-index.json")
    pieces = archive_pieces(tmp_path)
    assert len(pieces) >= 4, [p.bytes for p in pieces]
    assert [p.path for p in pieces] == [piece_path(base, k) for k in range(len(pieces))]
    assert [p.path.name for p in pieces][:2] == ["archive.mcap", "archive_0001.mcap"]
    assert [e["file"] for e in index["pieces"]] == summary["pieces"] == [p.path.name for p in pieces]
    assert all(p.state == "finished" for p in pieces)
    assert [p.closed_because for p in pieces] == ["split_mb"] * (len(pieces) - 1) + ["stop"]
    for p in pieces[:-1]:  # a piece ends at the first message after it reached 0.1 MB, within a chunk of it
        assert 100_000 <= p.bytes < 100_000 + 40_000, p
    for earlier, later in itertools.pairwise(pieces):
        assert earlier.start_ns <= earlier.end_ns <= later.start_ns
    total = 0
    for p in pieces:  # every piece is a finished MCAP file of its own, self-describing
        assert finished_cleanly(p.path)
        with open(p.path, "rb") as f:
            stats = make_reader(f).get_summary().statistics
        assert stats.message_count == p.messages == sum(1 for _ in read_messages(p.path))
        total += p.messages
        md = read_metadata(p.path)
        assert md["config"]["json"] == dumps_json(cfg) and md["piece"]["number"] == str(p.piece)
        assert sum(int(v) for v in md["counts"].values()) == p.messages
    union = list(read_archive(tmp_path))
    assert len(union) == total == sum(summary["counts"].values())
    assert [m.log_time_ns for m in union] == sorted(m.log_time_ns for m in union)
    seqs = _rollout_seqs(union)
    assert seqs == {keys.rollout(RUN, a): list(range(n)) for a in (0, 1)}
    # MCAP sequence numbers go on counting from piece to piece
    assert [m.sequence for m in union if m.topic == keys.rollout(RUN, 0)] == list(range(n))
    assert summary["counts"][keys.rollout(RUN, 1)] == n and summary["seq_gaps"] == {}
    assert json.loads((tmp_path / "recorder_summary.json").read_text()) == summary


def _start_recorder(cfg_path: Path, base: Path, log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "record", "--config", str(cfg_path),
                             "--archive", str(base)], cwd=ROOT, stdout=open(log, "ab"), stderr=subprocess.STDOUT)


def test_a_recorder_killed_and_started_again_adds_a_piece_and_leaves_the_old_one_alone(tmp_path, router):
    cfg = _cfg(router)
    cfg_path = tmp_path / "config.json"
    cfg_path.write_text(dumps_json(cfg))
    base, log = tmp_path / "archive.mcap", tmp_path / "recorder.log"
    rng = np.random.default_rng(1)
    alive: list[bool] = []
    cond = threading.Condition()

    def on_alive(key: str, is_alive: bool) -> None:
        if keys.alive_role(key) == ("recorder", 0):
            with cond:
                alive.append(is_alive)
                cond.notify_all()

    def wait_for(state: bool, times: int) -> None:
        with cond:
            assert cond.wait_for(lambda: alive.count(state) >= times, timeout=60), (alive, log.read_text())

    with Bus(router, RUN, "tester", 0, token=False) as bus:
        bus.watch_alive(keys.all_alive(RUN), on_alive)
        pub = bus.publisher(keys.rollout(RUN, 0))
        first = _start_recorder(cfg_path, base, log)
        try:
            wait_for(True, 1)
            for seq in range(100):
                pub.put(_rollout(0, seq, rng))
            deadline = time.monotonic() + 20  # the writer flushes a chunk at least every second
            while time.monotonic() < deadline and len(_rollout_seqs(read_messages(base)).get(keys.rollout(RUN, 0), [])) < 100:
                time.sleep(0.2)
            os.kill(first.pid, signal.SIGKILL)
            first.wait(10)
        finally:
            if first.poll() is None:
                first.kill()
        wait_for(False, 1)
        assert not finished_cleanly(base)
        before = hashlib.sha256(base.read_bytes()).hexdigest(), base.stat().st_mtime_ns

        second = _start_recorder(cfg_path, base, log)
        try:
            wait_for(True, 2)
            for seq in range(100, 200):
                pub.put(_rollout(0, seq, rng))
            _stop(bus)
            assert second.wait(30) == 0, log.read_text()
        finally:
            if second.poll() is None:
                second.kill()

    assert (hashlib.sha256(base.read_bytes()).hexdigest(), base.stat().st_mtime_ns) == before
    index = load_index(tmp_path / "archive-index.json")
    assert index["sessions"] == 2
    old, new = index["pieces"]
    assert (old["file"], old["state"], old["session"], old["closed_because"]) == ("archive.mcap", "unfinished", 0,
                                                                                  "recorder died")
    assert (new["file"], new["state"], new["session"], new["closed_because"]) == ("archive_0001.mcap", "finished", 1,
                                                                                  "stop")
    assert old["messages"] >= 100 and old["end_ns"] <= new["start_ns"]
    assert finished_cleanly(tmp_path / "archive_0001.mcap")
    assert read_metadata(tmp_path / "archive_0001.mcap")["config"]["json"] == dumps_json(cfg)
    assert _rollout_seqs(read_archive(base)) == {keys.rollout(RUN, 0): list(range(200))}
    summary = json.loads((tmp_path / "recorder_summary.json").read_text())
    assert summary["pieces"] == ["archive.mcap", "archive_0001.mcap"]
    assert summary["counts"][keys.rollout(RUN, 0)] == 200 and summary["seq_gaps"] == {}  # the new one went on


def test_weights_every_k_keeps_every_kth_broadcast_the_first_and_the_last_and_counts_the_rest(tmp_path, router):
    cfg = _cfg(router, weights_every=3)
    base = tmp_path / "archive.mcap"
    rec = _InThread(cfg, base)
    with Bus(router, RUN, "tester", 0, token=False) as bus:
        weights, metrics = bus.publisher(keys.weights(RUN)), bus.publisher(keys.metrics(RUN, "learner", 0))
        for v in range(11):
            weights.put(wire.encode(wire.Weights(version=v, algo="dqn", tensors=[
                wire.Tensor(name="w", array=wire.from_numpy(np.full(1000, v, np.float32)))])))
            time.sleep(0.01)
            metrics.put(wire.encode(wire.Metrics(role="learner", id=0, values={"i": float(v)})))
            time.sleep(0.01)
        _stop(bus)
        summary = rec.join()

    union = list(read_archive(tmp_path))
    kept = [wire.decode("Weights", m.data).version for m in union if m.topic == keys.weights(RUN)]
    assert kept == [0, 3, 6, 9, 10]  # broadcasts 0, 3, 6, 9 and the last one, held back until the piece closed
    assert summary["skipped"] == {keys.weights(RUN): 6} and summary["weights_every"] == 3
    assert summary["counts"][keys.weights(RUN)] == 5
    assert read_metadata(base)["skipped"] == {keys.weights(RUN): "6"}
    assert load_index(tmp_path / "archive-index.json")["pieces"][0]["weights_skipped"] == 6
    learner = [m for m in union if m.topic == keys.metrics(RUN, "learner", 0)]
    assert [wire.decode("Metrics", m.data).values["i"] for m in learner] == [float(v) for v in range(11)]
    # in log-time order the last broadcast sits where it arrived, before the metrics published after it
    order = [("w", wire.decode("Weights", m.data).version) if m.type_name == "Weights"
             else ("m", int(wire.decode("Metrics", m.data).values["i"])) for m in union
             if m.topic in (keys.weights(RUN), keys.metrics(RUN, "learner", 0))]
    assert order[-3:] == [("m", 9), ("w", 10), ("m", 10)]
    # in the file it is written last, when the piece closes (after the STOP and the recorder's final metrics)
    assert [m.topic for m in read_messages(base)][-1] == keys.weights(RUN)


def test_split_and_weights_every_together_keep_each_pieces_first_and_last_broadcast(tmp_path, router):
    cfg = _cfg(router, split_mb=0.15, weights_every=4)
    rec = _InThread(cfg, tmp_path / "archive.mcap")
    rng = np.random.default_rng(2)
    n = 40
    with Bus(router, RUN, "tester", 0, token=False) as bus:
        weights = bus.publisher(keys.weights(RUN))
        for v in range(n):  # 40 kB each, barely compressible: a piece holds about four
            weights.put(wire.encode(wire.Weights(version=v, algo="dqn", tensors=[
                wire.Tensor(name="w", array=wire.from_numpy(rng.standard_normal(10_000, dtype=np.float32)))])))
            time.sleep(0.005)
        _stop(bus)
        summary = rec.join()

    pieces = archive_pieces(tmp_path)
    assert len(pieces) >= 3
    kept_per_piece = [[wire.decode("Weights", m.data).version for m in read_messages(p.path)
                       if m.topic == keys.weights(RUN)] for p in pieces]
    kept = [v for vs in kept_per_piece for v in vs]
    assert kept == sorted(kept) and kept[0] == 0 and kept[-1] == n - 1
    skipped = summary["skipped"].get(keys.weights(RUN), 0)
    assert len(kept) + skipped == n and skipped > 0
    assert sum(int(read_metadata(p.path)["skipped"].get(keys.weights(RUN), 0)) for p in pieces) == skipped
    assert sum(e["weights_skipped"] for e in load_index(tmp_path / "archive-index.json")["pieces"]) == skipped
    # each piece begins with the first broadcast it got and ends with the last: no version falls between pieces
    for vs, nxt in itertools.pairwise(kept_per_piece):
        if vs and nxt:
            assert nxt[0] == vs[-1] + 1


def test_a_learner_that_leaves_has_its_held_back_last_broadcast_archived_at_once(tmp_path, router):
    cfg = _cfg(router, weights_every=3)
    base = tmp_path / "archive.mcap"
    rec = _InThread(cfg, base)
    with Bus(router, RUN, "learner", 0) as learner:  # its liveliness token goes when it closes
        weights = learner.publisher(keys.weights(RUN))
        for v in range(5):
            weights.put(wire.encode(wire.Weights(version=v, algo="dqn")))
        time.sleep(0.3)
    deadline = time.monotonic() + 10  # the recorder runs on: its writer flushes within about a second
    versions: list[int] = []
    while time.monotonic() < deadline and 4 not in versions:
        time.sleep(0.2)
        versions = [wire.decode("Weights", m.data).version for m in read_messages(base) if m.topic == keys.weights(RUN)]
    assert versions == [0, 3, 4]  # a restarted learner reads the newest version from the archive
    with Bus(router, RUN, "tester", 0, token=False) as bus:
        _stop(bus)
    assert rec.join()["skipped"] == {keys.weights(RUN): 2}
