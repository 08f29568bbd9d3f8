"""`lanebus foxglove`: a real Foxglove WebSocket client (the ws-protocol, over `websockets`) subscribes to a
channel the bridge advertises and decodes what a role published on a real router, with the advertised schema."""

from __future__ import annotations

import base64
import json
import queue
import struct
import threading
import time

import pytest

from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import ROLE_CREDENTIALS_ENV, RunCredentials
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install -e '.[test]' installs it)")
ws_client = pytest.importorskip("websockets.sync.client", reason="websockets is not installed (pip install -e '.[test]')")

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402

from lanebus.deploy.observe.foxglove_bridge import FoxgloveConfig, monitor_credential, run_bridge  # noqa: E402

RUN = "fox"


def decoder(channel: dict):
    """A message class built from nothing but what the server advertised: its FileDescriptorSet."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf"
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


@pytest.fixture
def sealed_run(endpoint, tmp_path, monkeypatch):
    """A run's router as `lanebus train` makes it (usrpwd users, access control), in a role's environment."""
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    creds = RunCredentials.create(endpoint, RUN)
    monkeypatch.setenv(ROLE_CREDENTIALS_ENV, str(creds.file("learner")))  # the bridge must still be the monitor
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    with Bus(cfg, RUN, "launcher", 0, mode="router", listen=endpoint, credentials=creds):
        yield cfg, creds


def test_the_bridge_presents_the_monitor_user_even_in_a_roles_environment(sealed_run):
    cfg, creds = sealed_run
    _, credential, run = monitor_credential(cfg)
    assert credential == creds.monitor and run == RUN


def test_a_foxglove_client_decodes_live_metrics_with_the_advertised_schema(sealed_run):
    cfg, _ = sealed_run
    started, stop, said = queue.Queue(), threading.Event(), []
    bridge_thread = threading.Thread(target=run_bridge, args=(FoxgloveConfig(port=0, bus=cfg),),
                                     kwargs={"out": said.append, "stop": stop, "started": started.put}, daemon=True)
    bridge_thread.start()
    bridge = started.get(timeout=30)
    topic = keys.metrics(RUN, "learner", 0)
    publishing = threading.Event()
    publishing.set()

    def publish(pub):
        i = 0
        while publishing.is_set():
            pub.put(wire.encode(wire.Metrics(role="learner", id=0, wall_time=time.time(),
                                             values={"charts/mean_return": 30.0 + i, "learner/env_steps": 100.0 * i})))
            pub.put(b"\xff\xff\xff")  # does not decode as Metrics: counted, never forwarded
            i += 1
            time.sleep(0.05)

    try:
        with Bus(cfg, RUN, "learner", 0, credentials=RunCredentials.load(cfg.connect, "learner")) as role:
            publisher = threading.Thread(target=publish, args=(role.publisher(topic),), daemon=True)
            publisher.start()
            try:
                got = _subscribe_and_receive(bridge.port, topic)
            finally:
                publishing.clear()
                publisher.join(5)
    finally:
        stop.set()
        bridge_thread.join(15)
    assert len(got) == 3
    for m in got:
        assert m.role == "learner"
        assert m.values["learner/env_steps"] == 100.0 * (m.values["charts/mean_return"] - 30.0)
    returns = [m.values["charts/mean_return"] for m in got]
    assert returns == sorted(returns) and len(set(returns)) == 3  # consecutive messages, in order
    assert not bridge_thread.is_alive()
    assert "run 'fox'" in said[0] and bridge.url in said[0]
    assert bridge.stats.forwarded["metrics"] >= 3
    assert bridge.stats.dropped["undecodable"] >= 1  # the junk payloads: not sent to Foxglove
    assert "forwarded" in said[-1]


def _subscribe_and_receive(port: int, topic: str, n: int = 3, server_name: str = f"lanebus {RUN}") -> list:
    """Connect as Foxglove does, wait for ``topic``'s advertisement, subscribe, decode ``n`` messages."""
    # Foxglove (2.0+) offers both; the SDK's server speaks foxglove.sdk.v1, the ws-protocol's current name
    with ws_client.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                           open_timeout=10) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        info = json.loads(ws.recv(timeout=10))
        assert info["op"] == "serverInfo" and info["name"] == server_name
        channel = None
        while channel is None:  # advertised once the bridge has heard the key
            msg = json.loads(ws.recv(timeout=10))
            if msg["op"] == "advertise":
                channel = next((c for c in msg["channels"] if c["topic"] == topic), None)
        assert channel["schemaName"] == "lanebus.Metrics"
        Metrics = decoder(channel)
        subscribe = json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]})
        ws.send(subscribe)
        got, resubscribed = [], 0
        deadline = time.monotonic() + 15
        while len(got) < n and time.monotonic() < deadline:
            frame = ws.recv(timeout=10)
            if isinstance(frame, str) and "Unknown channel ID" in frame and resubscribed < 5:
                # foxglove-sdk 0.30 sends an advertisement before it records the channel for that client: a
                # subscription that comes back within that instant is refused (DESIGN.md, "Known gaps")
                resubscribed += 1
                time.sleep(0.1)
                ws.send(subscribe)
            if isinstance(frame, bytes):
                opcode, subscription, log_time = struct.unpack_from("<BIQ", frame)
                assert opcode == 0x01 and subscription == 7
                assert abs(log_time / 1e9 - time.time()) < 60
                got.append(Metrics.FromString(frame[13:]))
    return got


def test_lanebus_monitor_feeds_foxglove_from_its_own_session(sealed_run):
    """`lanebus monitor --foxglove PORT`: the dashboard's session also feeds the bridge."""
    import io

    from rich.console import Console

    from lanebus.deploy.observe.monitor import MonitorConfig
    from lanebus.deploy.observe.monitor_view import run_monitor
    from tests.helpers import free_port

    cfg, _ = sealed_run
    port, topic = free_port(), keys.metrics(RUN, "learner", 0)
    monitor = threading.Thread(target=run_monitor, args=(MonitorConfig(run=RUN, bus=cfg),),
                               kwargs={"once": 4.0, "console": Console(file=io.StringIO(), width=100),
                                       "foxglove": port}, daemon=True)
    monitor.start()
    publishing = threading.Event()
    publishing.set()
    with Bus(cfg, RUN, "learner", 0, credentials=RunCredentials.load(cfg.connect, "learner")) as role:
        pub = role.publisher(topic)

        def publish():
            i = 0
            while publishing.is_set():
                pub.put(wire.encode(wire.Metrics(role="learner", values={"charts/mean_return": 30.0 + i,
                                                                         "learner/env_steps": 100.0 * i})))
                i += 1
                time.sleep(0.05)

        publisher = threading.Thread(target=publish, daemon=True)
        publisher.start()
        try:
            deadline = time.monotonic() + 10
            while True:  # the monitor starts its server as it opens
                try:
                    got = _subscribe_and_receive(port, topic, server_name=f"lanebus {RUN}")
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)
        finally:
            publishing.clear()
            publisher.join(5)
    monitor.join(20)
    assert not monitor.is_alive()
    assert len(got) == 3 and all(m.role == "learner" for m in got)
