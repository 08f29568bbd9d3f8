"""A run's router admits only its two users: roles may publish data but not control, monitors publish nothing;
the user who started the run joins with no flags; anyone else cannot open a session."""

import os
import stat
import time

import pytest

from common import keys, wire
from common.bus import Bus, BusError
from common.config import BusConfig
from common.credentials import RunCredentials


def _wait(pred, timeout=3.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.05)
    return pred()


@pytest.fixture
def creds_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    return tmp_path / "creds"


def test_who_may_join_and_what_they_may_send(endpoint, creds_dir):
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    creds = RunCredentials.create(endpoint, "sealed")
    for path in (creds.role_file, creds.monitor_file, creds.users_file):
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(creds_dir).st_mode) == 0o700
    control, data = [], []
    with Bus(cfg, "sealed", "launcher", 0, mode="router", listen=endpoint, credentials=creds) as launcher:
        with Bus(cfg, "sealed", "learner", 0, credentials=RunCredentials.load_role(endpoint)) as role:
            role.subscribe(keys.control("sealed"), "Control", lambda _k, m: control.append(m.reason))
            role.subscribe(keys.weights("sealed"), "Weights", lambda _k, m: data.append(m.version))
            with pytest.raises(BusError, match="credentials"):  # presents none
                Bus(BusConfig(connect=endpoint, auth=False), "sealed", "intruder", 0)
            (creds_dir / "elsewhere").mkdir()
            os.environ["LANEBUS_CREDENTIALS_DIR"] = str(creds_dir / "elsewhere")  # another user: nothing to find
            with pytest.raises(BusError):
                Bus(cfg, "sealed", "intruder", 1)
            os.environ["LANEBUS_CREDENTIALS_DIR"] = str(creds_dir)
            with Bus(cfg, "sealed", "monitor", 0, token=False) as monitor, \
                    Bus(cfg, "sealed", "actor", 0, credentials=RunCredentials.load_role(endpoint)) as actor:
                seen = []
                monitor.subscribe(keys.weights("sealed"), "Weights", lambda _k, m: seen.append(m.version))
                time.sleep(0.3)
                actor.publisher(keys.weights("sealed")).put(wire.encode(wire.Weights(version=1)))  # a role: data
                actor.publisher(keys.control("sealed")).put(wire.encode(wire.Control(command=wire.Control.STOP,
                                                                                      reason="role")))
                monitor.publisher(keys.weights("sealed")).put(wire.encode(wire.Weights(version=2)))  # read-only
                monitor.publisher(keys.control("sealed")).put(wire.encode(wire.Control(reason="monitor")))
                launcher.publisher(keys.control("sealed")).put(wire.encode(wire.Control(reason="launcher")))
                assert _wait(lambda: control and data and seen)
                time.sleep(0.5)
    assert control == ["launcher"]  # only the launcher (the router itself) reaches the control key
    # the monitor sees the run's data, and what it sends reaches nobody (only its own session, locally)
    assert data == [1] and 1 in seen
    creds.remove()
    assert RunCredentials.find(endpoint) is None and RunCredentials.load_role(endpoint) is None


def test_two_runs_on_one_host_keep_their_own_credentials(creds_dir):
    a = RunCredentials.create("tcp/127.0.0.1:7450", "a")
    b = RunCredentials.create("tcp/127.0.0.1:7451", "b")
    assert len({a.role_file, b.role_file, a.monitor_file, b.monitor_file, a.users_file, b.users_file}) == 6
    assert RunCredentials.load_role("tcp/127.0.0.1:7450") == a.role
    assert RunCredentials.find("tcp/127.0.0.1:7451") == b.monitor
