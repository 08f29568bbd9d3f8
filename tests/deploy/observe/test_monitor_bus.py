"""`lanebus monitor` on a real Zenoh router: through a run's access control as the read-only monitor user it
sees tokens and metrics and puts nothing on the bus (no token, no data); a replayed archive shows as a run;
`lanebus monitor --once` as a user runs it prints one frame and exits 0; an unreachable router is one line."""

import os
import subprocess
import sys
import time

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import RunCredentials
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
from lanebus.deploy.archive.replay import ReplayConfig, replay
from lanebus.deploy.observe.monitor import MonitorConfig, MonitorFeed, MonitorState
from tests.helpers import ROOT


def _wait(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.05)
    return pred()


def _actor_metrics(run, actor, i, episode=True):
    values = {"actor/env_steps": 100.0 * (i + 1), "actor/episodes": float(i), "policy/version": float(i)}
    if episode:
        values["charts/episodic_return"] = float(i)
    return wire.encode(wire.Metrics(role="actor", id=actor, wall_time=1000.0 + i, values=values))


def test_through_a_runs_access_control_it_sees_everything_and_sends_nothing(endpoint, tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    creds = RunCredentials.create(endpoint, "sealed")
    monkeypatch.setenv("LANEBUS_ROLE_CREDENTIALS", str(creds.file("actor")))  # a role's environment: still the monitor user
    tokens, data = [], []
    with Bus(cfg, "sealed", "launcher", 0, mode="router", listen=endpoint, credentials=creds) as launcher:
        launcher.watch_alive("lanebus/**", lambda k, alive: tokens.append((k, alive)))
        launcher.subscribe_raw("**", lambda s: data.append(str(s.key_expr)))
        state = MonitorState()
        with MonitorFeed(MonitorConfig(bus=cfg), state) as feed, \
                Bus(cfg, "sealed", "actor", 0, credentials=RunCredentials.load(endpoint, "actor")) as actor:
            assert feed.bus is not None
            pub = actor.publisher(keys.metrics("sealed", "actor", 0))
            time.sleep(0.3)
            for i in range(3):
                pub.put(_actor_metrics("sealed", 0, i))
            assert _wait(lambda: state.current() is not None and state.current().episodes == 3)
            run = state.current()
            assert run.name == "sealed" and run.processes[("actor", 0)].alive  # its token, through the router
            assert run.processes[("launcher", 0)].alive and run.processes[("actor", 0)].mean_return == 1.0
            time.sleep(0.3)
    # the only tokens are the roles', the only data the actor's: nothing of the monitor's
    assert keys.alive("sealed", "actor", 0) in {k for k, _ in tokens}
    assert {k for k, _ in tokens} <= {keys.alive("sealed", "actor", 0), keys.alive("sealed", "launcher", 0)}
    assert set(data) == {keys.metrics("sealed", "actor", 0)}
    creds.remove()


def test_a_replayed_archive_shows_as_a_run(router, tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    monkeypatch.delenv("LANEBUS_ROLE_CREDENTIALS", raising=False)
    path = tmp_path / "a.mcap"
    t0 = 1_765_000_000 * 10**9
    with ArchiveWriter(path) as w:
        for i in range(10):
            for a in range(2):
                w.add(keys.metrics("orig", "actor", a), _actor_metrics("orig", a, i), t0 + i * 10**8)
                w.add(keys.rollout("orig", a), wire.encode(wire.Rollout(actor_id=a, actor_epoch=5 + a)), t0 + i * 10**8)
        w.add(keys.metrics("orig", "recorder", 0), wire.encode(wire.Metrics(
            role="recorder", id=0, values={"recorder/messages": 41.0, "recorder/bytes": 1234.0})), t0 + 10**9)
    state = MonitorState()
    with MonitorFeed(MonitorConfig(bus=router), state):
        time.sleep(0.3)
        result = replay([str(path)], ReplayConfig(speed=0, run="again", bus=router), progress=False)
        assert sum(result.published.values()) == 41
        assert _wait(lambda: state.current() is not None and state.current().episodes == 20)
    run = state.current()
    assert run.name == "again" and not run.tokens_seen()  # archives carry no liveliness tokens
    assert [p.name for p in run.actors()] == ["actor/0", "actor/1"]
    assert run.processes[("actor", 0)].env_steps == 1000.0 and run.processes[("actor", 1)].epochs == [6]
    assert run.one("recorder").value("recorder/bytes") == 1234.0 and run.messages["rollout"] == 20


def _lanebus(tmp_path, *args, timeout=60):
    env = {k: v for k, v in os.environ.items() if k != "LANEBUS_ROLE_CREDENTIALS"}
    return subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "monitor", *args], capture_output=True, text=True,
                          cwd=ROOT, env={**env, "LANEBUS_CREDENTIALS_DIR": str(tmp_path / "creds")}, timeout=timeout)


def test_once_prints_one_frame_and_a_dead_endpoint_is_one_line(router, tmp_path):
    with Bus(router, "cli", "actor", 1) as actor:
        pub = actor.publisher(keys.metrics("cli", "actor", 1))
        proc = subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "monitor", "--once", "3", "--width", "120",
                                 "--bus.connect", router.connect], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, cwd=ROOT, env={**os.environ, "LANEBUS_CREDENTIALS_DIR": str(tmp_path)})
        for i in range(25):  # whenever its session opens within these 2.5 s, it hears some
            pub.put(_actor_metrics("cli", 1, i))
            time.sleep(0.1)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "run cli (newest on the bus)" in out and "actors" in out and "episode return against env steps" in out
    assert "actor/1" in out and "alive" in out, out
    dead = _lanebus(tmp_path, "--once", "1", "--bus.connect", "tcp/127.0.0.1:9")
    assert dead.returncode == 1 and dead.stderr.startswith("lanebus monitor: error: could not reach"), dead.stderr
    assert "Traceback" not in dead.stderr
    bad = _lanebus(tmp_path, "--run", "no spaces", "--once", "1")
    assert bad.returncode == 2 and "--run" in bad.stderr and "Traceback" not in bad.stderr


def test_it_waits_for_the_router_and_follows_the_next_run_on_the_endpoint(endpoint, tmp_path, monkeypatch):
    """Started before the run (no router yet) it keeps trying; the next run on the same endpoint has new
    credentials, and the monitor opens a new session with them."""
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    state = MonitorState()
    feed = MonitorFeed(MonitorConfig(bus=cfg), state)
    try:
        assert not feed.maintain() and "could not reach" in feed.error and feed.sessions == 0
        for i, run in enumerate(("first", "second")):
            creds = RunCredentials.create(endpoint, run)
            with Bus(cfg, run, "launcher", 0, mode="router", listen=endpoint, credentials=creds), \
                    Bus(cfg, run, "learner", 0, credentials=RunCredentials.load(endpoint, "learner")):
                assert feed.maintain(now=time.monotonic() + 100) and feed.error == "" and feed.sessions == i + 1
                assert _wait(lambda: state.current() is not None and state.current().name == run
                             and state.current().processes.get(("learner", 0)) is not None
                             and state.current().processes[("learner", 0)].alive)
            creds.remove()
            assert _wait(lambda: state.current().phase(time.monotonic()) == "ended")  # its tokens went
        assert sorted(state.runs) == ["first", "second"]
    finally:
        feed.close()
