"""The recorder finishes its archive before it closes its Zenoh session, on STOP and on a SIGTERM
(KeyboardInterrupt) in its loop: a process that then dies in the close, or never returns from it (its
router went with a killed launcher), still leaves a finished archive and its summary. A recorder process
that gets a burst of SIGTERMs (a killed launcher's threads each send the parent-death signal as they die)
finishes it too. Real router, real MCAP files; the session's close is wrapped only to look at the files at
the moment it begins."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from lanebus.common.archive.mcap_file import finished_cleanly, read_messages
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.common.config import RunConfig
from lanebus.common.config.options import dumps_json
from lanebus.deploy.archive.recorder import Recorder
from tests.helpers import ROOT

RUN = "closing"


def _watch_close(monkeypatch, archive, seen: dict) -> None:
    """Note, when a Bus begins to close, whether the archive is finished and its summary written."""
    close = Bus.close

    def noting_close(self):
        if self.role == "recorder":
            summary = archive.parent / "recorder_summary.json"
            seen["finished"] = finished_cleanly(archive)
            seen["summary"] = json.loads(summary.read_text()) if summary.exists() else None
        close(self)

    monkeypatch.setattr(Bus, "close", noting_close)


def _recorder_in_thread(recorder: Recorder) -> tuple[threading.Thread, list]:
    ready, errors = threading.Event(), []
    recorder.ready = ready

    def run():
        try:
            recorder.run()
        except BaseException as exc:  # noqa: BLE001 -- the test looks at it
            errors.append(exc)
            ready.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    assert ready.wait(30), errors
    return thread, errors


def _publish_metrics(router, n: int) -> None:
    with Bus(router, RUN, "tester", token=False) as bus:
        pub = bus.publisher(keys.metrics(RUN, "tester", 0))
        time.sleep(0.5)  # the recorder's subscription is matched
        for i in range(n):
            pub.put(wire.encode(wire.Metrics(role="tester", id=0, values={"i": float(i)})))
        time.sleep(0.5)


@pytest.mark.parametrize("ending", ["stop", "sigterm"])
def test_the_archive_is_finished_before_the_bus_closes(tmp_path, router, monkeypatch, ending):
    archive = tmp_path / "archive.mcap"
    seen: dict = {}
    _watch_close(monkeypatch, archive, seen)
    recorder = Recorder(RunConfig(run=RUN, bus=router), archive, grace_s=0.2)
    if ending == "sigterm":  # what the CLI's SIGTERM handler raises in the main thread, wherever the loop is
        interrupt = threading.Event()
        tick = recorder.tick

        def tick_or_interrupt():
            if interrupt.is_set():
                raise KeyboardInterrupt("signal 15")
            tick()

        recorder.tick = tick_or_interrupt
    thread, errors = _recorder_in_thread(recorder)
    _publish_metrics(router, 25)
    if ending == "stop":
        with Bus(router, RUN, "launcher", token=False) as bus:
            bus.publisher(keys.control(RUN)).put(wire.encode(wire.Control(command=wire.Control.STOP, reason="test")))
            thread.join(30)
    else:
        interrupt.set()
        thread.join(30)
    assert not thread.is_alive()
    if ending == "stop":
        assert errors == []
    else:
        assert len(errors) == 1 and isinstance(errors[0], KeyboardInterrupt), errors
    assert seen == {"finished": True, "summary": seen["summary"]}, "the archive was not finished before the close"
    assert seen["summary"]["counts"][keys.metrics(RUN, "tester", 0)] == 25
    kept = [m for m in read_messages(archive) if m.topic == keys.metrics(RUN, "tester", 0)]
    assert [wire.decode("Metrics", m.data).values["i"] for m in kept] == [float(i) for i in range(25)]


def test_a_burst_of_sigterms_still_leaves_a_finished_archive(tmp_path, router):
    cfg_path, archive, log = tmp_path / "config.json", tmp_path / "archive.mcap", tmp_path / "recorder.log"
    cfg_path.write_text(dumps_json(RunConfig(run=RUN, bus=router)))
    with open(log, "ab") as out:
        recorder = subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "record", "--config", str(cfg_path),
                                     "--archive", str(archive)], cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while not archive.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)  # its subscription is declared
        _publish_metrics(router, 200)
        deadline = time.monotonic() + 20  # the writer flushes a chunk at least every second
        topic = keys.metrics(RUN, "tester", 0)
        while sum(m.topic == topic for m in read_messages(archive)) < 200 and time.monotonic() < deadline:
            time.sleep(0.2)
        until = time.monotonic() + 2.0  # a signal every millisecond: the first starts the shutdown, the rest
        while recorder.poll() is None and time.monotonic() < until:  # land in every step of it
            os.kill(recorder.pid, signal.SIGTERM)
            time.sleep(0.001)
        code = recorder.wait(30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
    assert code == 130, log.read_text()[-3000:]  # interrupted, cleanly
    assert finished_cleanly(archive), log.read_text()[-3000:]
    (piece,) = json.loads((tmp_path / "archive-index.json").read_text())["pieces"]
    assert piece["state"] == "finished", piece
    summary = json.loads((tmp_path / "recorder_summary.json").read_text())
    assert summary["counts"][topic] == 200
    assert [wire.decode("Metrics", m.data).values["i"] for m in read_messages(archive) if m.topic == topic] == \
        [float(i) for i in range(200)]
