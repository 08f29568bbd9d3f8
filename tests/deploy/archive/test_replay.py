"""`lanebus replay` as a user runs it (a real process) onto a real Zenoh router: the archived bytes come back in
order, at the recorded pace or faster, under a new run name into the real recorder, through a live run's
access control with the role credentials; a truncated, corrupt or garbage file is one line, never a traceback
(replay and inspect)."""

import os
import re
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np

from lanebus.common.archive.mcap_file import ArchiveWriter, read_messages
from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import RunCredentials
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig, RunConfig
from lanebus.common.config.options import dumps_json
from tests.helpers import ROOT

LANEBUS = [sys.executable, "-m", "lanebus.deploy.cli"]
T0 = 1_765_000_000 * 10**9  # log time of the first archived message


def _messages(run: str, n: int = 40, span_s: float = 2.0) -> list[tuple[str, bytes, int, bool]]:
    """(channel, payload, log time, raw) of a small run: rollouts of two actors, weights (8 KB: Zenoh would
    carry them through shared memory), metrics, one rejected payload, and a STOP last, spread evenly over
    ``span_s``."""
    out, seq = [], [0, 0]
    step = int(span_s * 1e9) // (n - 1)
    for i in range(n - 1):
        t = T0 + i * step
        if i % 5 == 0:
            out.append((keys.weights(run), wire.encode(wire.Weights(version=i // 5 + 1, algo="dqn", tensors=[
                wire.Tensor(name="w", array=wire.from_numpy(np.full(2048, i, np.float32)))])), t, False))
        elif i % 5 == 4:
            out.append((keys.metrics(run, "actor", i % 2), wire.encode(wire.Metrics(role="actor", id=i % 2,
                                                                                     values={"i": float(i)})), t, False))
        else:
            a = i % 2
            out.append((keys.rollout(run, a), wire.encode(wire.Rollout(
                actor_id=a, seq=seq[a], policy_version=i // 5, observations=wire.from_numpy(np.full((3, 2), i, np.float32)),
                actions=wire.from_numpy(np.zeros(2, np.int64)), rewards=wire.from_numpy(np.ones(2, np.float32)),
                log_probs=wire.from_numpy(np.zeros(2, np.float32)))), t, False))
            seq[a] += 1
        if i == 7:
            out.append((f"lanebus/{run}/rollout{keys.REJECTED_SUFFIX}", b"\xff\xfe not a rollout", t, True))
    out.append((keys.control(run), wire.encode(wire.Control(command=wire.Control.STOP, reason="archived")),
                T0 + (n - 1) * step, False))
    return out


def _write(path: Path, run: str = "orig", **kw) -> list[tuple[str, bytes, int, bool]]:
    msgs = _messages(run, **kw)
    with ArchiveWriter(path, metadata={"config": {"json": dumps_json(RunConfig(run=run, actors=2))}}) as w:
        for topic, data, t, raw in msgs:
            w.add(topic, data, t, raw=raw)
    return msgs


def _env(tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "LANEBUS_ROLE_CREDENTIALS"}
    return {**env, "LANEBUS_CREDENTIALS_DIR": str(tmp_path / "creds")}


def _replay(tmp_path: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(LANEBUS + ["replay", "--quiet", *args], capture_output=True, text=True, check=False, cwd=ROOT,
                          env=_env(tmp_path), timeout=timeout)


def _paced(stdout: str) -> float:
    """The seconds the replay took from its first message to its last, as it reports them."""
    found = re.search(r": ([0-9.]+) s for [0-9.]+ s of archive", stdout)
    assert found, stdout
    return float(found.group(1))


class _Listener:
    """Everything published under ``lanebus/**``, with its arrival time."""

    def __init__(self, bus_cfg: BusConfig, delay_s: float = 0.0, **kw):
        self.got: list[tuple[str, bytes, float]] = []
        self.bus = Bus(bus_cfg, "test", "listener", token=False, **kw)

        def on_sample(sample) -> None:
            self.got.append((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))
            time.sleep(delay_s)  # a slow consumer (a recorder compressing, a learner updating)

        self.bus.subscribe_raw("lanebus/**", on_sample)

    def wait(self, n: int, timeout: float = 10.0) -> list[tuple[str, bytes]]:
        deadline = time.monotonic() + timeout
        while len(self.got) < n and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)  # nothing more should come
        return [(k, d) for k, d, _ in self.got]

    @property
    def spread(self) -> float:
        return self.got[-1][2] - self.got[0][2]


def test_replay_sends_every_archived_payload_in_order_at_the_recorded_pace(tmp_path, router):
    sent = _write(tmp_path / "a.mcap")
    expected = [(topic, data) for topic, data, _, raw in sent if not raw]
    listener = _Listener(router)
    try:
        res = _replay(tmp_path, str(tmp_path / "a.mcap"), "--bus.connect", router.connect)
        assert res.returncode == 0, res.stderr
        assert listener.wait(len(expected)) == expected  # the same keys, the same bytes, the same order
        assert _paced(res.stdout) >= 1.95  # the sender keeps the recorded pace (it sleeps, never runs ahead)
        assert 1.0 <= listener.spread <= 2.0 + 2.5  # ~2 s at the receiver (generous: a loaded machine)
    finally:
        listener.bus.close()
    assert f"replayed {len(expected)} messages from 1 archive onto {router.connect}" in res.stdout
    families = {keys.family(t) for t, _ in expected}
    for family in families:
        n = sum(keys.family(t) == family for t, _ in expected)
        assert any(line.split() == [family, str(n)] for line in res.stdout.splitlines()), res.stdout
    assert "1 raw #rejected" in res.stdout and "Traceback" not in res.stderr


def test_speed_10_is_clearly_faster_and_an_unfinished_archive_replays_too(tmp_path, router):
    path = tmp_path / "killed.mcap"
    code = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_replay import _messages
        from lanebus.common.archive.mcap_file import ArchiveWriter
        w = ArchiveWriter({str(path)!r}, chunk_size=1 << 10, flush_seconds=0.0)
        for topic, data, t, raw in _messages("orig"):
            w.add(topic, data, t, raw=raw)
        os._exit(9)  # no finish(): no footer, no summary
    """)
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=False)  # exits 9
    inspected = subprocess.run(LANEBUS + ["inspect", str(path)], capture_output=True, text=True, check=False, cwd=ROOT)
    assert inspected.returncode == 0 and "finished:  NO" in inspected.stdout, inspected.stderr
    kept = [m for m in read_messages(path) if m.type_name != "raw"]
    archived = [(m.topic, m.data) for m in kept]
    assert len(archived) >= 30  # every flushed chunk (the writer flushed after each message)
    span = (kept[-1].log_time_ns - kept[0].log_time_ns) / 1e9  # ~2 s
    listener = _Listener(router)
    try:
        res = _replay(tmp_path, str(path), "--speed", "10", "--bus.connect", router.connect)
        assert res.returncode == 0, res.stderr
        assert listener.wait(len(archived)) == archived
        assert _paced(res.stdout) >= 0.95 * span / 10  # still paced, ten times faster
        assert listener.spread <= 0.5 * span  # ~0.2 s where speed 1 takes ~2 s
    finally:
        listener.bus.close()


def test_as_fast_as_possible_loses_nothing_to_a_slow_subscriber(tmp_path, router):
    # 1500 messages, 300 of them 8 KB weights, to a subscriber that takes 1 ms each: replay is done long before
    # it; with Zenoh's shared-memory transport (on by default for payloads over 3 KB on one host) it lost most
    # of the weights (56 of 300 came through), so replay sends without it
    sent = _write(tmp_path / "a.mcap", n=1500)
    expected = [(topic, data) for topic, data, _, raw in sent if not raw]
    listener = _Listener(router, delay_s=0.001)
    try:
        res = _replay(tmp_path, str(tmp_path / "a.mcap"), "--fast", "--bus.connect", router.connect)
        assert res.returncode == 0, res.stderr
        assert listener.wait(len(expected), timeout=30) == expected
    finally:
        listener.bus.close()


def test_several_archives_are_merged_by_log_time(tmp_path, router):
    sent = [m for m in _messages("orig") if not m[3]]
    for name, part in (("a.mcap", sent[0::2]), ("b.mcap", sent[1::2])):  # alternate messages in two files
        with ArchiveWriter(tmp_path / name) as w:
            for topic, data, t, raw in part:
                w.add(topic, data, t, raw=raw)
    listener = _Listener(router)
    try:
        res = _replay(tmp_path, str(tmp_path / "b.mcap"), str(tmp_path / "a.mcap"), "--fast",
                      "--bus.connect", router.connect)
        assert res.returncode == 0, res.stderr
        assert listener.wait(len(sent)) == [(topic, data) for topic, data, _, _ in sent]
    finally:
        listener.bus.close()
    assert f"replayed {len(sent)} messages from 2 archives" in res.stdout


def test_a_new_run_name_and_a_topics_filter_reach_the_real_recorder_as_a_live_stream(tmp_path, router):
    from lanebus.deploy.archive.recorder import Recorder

    sent = _write(tmp_path / "a.mcap")
    second = tmp_path / "again" / "archive.mcap"
    ready, errors = threading.Event(), []
    recorder = Recorder(RunConfig(run="again", actors=2, bus=router), second, grace_s=0.3, ready=ready)

    def record() -> None:
        try:
            recorder.run()
        except BaseException as exc:  # noqa: BLE001 -- shown by the test
            errors.append(exc)
            ready.set()

    thread = threading.Thread(target=record, daemon=True)
    thread.start()
    assert ready.wait(30) and not errors, errors
    res = _replay(tmp_path, str(tmp_path / "a.mcap"), "--run", "again", "--topics", "rollout,control", "--fast",
                  "--bus.connect", router.connect)
    assert res.returncode == 0, res.stderr
    thread.join(30)  # the replayed STOP stops the recorder, as the live one did
    assert not thread.is_alive() and not errors, errors
    expected = [(keys.with_run(t, "again"), d) for t, d, _, raw in sent
                if not raw and keys.family(t) in ("rollout", "control")]
    recorded = [(m.topic, m.data) for m in read_messages(second) if not m.topic.startswith(
        keys.metrics("again", "recorder", 0))]  # the recorder's own metrics come on top
    assert recorded == expected and all(m.type_name != "raw" for m in read_messages(second))
    assert "as run again, as fast as possible" in res.stdout
    assert "of other families (--topics)" in res.stdout


def test_a_live_runs_router_takes_the_replay_with_the_replay_user_and_refusals_are_named(tmp_path, endpoint,
                                                                                               monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))  # where this process finds them too
    monkeypatch.delenv("LANEBUS_ROLE_CREDENTIALS", raising=False)
    creds = RunCredentials.create(endpoint, "live")
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    sent = _write(tmp_path / "a.mcap", run="live")
    # onto the live run's own keys: its experience and metrics, never its learner's voice or control
    expected = [(t, d) for t, d, _, raw in sent
                if not raw and t not in (keys.control("live"), keys.weights("live"))]
    weights = [d for t, d, _, raw in sent if t == keys.weights("live")]
    assert len(weights) == 8 and len(expected) == len(sent) - 1 - 1 - 8
    with Bus(cfg, "live", "launcher", 0, mode="router", listen=endpoint, credentials=creds):
        listener = _Listener(cfg, credentials=creds.user("recorder"))
        try:
            res = _replay(tmp_path, str(tmp_path / "a.mcap"), "--fast", "--bus.connect", endpoint)
            assert res.returncode == 0, res.stderr
            assert listener.wait(len(expected)) == expected
            assert "1 control (the router of the live run live lets only its launcher publish" in res.stdout
            assert "8 weights (the router of the live run live lets only its learner publish on weights" in res.stdout
            # under another run name no rule of the live run applies: the weights go too
            listener.got.clear()
            res = _replay(tmp_path, str(tmp_path / "a.mcap"), "--fast", "--run", "again", "--topics", "weights",
                          "--bus.connect", endpoint)
            assert res.returncode == 0, res.stderr
            assert listener.wait(8) == [(keys.weights("again"), d) for d in weights]
        finally:
            listener.bus.close()
        creds.file("replay").unlink()  # only the monitor user is left: it may publish nothing
        res = _replay(tmp_path, str(tmp_path / "a.mcap"), "--bus.connect", endpoint)
        assert res.returncode == 1 and "monitor user" in res.stderr and "Traceback" not in res.stderr
        creds.monitor_file.unlink()  # nothing at all: the router refuses the session
        res = _replay(tmp_path, str(tmp_path / "a.mcap"), "--bus.connect", endpoint)
        assert res.returncode == 1 and "no replay credentials" in res.stderr and "Traceback" not in res.stderr


def test_a_truncated_corrupt_or_garbage_file_is_one_line_for_replay_and_inspect(tmp_path, router):
    good = tmp_path / "a.mcap"
    _write(good)
    data = good.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.mcap").write_bytes(b"\x00garbage, not an archive at all" * 10)
    raw = tmp_path / "raw.mcap"  # no compression: a payload's bytes are in the file as they are
    with ArchiveWriter(raw, compression="none", chunk_size=256) as w:
        for i in range(20):
            w.add(keys.metrics("orig", "actor", 0), wire.encode(wire.Metrics(role=f"marker{i:03d}")), T0 + i)
    flipped = bytearray(raw.read_bytes())
    at = bytes(flipped).index(b"marker015")
    flipped[at] ^= 0xFF
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    for name, says in (("cut.mcap", "is cut off or corrupt: it ends inside the record"),
                       ("junk.mcap", "is not an MCAP file")):
        for cmd in (["replay", "--bus.connect", router.connect], ["inspect"]):
            res = subprocess.run(LANEBUS + cmd + [str(tmp_path / name)], capture_output=True, text=True, check=False, cwd=ROOT,
                                 env=_env(tmp_path))
            assert res.returncode == 2 and says in res.stderr, (cmd, res.stderr)
            assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    res = subprocess.run(LANEBUS + ["inspect", str(tmp_path / "flipped.mcap")], capture_output=True, text=True, check=False,
                         cwd=ROOT)
    assert res.returncode == 2 and "is corrupt (CRCValidationError" in res.stderr and "Traceback" not in res.stderr
    res = _replay(tmp_path, str(tmp_path / "flipped.mcap"), "--fast", "--bus.connect", router.connect)
    assert res.returncode == 1 and "is corrupt" in res.stderr and "messages were published)" in res.stderr
    assert "Traceback" not in res.stderr
    res = _replay(tmp_path, str(good), "--topics", "rollout,bogus")
    assert res.returncode == 2 and "'bogus' is not a channel family" in res.stderr and "'weights'" in res.stderr
    res = _replay(tmp_path, str(good), "--fast", "--speed", "3")
    assert res.returncode == 2 and "--fast and --speed 3 disagree" in res.stderr
    res = _replay(tmp_path, str(tmp_path / "missing.mcap"))
    assert res.returncode == 2 and "does not exist" in res.stderr
