"""A run's router admits only clients with the run's credentials; the user who started it joins with no flags."""

import os
import stat
import time

import pytest

from common import keys, wire
from common.bus import Bus, BusError
from common.config import BusConfig
from common.credentials import RunCredentials


@pytest.fixture
def creds_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    return tmp_path / "creds"


def test_only_clients_with_the_runs_credentials_get_in(endpoint, creds_dir):
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    creds = RunCredentials.create(endpoint, "sealed")
    assert stat.S_IMODE(os.stat(creds.path).st_mode) == 0o600 and stat.S_IMODE(os.stat(creds_dir).st_mode) == 0o700
    got = []
    with Bus(cfg, "sealed", "launcher", 0, mode="router", listen=endpoint, credentials=creds):
        with Bus(cfg, "sealed", "learner", 0) as insider:  # finds the credentials by endpoint: no flags
            insider.subscribe(keys.control("sealed"), "Control", lambda _k, m: got.append(m.reason))
            with pytest.raises(BusError, match="credentials"):  # presents none
                Bus(BusConfig(connect=endpoint, auth=False), "sealed", "intruder", 0)
            (creds_dir / "elsewhere").mkdir()
            os.environ["LANEBUS_CREDENTIALS_DIR"] = str(creds_dir / "elsewhere")  # another user: nothing to find
            with pytest.raises(BusError):
                Bus(cfg, "sealed", "intruder", 1)
            os.environ["LANEBUS_CREDENTIALS_DIR"] = str(creds_dir)
            with Bus(cfg, "sealed", "monitor", 0) as monitor:
                pub = monitor.publisher(keys.control("sealed"))
                time.sleep(0.3)
                pub.put(wire.encode(wire.Control(reason="hello from the same user")))
                deadline = time.monotonic() + 5
                while not got and time.monotonic() < deadline:
                    time.sleep(0.05)
    assert got == ["hello from the same user"]
    creds.remove()
    assert RunCredentials.find(endpoint) is None
