"""A run's credential files are presented only while the launcher that wrote them runs: a killed launcher's
files (it could not remove them) are ignored and swept by the next run, so a later router on the same port,
another run, is not handed a password it refuses."""

import json
import os

import pytest

from lanebus.common.bus.credentials import RUN_IDENTITIES, EndpointInUse, RunCredentials, remove_stale
from tests.helpers import credentials_of_a_dead_launcher

EP = "tcp/127.0.0.1:7999"


@pytest.fixture
def creds_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    return tmp_path / "creds"


def test_a_live_launchers_files_are_found(creds_dir):
    creds = RunCredentials.create(EP, "local")
    assert RunCredentials.find(EP) == creds.monitor
    assert RunCredentials.find_monitor(EP) == (creds.monitor, "local")
    assert RunCredentials.find_replay(EP) == (creds.user("replay"), "local")
    assert all(RunCredentials.load(EP, i) == creds.user(i) for i in RUN_IDENTITIES)
    owner = json.loads(creds.file("actor").read_text())["owner"]
    assert owner["pid"] == os.getpid()


def test_a_dead_launchers_files_are_never_presented(creds_dir, monkeypatch):
    credentials_of_a_dead_launcher(EP, "local")
    assert len(list(creds_dir.glob("*.json"))) == len(RUN_IDENTITIES)  # left behind
    assert RunCredentials.find(EP) is None
    assert RunCredentials.find_monitor(EP) is None
    assert RunCredentials.find_replay(EP) is None
    assert all(RunCredentials.load(EP, i) is None for i in RUN_IDENTITIES)
    monkeypatch.setenv("LANEBUS_ROLE_CREDENTIALS", str(next(creds_dir.glob("*.actor.json"))))
    assert RunCredentials.find(EP) is None  # a role's own file too


def test_a_pid_taken_by_another_process_is_not_the_launcher(creds_dir):
    creds = RunCredentials.create(EP, "local")
    path = creds.file("monitor")
    data = json.loads(path.read_text())
    data["owner"]["start"] = "1"  # this pid, started at another time: a later process that got the pid
    path.write_text(json.dumps(data))
    assert RunCredentials.find_monitor(EP) is None
    data.pop("owner")  # a file from before owners were recorded
    path.write_text(json.dumps(data))
    assert RunCredentials.find_monitor(EP) is None
    data["owner"] = {"host": "another-host", "pid": 1, "start": "1"}  # a shared home: no telling, so trusted
    path.write_text(json.dumps(data))
    assert RunCredentials.find_monitor(EP) == (creds.monitor, "local")


def test_the_next_run_sweeps_dead_runs_and_keeps_live_ones(creds_dir):
    dead = "tcp/127.0.0.1:7998"
    credentials_of_a_dead_launcher(dead, "gone")
    live = RunCredentials.create(EP, "local")  # sweeps as it starts
    names = sorted(p.name for p in creds_dir.iterdir())
    assert not [n for n in names if "7998" in n]
    assert len([n for n in names if "7999" in n]) == len(RUN_IDENTITIES) + 1  # identities and the users file
    (creds_dir / "half-written.json").write_text('{"endpoint": ')  # another launcher's file mid-write
    credentials_of_a_dead_launcher(dead, "gone again")
    removed = remove_stale(creds_dir)
    assert sorted(p.name for p in removed) == sorted(
        [f"tcp_127.0.0.1_7998.{i}.json" for i in RUN_IDENTITIES] + ["tcp_127.0.0.1_7998.users"])
    assert (creds_dir / "half-written.json").exists()
    assert RunCredentials.find(EP) == live.monitor


def test_a_second_run_on_a_live_runs_endpoint_is_refused_and_touches_nothing(creds_dir):
    first = RunCredentials.create(EP, "first")
    before = {p.name: p.read_bytes() for p in creds_dir.iterdir()}
    with pytest.raises(EndpointInUse, match=rf"{EP} is in use by run 'first' \(its launcher, pid {os.getpid()} on "):
        RunCredentials.create(EP, "second")
    assert {p.name: p.read_bytes() for p in creds_dir.iterdir()} == before  # the first run's roles still get in
    assert RunCredentials.load(EP, "actor") == first.user("actor")
    first.remove()
    assert RunCredentials.create(EP, "second").run == "second"  # once it ended, the endpoint is free


def test_a_dead_runs_files_or_a_lone_users_file_do_not_hold_the_endpoint(creds_dir):
    credentials_of_a_dead_launcher(EP, "gone")
    assert RunCredentials.create(EP, "next").users_file.read_text().count("lanebus-next-") == len(RUN_IDENTITIES)
    for p in creds_dir.glob("*.json"):  # a launcher killed between its users file and its identity files
        p.unlink()
    assert RunCredentials.create(EP, "after").run == "after"


def test_a_killed_launcher_not_yet_reaped_holds_nothing(creds_dir):
    import signal
    import subprocess
    import sys
    import time

    code = f"from lanebus.common.bus.credentials import RunCredentials; RunCredentials.create({EP!r}, 'killed'); print('up', flush=True); import time; time.sleep(60)"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        assert RunCredentials.find_monitor(EP) is not None
        proc.send_signal(signal.SIGKILL)
        deadline = time.monotonic() + 10
        while "Z" not in open(f"/proc/{proc.pid}/stat").read().rsplit(")", 1)[1].split()[0]:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert RunCredentials.find_monitor(EP) is None  # a zombie: its files are a dead launcher's
        assert RunCredentials.create(EP, "next").run == "next"
    finally:
        proc.kill()
        proc.wait()
