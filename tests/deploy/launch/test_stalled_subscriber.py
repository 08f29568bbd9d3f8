"""A subscriber that stops reading (SIGSTOP: a paused terminal, a sleeping laptop, a slow link) in a real
CartPole run: an observer's stop costs the run nothing, and Ctrl-C ends a run whatever a client does.

Measured before the fix (common/bus/observers.py): 2500 env steps/s went to 0 a few seconds after the
subscriber stopped, and the launcher took 117-132 s to end after SIGINT.
"""

import os
import signal
import subprocess
import sys
import time

import pytest

from lanebus.common.bus import keys
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
from lanebus.deploy.observe.monitor import monitor_credential
from tests.cartpole_run import start_run, wait_until_training
from tests.helpers import ROOT

# a process that subscribes to everything the run says, as `lanebus monitor` does, and never reads on its own
_SUBSCRIBER = """
import sys, time
from lanebus.common.bus import keys
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
from lanebus.deploy.observe.monitor import monitor_credential
endpoint, run, observer = sys.argv[1], sys.argv[2], sys.argv[3] == "observer"
bus_cfg, credential = monitor_credential(BusConfig(connect=endpoint))
bus = Bus(bus_cfg, run, "monitor", 0, token=False, credentials=credential, observer=observer)
bus.subscribe_raw(keys.everything(run), lambda sample: sample.payload.to_bytes())
print("subscribed", flush=True)
time.sleep(600)
"""


def _stalled_subscriber(endpoint: str, run: str, observer: bool) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER, endpoint, run, "observer" if observer else "role"],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "subscribed"
    time.sleep(1.0)  # its subscription has reached the router
    os.kill(proc.pid, signal.SIGSTOP)
    return proc


def _learner_steps(endpoint: str, run: str):
    """The learner's env steps as its metrics say them, read by an observer session of this test's own."""
    bus_cfg, credential = monitor_credential(BusConfig(connect=endpoint))
    bus = Bus(bus_cfg, run, "monitor", 1, token=False, credentials=credential, observer=True)
    seen = {"steps": 0.0}
    bus.subscribe(keys.metrics(run, "learner", 0), "Metrics",
                  lambda _k, m: seen.__setitem__("steps", m.values.get("learner/env_steps", seen["steps"])))
    return bus, seen


@pytest.fixture
def run_env(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    monkeypatch.delenv("LANEBUS_ROLE_CREDENTIALS", raising=False)


def _end(*procs):
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.communicate(timeout=60)


def test_a_stopped_observer_does_not_hold_up_the_run(tmp_path, endpoint, run_env):
    run = start_run(tmp_path, endpoint, "stallobs", ("--steps", "2000000"))
    subscriber = watcher = None
    try:
        wait_until_training(tmp_path, "stallobs")
        subscriber = _stalled_subscriber(endpoint, "stallobs", observer=True)
        watcher, seen = _learner_steps(endpoint, "stallobs")
        time.sleep(8.0)  # the stopped subscriber's socket buffers fill within a few seconds (measured: 0 steps/s by 8 s)
        before = seen["steps"]
        time.sleep(8.0)
        after = seen["steps"]
        # CartPole's two actors step thousands a second here; 0 is what a held-up run shows
        assert after - before > 2000, (before, after)
        start = time.monotonic()
        run.send_signal(signal.SIGINT)
        _, err = run.communicate(timeout=90)
        assert run.returncode == 130, err[-3000:]
        assert time.monotonic() - start < 30, err[-3000:]
        assert "every role was stopped and the archive finished" in err
    finally:
        if watcher is not None:
            watcher.close(timeout=10)
        _end(run, subscriber)


def test_ctrl_c_ends_a_run_that_a_stalled_client_holds_up(tmp_path, endpoint, run_env):
    """A client that is not an observer (a role's session, on another host, stopped): the run waits for it (up to
    the 60 s lease: common/bus/session.py STALL_TOLERANCE_S), but Ctrl-C still ends the run, within a bounded time."""
    run = start_run(tmp_path, endpoint, "stallrole", ("--steps", "2000000"))
    subscriber = None
    try:
        wait_until_training(tmp_path, "stallrole")
        subscriber = _stalled_subscriber(endpoint, "stallrole", observer=False)
        time.sleep(10.0)  # the run is held up by now
        start = time.monotonic()
        run.send_signal(signal.SIGINT)
        _, err = run.communicate(timeout=120)
        took = time.monotonic() - start
        assert run.returncode == 130, err[-3000:]
        # STOP's put given up after 2 s, every role ended within 10 s of SIGTERM, the router's close given up
        # after 10 s (deploy/launch/launcher.py); before, the put alone waited for the lease
        assert took < 45, (took, err[-3000:])
        archive = next(tmp_path.glob("stallrole-*/archive.mcap"))
        from lanebus.common.archive.mcap_file import read_messages

        assert any(m.topic == keys.rollout("stallrole", 0) for m in read_messages(archive))  # a finished archive
    finally:
        _end(run, subscriber)
