"""``lanebus foxglove``: a live run's channels in Foxglove, over Foxglove's WebSocket protocol.

A Foxglove WebSocket server (the ``foxglove-sdk`` package, ``pip install -e '.[foxglove]'``) on
``ws://127.0.0.1:8765`` advertises one channel per lanebus key it has heard (``lanebus/<run>/metrics/learner/0``,
...: the channel names of the run's archive), each with the protobuf schema of its key's type registered
exactly as the archive registers it (a FileDescriptorSet from ``mcap_protobuf``), and forwards every message's
bytes unchanged. So what one types into Foxglove's panels is the same live and on an archive (docs/watching.md,
"Foxglove, live"). Payloads that do not decode as their key's type are counted, not forwarded (Foxglove could not
decode them). A channel is advertised when its first message arrives; only messages on channels a client
subscribed to are sent.

The bus side subscribes and nothing else: a session without a liveliness token, publisher or queryable,
presenting the run's read-only monitor user (never the role user, even in a role's environment), so it can
put nothing into the run. :class:`FoxgloveBridge` is the server alone, fed ``on_sample(key, payload)``, so
``lanebus monitor`` can hang it on its own feed; :func:`run_bridge` opens its own session
(``lanebus foxglove``).

    bridge = FoxgloveBridge(port=8765).start()
    bus.subscribe_raw(keys.everything("local"), bridge.on_zenoh_sample)     # or feed.listeners.append(bridge.on_sample)
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import Credential, RunCredentials
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
from lanebus.common.config.options import check_ranges, from_dict, option, overrides_from_args
from lanebus.deploy.observe.monitor import check_run_flag

__all__ = ["SDK_MISSING", "BridgeStats", "FoxgloveBridge", "FoxgloveConfig", "foxglove_config", "monitor_credential",
           "run_bridge", "schema_of"]

log = logging.getLogger("lanebus.foxglove")

SDK_MISSING = ("the Foxglove bridge needs the foxglove-sdk package: pip install -e '.[foxglove]' "
               "(or pip install 'foxglove-sdk>=0.30,<1')")


@dataclass(frozen=True)
class FoxgloveConfig:
    port: int = option(8765, "TCP port of the Foxglove WebSocket server (0: any free port, printed at start); "
                             "Foxglove connects to ws://HOST:PORT", at_least=0, at_most=65535)
    host: str = option("127.0.0.1", "address the WebSocket server listens on; the server has no authentication, "
                                    "so anything that reaches it sees the run: 0.0.0.0 only on a trusted network")
    run: str = option("", "forward only this run's keys (lanebus/<run>/**); empty: the run whose monitor "
                          "credentials are found for --bus.connect, else every run on the router")
    bus: BusConfig = option(BusConfig(), "Zenoh wiring")

    def __post_init__(self):
        check_ranges(self)
        check_run_flag(self.run)


def foxglove_config(args) -> FoxgloveConfig:
    """The bridge's flags of the command line (ConfigError names a bad one)."""
    return from_dict(FoxgloveConfig, overrides_from_args(args))


def _sdk():
    try:
        import foxglove
    except ImportError:
        raise RuntimeError(SDK_MISSING) from None
    return foxglove


def schema_of(type_name: str):
    """The Foxglove Schema of a lanebus message type: its FileDescriptorSet, as the archive registers it."""
    from mcap_protobuf.schema import build_file_descriptor_set

    cls = wire.MESSAGE_TYPES[type_name]
    return _sdk().Schema(name=cls.DESCRIPTOR.full_name, encoding="protobuf",
                         data=build_file_descriptor_set(cls).SerializeToString())


@dataclass
class BridgeStats:
    forwarded: Counter[str] = field(default_factory=Counter)  # per family
    unsubscribed: int = 0  # heard on a channel no client subscribed to: not sent
    dropped: Counter[str] = field(default_factory=Counter)  # per reason

    def format(self) -> str:
        sent = ", ".join(f"{family} {n}" for family, n in sorted(self.forwarded.items())) or "none"
        line = f"forwarded {sum(self.forwarded.values())} messages ({sent}); {self.unsubscribed} with no client subscribed"
        if self.dropped:
            line += "; not forwarded: " + ", ".join(f"{n} {why}" for why, n in sorted(self.dropped.items()))
        return line


class FoxgloveBridge:
    """A Foxglove WebSocket server in its own SDK context, with one protobuf channel per lanebus key."""

    def __init__(self, port: int = 8765, host: str = "127.0.0.1", name: str = "lanebus"):
        self.requested_port, self.host, self.name = port, host, name
        self.stats = BridgeStats()
        self._channels: dict[str, object] = {}
        self._schemas: dict[str, object] = {}
        self._lock = threading.Lock()
        self._server = None
        self._context = None
        self._port = port

    def start(self) -> FoxgloveBridge:
        foxglove = _sdk()
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=self.name, host=self.host, port=self.requested_port,
                                                 context=self._context)
        except Exception as exc:  # noqa: BLE001 -- the SDK raises its own error types for a taken port
            raise OSError(f"could not start the Foxglove WebSocket server on {self.host}:{self.requested_port}: "
                          f"{exc}; pass --port PORT (0: any free one)") from None
        self._port = self._server.port
        return self

    @property
    def port(self) -> int:
        """The port the server listens on (the one it was given, or the free one it found for 0)."""
        return self._port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, key: str, type_name: str):
        with self._lock:
            channel = self._channels.get(key)
            if channel is None:
                schema = self._schemas.get(type_name)
                if schema is None:
                    schema = self._schemas[type_name] = schema_of(type_name)
                channel = self._channels[key] = _sdk().Channel(key, schema=schema, message_encoding="protobuf",
                                                               context=self._context)
            return channel

    def on_sample(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None:
        """Forward one message heard on ``key`` (its bytes unchanged) to the clients subscribed to it."""
        try:
            type_name = keys.message_type(key)
            family = keys.family(key)
        except ValueError:
            self._count("dropped", "not a lanebus data key")
            return
        channel = self._channel(key, type_name)
        if not channel.has_sinks():  # nobody is looking: advertised, nothing decoded or sent
            self._count("unsubscribed")
            return
        try:
            wire.decode(type_name, payload)
        except wire.WireError as exc:
            self._count("dropped", exc.kind)
            return
        channel.log(bytes(payload), log_time=log_time_ns or time.time_ns())
        self._count("forwarded", family)

    def _count(self, what: str, why: str = "") -> None:
        with self._lock:
            if what == "unsubscribed":
                self.stats.unsubscribed += 1
            else:
                getattr(self.stats, what)[why] += 1

    def on_zenoh_sample(self, sample) -> None:
        """:meth:`on_sample` for a Zenoh subscriber: an error is logged, never raised into Zenoh's thread."""
        try:
            self.on_sample(str(sample.key_expr), sample.payload.to_bytes())
        except Exception:  # noqa: BLE001 -- an exception here would stop Zenoh's delivery thread
            log.exception("foxglove bridge: forwarding %s failed", sample.key_expr)

    def close(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None
        with self._lock:
            for channel in self._channels.values():
                channel.close()
            self._channels.clear()


def monitor_credential(bus: BusConfig) -> tuple[BusConfig, Credential | None, str]:
    """The read-only monitor user for ``bus.connect`` and its run, if this user started the run there;
    otherwise no credentials at all (never a role's). ``--bus.config-file`` or ``--bus.auth false``: none."""
    if bus.config_file or not bus.auth:
        return bus, None, ""
    found = RunCredentials.find_monitor(bus.connect)
    if found is not None:
        return bus, found[0], found[1]
    return replace(bus, auth=False), None, ""  # auth=False: zenoh_config adds nobody's credentials


def run_bridge(cfg: FoxgloveConfig, out: Callable[[str], None] = print, stop: threading.Event | None = None,
               started: Callable[[FoxgloveBridge], None] | None = None) -> BridgeStats:
    """Serve ``cfg.run``'s messages (or every run's) to Foxglove until Ctrl-C or ``stop`` is set."""
    bus_cfg, credential, credential_run = monitor_credential(cfg.bus)
    run = cfg.run or credential_run
    bridge = FoxgloveBridge(cfg.port, cfg.host, name=f"lanebus {run or 'every run'}").start()
    try:
        # token=False and nothing declared but a subscriber: the bridge puts nothing into the run
        with Bus(bus_cfg, run or "foxglove", "foxglove", token=False, credentials=credential, observer=True) as bus:
            bus.subscribe_raw(keys.everything(run) if run else keys.every_run(), bridge.on_zenoh_sample)
            out(f"lanebus foxglove: {'run ' + repr(run) if run else 'every run'} on {cfg.bus.connect} -> "
                f"{bridge.url} (in Foxglove: Open connection, Foxglove WebSocket, {bridge.url}); Ctrl-C stops")
            if started is not None:
                started(bridge)
            try:
                while not (stop.wait(0.5) if stop is not None else time.sleep(0.5)):
                    pass
            except KeyboardInterrupt:
                pass
    finally:
        bridge.close()
    out(f"lanebus foxglove: {bridge.stats.format()}")
    return bridge.stats
