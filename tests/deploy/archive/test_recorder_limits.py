"""What bounds the recorder: crafted arrays are refused with a reason (never a crash, never lost uncounted), refused
traffic is archived only up to its budget per channel and minute (the rest counted), and a nearly full disk stops
the recorder with its archive finished and the reason said; on a real Zenoh router with real MCAP files."""

import shutil
import time
from collections import namedtuple

import numpy as np
import pytest

from lanebus.common.archive.mcap_file import ArchiveError, finished_cleanly, read_messages, read_metadata
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.common.config import RecordConfig, RunConfig
from lanebus.deploy.archive.recorder import Recorder, run_recorder
from lanebus.deploy.archive.recorder_limits import DiskGuard, RejectedBudget
from tests.deploy.archive.recorder_thread import RecorderThread
from tests.helpers import crafted_arrays

RUN = "limits"
Usage = namedtuple("Usage", "total used free")


def _cfg(router, **record) -> RunConfig:
    return RunConfig(run=RUN, actors=1, bus=router, record=RecordConfig(**record))


def _rollout(seq: int, array: dict | None = None) -> bytes:
    msg = wire.Rollout(actor_id=0, seq=seq, observations=wire.from_numpy(np.zeros((3, 4), np.float32)),
                       actions=wire.from_numpy(np.zeros(2, np.int64)), rewards=wire.from_numpy(np.ones(2, np.float32)),
                       log_probs=wire.from_numpy(np.full(2, -0.69, np.float32)))
    if array is not None:
        msg.observations.CopyFrom(wire.Array(**array))
    return wire.encode(msg)


def test_the_budget_bounds_payloads_and_bytes_per_channel_and_window():
    now = [0.0]
    budget = RejectedBudget(per_min=3, mb_per_min=0.001, clock=lambda: now[0])  # 1000 bytes
    assert [budget.take("a", 10) for _ in range(4)] == [True, True, True, False]
    assert budget.take("b", 600) and not budget.take("b", 600) and budget.take("b", 400)  # per channel, by bytes
    now[0] = 60.0  # the next minute
    assert budget.take("a", 10) and budget.take("b", 1000)
    assert not RejectedBudget(per_min=0, mb_per_min=16).take("a", 1)


def test_the_disk_guard_looks_every_so_often_and_names_the_free_space(tmp_path, monkeypatch):
    free, now, looked = [10**12], [0.0], []

    def usage(path):
        looked.append(path)
        return Usage(2 * 10**12, 10**12, free[0])

    monkeypatch.setattr(shutil, "disk_usage", usage)
    guard = DiskGuard(tmp_path / "archive.mcap", min_free_mb=500, every_s=1.0, clock=lambda: now[0])
    assert guard.low() == "" and looked == [tmp_path]
    free[0] = 100 * 10**6
    now[0] = 0.5
    assert guard.low() == "" and len(looked) == 1  # not time to look again
    now[0] = 1.0
    assert guard.low() == (f"the archive's filesystem ({tmp_path}) has 100 MB free, less than "
                           "--record.min-free-mb 500")
    assert DiskGuard(tmp_path / "a.mcap", min_free_mb=0).low(force=True) == ""  # 0: no check


def test_the_recorders_check_gives_a_crafted_arrays_reason_and_never_raises(tmp_path, router):
    rec = Recorder(_cfg(router), tmp_path / "archive.mcap")
    rec.actor_ids = 1
    for name, array in crafted_arrays().items():
        assert rec._check(keys.rollout(RUN, 0), _rollout(0, array)) in ("bad_shape", "bad_dtype"), name
    assert rec._check(keys.rollout(RUN, 0), _rollout(0)) == ""


def _InThread(cfg, path):
    return RecorderThread(cfg, path, grace_s=0.3)


def test_refused_traffic_is_archived_up_to_its_budget_and_the_rest_counted(tmp_path, router):
    path = tmp_path / "archive.mcap"
    rec = _InThread(_cfg(router, rejected_per_min=4), path)
    crafted = list(crafted_arrays().values())
    with Bus(router, RUN, "tester", 0, token=False) as bus:
        pub = bus.publisher(keys.rollout(RUN, 0))
        for seq in range(20):
            pub.put(_rollout(seq, crafted[seq % len(crafted)]))
        pub.put(_rollout(0))
        time.sleep(0.5)
        bus.publisher(keys.control(RUN)).put(wire.encode(wire.Control(command=wire.Control.STOP)))
        summary = rec.join()
    channel = keys.rejected_channel(keys.rollout(RUN, 0))
    assert sum(summary["rejected"][channel].values()) == 20  # every one counted by reason
    assert set(summary["rejected"][channel]) == {"bad_shape", "bad_dtype"}
    assert summary["counts"][channel] == 4 and summary["rejected_skipped"] == {channel: 16}
    assert summary["counts"][keys.rollout(RUN, 0)] == 1  # good traffic is never held back
    assert sum(1 for m in read_messages(path) if m.topic == channel) == 4
    assert read_metadata(path)["rejected_skipped"] == {channel: "16"}


def test_a_nearly_full_disk_stops_the_recorder_with_its_archive_finished(tmp_path, router, monkeypatch):
    free = [10**12]
    monkeypatch.setattr(shutil, "disk_usage", lambda _p: Usage(2 * 10**12, 10**12, free[0]))
    path = tmp_path / "archive.mcap"
    rec = _InThread(_cfg(router, min_free_mb=1000), path)
    with Bus(router, RUN, "tester", 0, token=False) as bus:
        pub = bus.publisher(keys.rollout(RUN, 0))
        pub.put(_rollout(0))
        time.sleep(0.5)
        free[0] = 10 * 10**6  # 10 MB left: no STOP comes, the recorder stops by itself
        summary = rec.join(timeout=10)
        pub.put(_rollout(1))
    assert "has 10 MB free, less than --record.min-free-mb 1000" in summary["disk_low"]
    assert rec.recorder.stopped_because == "the archive's filesystem is nearly full"
    assert finished_cleanly(path) and summary["counts"][keys.rollout(RUN, 0)] == 1
    with pytest.raises(ArchiveError, match="has 10 MB free.*the recorder did not start"):  # nor does the next one
        run_recorder(_cfg(router, min_free_mb=1000), path)
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".mcap"] == ["archive.mcap"]
