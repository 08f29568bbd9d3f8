"""A run across hosts: network namespaces the test creates (veth pairs into a bridge in a namespace of its
own), each role a separate `lanebus` command in its own namespace, sharing nothing but the network.

    ns A  lanebus router --bus.listen tcp/A:7447
    ns B  lanebus train --roles learner,recorder --bus.connect tcp/A:7447 --run NAME --actor-ids 2   (coordinator)
    ns C  lanebus actor --bus.connect tcp/A:7447 --run NAME          (no --config, no --id)
    ns D  lanebus actor --bus.connect tcp/A:7447 --run NAME          (the same command, started later)
    ns E  lanebus monitor --bus.connect tcp/A:7447 --run NAME --once 4

The actors fetch the config and an actor id from the coordinator; the archive must hold both actors'
rollouts with no sequence gap, exactly the ones the learner counted, and the greedy policy must learn.
"""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lanebus import deploy
from lanebus.common.archive.mcap_file import read_messages
from lanebus.common.bus import wire

ROOT = Path(deploy.__file__).resolve().parent.parent
CONFIG = ROOT / "deploy" / "configs" / "cartpole_dqn.toml"
SUBNET = "10.231.57"  # a private /24 that nothing on these machines uses (checked before it is taken)
PORT = 7447
STEPS = 20000
THRESHOLD = 150.0  # CartPole DQN at 20k steps with two actors; random play scores about 22


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


class Hosts:
    """Namespaces as hosts on one bridge, and the processes started in them; :meth:`close` ends every process
    (by pid) and deletes every namespace, whatever state the test left them in."""

    def __init__(self, tag: str):
        self.tag = tag
        self.switch = f"{tag}sw"
        self.names: list[str] = []
        self.address: dict[str, str] = {}
        self.procs: list[subprocess.Popen] = []

    def create(self, hosts: list[str]) -> None:
        _ip("netns", "add", self.switch)
        self.names.append(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for i, host in enumerate(hosts, start=1):
            ns = f"{self.tag}{host}"
            _ip("netns", "add", ns)
            self.names.append(ns)
            _ip("-n", self.switch, "link", "add", f"v{host}", "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip("-n", self.switch, "link", "set", f"v{host}", "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{SUBNET}.{i}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            self.address[host] = f"{SUBNET}.{i}"

    def start(self, host: str, args: list[str], log: Path) -> subprocess.Popen:
        """``lanebus ARGS`` inside ``host``'s namespace (`ip netns exec` execs it: the pid is lanebus's)."""
        with open(log, "w") as out:
            proc = subprocess.Popen(["ip", "netns", "exec", f"{self.tag}{host}", sys.executable, "-m", "lanebus.deploy.cli",
                                     *args], stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        for ns in reversed(self.names):
            _ip("netns", "del", ns, check=False)


@pytest.fixture
def hosts():
    tag = f"lb{os.getpid() % 100000}"
    try:
        probe = _ip("netns", "add", f"{tag}probe", check=False)
        why = probe.stderr.strip() if probe.returncode != 0 else ""
    except FileNotFoundError:
        why = "no `ip` command (iproute2)"
    if why:
        pytest.skip(f"this machine cannot create network namespaces (ip netns add: {why}); the multi-host test "
                    "needs root and iproute2")
    _ip("netns", "del", f"{tag}probe", check=False)
    used = _ip("-4", "addr").stdout + _ip("-4", "route").stdout
    if f"{SUBNET}." in used:
        pytest.skip(f"{SUBNET}.0/24 is in use on this machine; the multi-host test needs it free")
    h = Hosts(tag)
    try:
        h.create(["a", "b", "c", "d", "e"])
        yield h
    finally:
        h.close()


def _wait_for(path: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and text in path.read_text():
            return
        time.sleep(0.2)
    raise AssertionError(f"{text!r} never appeared in {path} (exit code {proc.poll()}):\n{path.read_text()[-3000:]}")


def test_a_run_across_hosts(hosts, tmp_path):
    router_at = f"tcp/{hosts.address['a']}:{PORT}"
    router_log, train_log = tmp_path / "router.log", tmp_path / "train.log"
    router = hosts.start("a", ["router", "--bus.listen", router_at], router_log)
    _wait_for(router_log, "listening on", router, 60)

    run = "multihost"
    coordinator = hosts.start("b", ["train", "--config", str(CONFIG), "--steps", str(STEPS), "--run", run,
                                    "--out", str(tmp_path / "runs"), "--bus.connect", router_at,
                                    "--roles", "learner,recorder", "--actor-ids", "2", "--eval.episodes", "10"],
                              train_log)
    joining = ["actor", "--bus.connect", router_at, "--run", run]
    first = hosts.start("c", joining, tmp_path / "actor-c.log")
    _wait_for(tmp_path / "actor-c.log", "joined run", first, 120)
    time.sleep(8)  # the run is training: the second actor joins late, as one started by hand on another host does
    second = hosts.start("d", joining, tmp_path / "actor-d.log")
    _wait_for(tmp_path / "actor-d.log", "joined run", second, 120)
    # a monitor from yet another host sees every role of the run, wherever it runs (the late actor's token comes
    # once its env and network are built: look again if a frame came before it)
    for _ in range(3):
        monitor = hosts.start("e", ["monitor", "--bus.connect", router_at, "--run", run, "--once", "4", "--width",
                                    "160"], tmp_path / "monitor.log")
        assert monitor.wait(120) == 0, (tmp_path / "monitor.log").read_text()
        frame = (tmp_path / "monitor.log").read_text()
        if all(re.search(rf"{role}\s+alive", frame) for role in ("recorder/0", "learner/0", "actor/0", "actor/1")):
            break
    else:
        raise AssertionError(f"the monitor never saw every role alive:\n{frame}")

    assert coordinator.wait(420) == 0, train_log.read_text()[-4000:]
    assert first.wait(60) == 0 and second.wait(60) == 0  # both heard the run's STOP

    # each got its own id from the coordinator
    joined = {log: (tmp_path / log).read_text() for log in ("actor-c.log", "actor-d.log")}
    assert "as actor 0" in joined["actor-c.log"] and "as actor 1" in joined["actor-d.log"], joined

    (run_dir,) = (tmp_path / "runs").glob(f"{run}-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    learner, check = summary["learner"], summary["archive_check"]
    assert check["complete"] and not check["seq_gaps"], check
    assert learner["ingest/seq_gaps"] == 0

    # the archive: every rollout of both actors, numbered without a hole, exactly those the learner took in
    shown = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "inspect", "--json", str(run_dir / "archive.mcap")],
                           capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert shown.returncode == 0, shown.stderr
    sequences = json.loads(shown.stdout)["sequences"]
    for actor in (0, 1):
        key = f"lanebus/{run}/rollout/{actor}"
        (seq,) = [s for s in sequences.values() if s["channel"] == key]  # one process per actor
        assert seq["first"] == 0 and seq["missing"] == 0 and seq["repeated"] == 0, seq
        assert seq["messages"] == learner[f"ingest/rollouts/{actor}"] > 0

    # the late joiner acted at once with the run's current weights, not with a fresh network
    newest, first_piece = -1, None
    for m in read_messages(run_dir / "archive.mcap"):
        if m.topic == f"lanebus/{run}/weights":
            newest = max(newest, int(wire.decode("Weights", m.data).version))
        elif m.topic == f"lanebus/{run}/rollout/1":
            first_piece = wire.decode("Rollout", m.data)
            break
    assert first_piece is not None and first_piece.policy_version >= newest - 2, (first_piece.policy_version, newest)
    assert summary["roles"]["actor/1"]["actor/weights_received"] >= 1

    trained = summary["eval"][0]
    assert trained["episodes"] == 10 and trained["mean_return"] >= THRESHOLD, summary["eval"]
