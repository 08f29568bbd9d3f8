"""Zenoh wiring: one :class:`Bus` per process owns its session and everything declared on it.

A run has one Zenoh router (``lanebus train`` embeds it; ``lanebus router``
runs it alone); every role is a client of that router, multicast scouting off.
Clients were chosen over peers because a client's session opens only after
the router has sent it every existing subscription, so no first message is
dropped (see DESIGN.md, "Topology").

    with Bus(BusConfig(connect="tcp/127.0.0.1:7450"), run="demo", role="actor", ident=0) as bus:
        pub = bus.publisher(keys.rollout("demo", 0))
        bus.subscribe(keys.weights("demo"), "Weights", on_weights)
        pub.put(wire.encode(msg))
"""

from __future__ import annotations

import json
import logging
import re
import threading
from collections import Counter
from typing import Callable

import zenoh

from lanebus.common.bus import keys
from lanebus.common.bus.access import access_control
from lanebus.common.bus.credentials import Credential, RunCredentials
from lanebus.common.bus.observers import OBSERVER_ZIDS, observer_qos
from lanebus.common.bus.wire import WireError, decode, encode
from lanebus.common.config import BusConfig

__all__ = ["Bus", "BusError", "DropCounter", "check_fits", "max_message_bytes", "within", "zenoh_config",
           "zenoh_said"]

log = logging.getLogger("lanebus.bus")
zenoh.init_log_from_env_or("error")


def zenoh_said(exc: BaseException) -> str:
    """A Zenoh error's message without its Rust source location ("... at zenoh/src/....rs:447."): no help here."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc)).strip()


def within(timeout: float, fn, *args, name: str = "bounded") -> bool:
    """Run ``fn(*args)`` in a daemon thread and wait for it at most ``timeout`` s; False if it had not returned
    (it is left running: a Zenoh call that waits on a stalled link, which the process's exit ends)."""
    worker = threading.Thread(target=fn, args=args, name=name, daemon=True)
    worker.start()
    worker.join(timeout)
    return not worker.is_alive()


class BusError(RuntimeError):
    """The bus could not be opened; the message says where it tried and what to change."""


class DropCounter:
    """Counts malformed messages by kind and logs the first of each kind once."""

    def __init__(self, role: str):
        self.role = role
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def drop(self, kind: str, key: str, detail: str) -> None:
        with self._lock:
            self.counts[kind] += 1
            first = self.counts[kind] == 1
        if first:
            log.warning("%s dropped a malformed message on %s (%s): %s; further ones are counted only",
                        self.role, key, kind, detail)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


# A role that stalls (SIGSTOP, a long GC, a swapped-out page) up to this long is not given up on:
# its lease holds, and a reliable BLOCK message waits for its queue instead of closing the link.
STALL_TOLERANCE_S = 60


# Zenoh's own bound on one (defragmented) message; lanebus lowers it to --bus.max-message-mb.
_MAX_MESSAGE_KEY = "transport/link/rx/max_message_size"
_ZENOH_MAX_MESSAGE = json.loads(zenoh.Config().get_json(_MAX_MESSAGE_KEY))


def max_message_bytes(bus: BusConfig) -> int:
    """The largest message, in bytes, a session of ``bus`` takes (``--bus.max-message-mb``)."""
    return int(bus.max_message_mb * 1e6)


def check_fits(bus: BusConfig, n_bytes: int, what: str) -> None:
    """BusError unless a message of ``n_bytes`` (with a 10% margin for what grows: a selection request's fields)
    fits ``--bus.max-message-mb``: a role whose messages no receiver would take says so before it starts."""
    if n_bytes * 1.1 > max_message_bytes(bus):
        raise BusError(f"{what} is {n_bytes / 1e6:.1f} MB, over --bus.max-message-mb {bus.max_message_mb:g} (with "
                       f"a 10% margin): no receiver would take it; give every process of the run "
                       f"--bus.max-message-mb {max(1.0, n_bytes * 1.2 / 1e6):.0f} or more")


def zenoh_config(bus: BusConfig, mode: str = "client", listen: str | None = None,
                 credentials: RunCredentials | Credential | None = None, shared_memory: bool = False,
                 zid: str | None = None) -> zenoh.Config:
    """The session's config. Without ``bus.config_file`` (which then decides everything about auth): a router
    given the run's ``credentials`` admits only their users, with their access control (common/bus/access.py); a client
    presents ``credentials`` (a Credential) or what it finds for ``bus.connect`` (common/bus/credentials.py).
    ``shared_memory`` is off by default: payloads over 3 KB then go inline over the TCP link instead of
    through Zenoh's shared-memory pool, whose buffers a local subscriber that has not read them yet loses
    when the publisher undeclares or exits (measured: a replay burst into the real recorder kept 40-99 of
    296 weights broadcasts with it on, all 296 with it off). Every role exits with ``os._exit``.
    The largest message it takes is ``--bus.max-message-mb`` (Zenoh drops a larger one where it is reassembled:
    the router, every client), unless ``bus.config_file`` sets its own."""
    conf = zenoh.Config.from_file(bus.config_file) if bus.config_file else zenoh.Config()
    if json.loads(conf.get_json(_MAX_MESSAGE_KEY)) == _ZENOH_MAX_MESSAGE:
        conf.insert_json5(_MAX_MESSAGE_KEY, str(max_message_bytes(bus)))
    if not bus.config_file and bus.auth:
        if mode == "router" and isinstance(credentials, RunCredentials):
            who = None  # the router presents nothing: its own messages (the launcher's control) pass no rule
            conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(credentials.users_file)))
            conf.insert_json5("access_control", json.dumps(access_control(credentials.usernames, credentials.run)))
        else:
            who = credentials if isinstance(credentials, Credential) else RunCredentials.find(bus.connect)
        if who is not None:
            conf.insert_json5("transport/auth/usrpwd/user", json.dumps(who.user))
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(who.password))
    conf.insert_json5("mode", json.dumps(mode))
    if mode == "router" and not bus.config_file:  # a config file has its own (deploy/zenoh/ ships the same rule)
        conf.insert_json5("qos/network", json.dumps(observer_qos()))
    if zid is not None:
        conf.insert_json5("id", json.dumps(zid))
    if not shared_memory:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", str(STALL_TOLERANCE_S * 1000))  # ms
    conf.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                      str(STALL_TOLERANCE_S * 1_000_000))  # us
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if mode != "router":
        conf.insert_json5("connect/endpoints", json.dumps([bus.connect]))
    return conf


def _open(bus: BusConfig, mode: str, listen: str | None, credentials, shared_memory: bool = False,
          observer: bool = False) -> zenoh.Session:
    """The session; an observer's takes the first of OBSERVER_ZIDS that no other session on the router holds
    (a router refuses a second session with a zid it knows, as it refuses one it cannot admit)."""
    zids = OBSERVER_ZIDS if observer else (None,)
    error: zenoh.ZError | None = None
    for zid in zids:
        try:
            return zenoh.open(zenoh_config(bus, mode, listen, credentials, shared_memory, zid))
        except zenoh.ZError as exc:
            error = exc
    where = f"listen on {listen}" if mode == "router" else f"reach the lanebus router at {bus.connect}"
    hint = ("is another run using it? pass --bus.listen tcp/127.0.0.1:<port>" if mode == "router"
            else f"is the router there, and does it take --bus.config-file {bus.config_file}? a wrong user or "
                 "password, or a missing or untrusted certificate, is refused the same way" if bus.config_file
            else "is `lanebus train` (or `lanebus router`) running there? a run's own router admits only "
                 "clients with its credentials, found for the user who started it; pass --bus.connect ENDPOINT")
    if observer:
        hint += f" (or {len(zids)} observers watch it already, the most one router takes)"
    raise BusError(f"could not {where}: {zenoh_said(error)}; {hint}") from None


class Bus:
    """A process's Zenoh session, its liveliness token, publishers and decoding subscribers."""

    def __init__(self, bus: BusConfig, run: str, role: str, ident: int = 0, mode: str = "client",
                 listen: str | None = None, token: bool = True,
                 credentials: RunCredentials | Credential | None = None, shared_memory: bool = False,
                 observer: bool = False):
        self.run, self.role, self.ident = run, role, ident
        self.drops = DropCounter(f"{role}/{ident}")
        self.max_message = max_message_bytes(bus)  # a larger payload is counted (too_big) and dropped undecoded
        # observer: a session that only watches, which routers never let hold up a run (common/bus/observers.py)
        self.session = _open(bus, mode, listen, credentials, shared_memory, observer)
        self._declared: list = []
        self._token = None
        self._closed = False
        if token:
            self.announce()

    def announce(self) -> None:
        """Declare this process's liveliness token (roles that must be wired first pass token=False)."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(keys.alive(self.run, self.role, self.ident))

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def publisher(self, key: str, drop_when_busy: bool = False):
        """A reliable publisher; it blocks rather than drop unless ``drop_when_busy``."""
        cc = zenoh.CongestionControl.DROP if drop_when_busy else zenoh.CongestionControl.BLOCK
        pub = self.session.declare_publisher(key, congestion_control=cc, reliability=zenoh.Reliability.RELIABLE)
        self._declared.append(pub)
        return pub

    def subscribe(self, key: str, type_name: str | None, callback: Callable) -> None:
        """Call ``callback(key, message)`` for each well-formed message on ``key``.

        ``type_name`` None: the type follows from each sample's key (see keys.message_type).
        Malformed messages are counted in ``self.drops`` and dropped; the callback's own
        exceptions are counted too, so a bad message can never kill the process.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            if not keys.is_concrete(k):  # a put on `lanebus/r/*` passes the router's deny rules (common/bus/access.py)
                self.drops.drop("wildcard_key", k, "published on a key expression with wildcards")
                return
            if self._too_big(k, sample.payload):
                return
            try:
                msg = decode(type_name or keys.message_type(k), sample.payload.to_bytes())
                callback(k, msg)
            except WireError as exc:
                self.drops.drop(exc.kind, k, str(exc))
            except ValueError as exc:
                self.drops.drop("bad_key_or_value", k, str(exc))
            except Exception as exc:  # a crash here would silently stop Zenoh's delivery thread
                log.exception("handler for %s failed", k)
                self.drops.drop("handler_error", k, repr(exc))

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def _too_big(self, key: str, payload) -> bool:
        """True (counted as too_big) for a payload over ``--bus.max-message-mb``, before anything decodes it."""
        if len(payload) <= self.max_message:
            return False
        self.drops.drop("too_big", key, f"a payload of {len(payload)} bytes; at most {self.max_message} "
                                        f"(--bus.max-message-mb)")
        return True

    def subscribe_raw(self, key: str, callback: Callable[[zenoh.Sample], None]) -> None:
        """``callback(sample)`` for each sample on ``key``, undecoded; a payload over the size bound is counted and
        dropped first."""

        def on_sample(sample: zenoh.Sample) -> None:
            if not self._too_big(str(sample.key_expr), sample.payload):
                callback(sample)

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def serve(self, key: str, reply: Callable[[], object | None]) -> None:
        """Answer queries on ``key`` with ``reply()``: a message, bytes sent as they are (the coordinator's
        JSON replies), or None for no answer yet."""

        def on_query(query: zenoh.Query) -> None:
            msg = reply()
            if msg is not None:
                query.reply(key, msg if isinstance(msg, bytes) else encode(msg))

        self._declared.append(self.session.declare_queryable(key, on_query))

    def _replies(self, key: str, timeout: float):
        """The payloads of the replies to a query on ``key``, in order; replies on a wildcard key are dropped."""
        for answer in self.session.get(key, timeout=timeout):
            sample = answer.ok
            if sample is None:
                continue
            if not keys.is_concrete(str(sample.key_expr)):
                self.drops.drop("wildcard_key", key, f"a reply on {sample.key_expr}")
                continue
            if self._too_big(key, sample.payload):
                continue
            yield sample.payload.to_bytes()

    def query(self, key: str, type_name: str, timeout: float = 1.0):
        """The first well-formed reply to a query on ``key``, or None."""
        for payload in self._replies(key, timeout):
            try:
                return decode(type_name, payload)
            except WireError as exc:
                self.drops.drop(exc.kind, key, str(exc))
        return None

    def query_bytes(self, key: str, timeout: float = 1.0) -> bytes | None:
        """The payload of the first reply to a query on ``key``, or None (no queryable, or none answered)."""
        return next(self._replies(key, timeout), None)

    def watch_alive(self, key: str, callback: Callable[[str, bool], None]) -> None:
        """``callback(token_key, alive)`` for tokens under ``key``, present ones included."""

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._declared.append(self.session.liveliness().declare_subscriber(key, on_sample, history=True))

    def when_gone(self, roles: set[str], callback: Callable[[str, int], None]) -> None:
        """``callback(role, ident)`` when a process of one of ``roles``, seen alive, leaves the bus.

        This is how roles notice a launcher (and its router) or a learner that died without
        a word: its liveliness token goes with it.
        """
        seen: set[tuple[str, int]] = set()
        lock = threading.Lock()

        def on_alive(key: str, alive: bool) -> None:
            who = keys.alive_role(key)
            if who[0] not in roles:
                return
            with lock:
                if alive:
                    seen.add(who)
                    return
                if who not in seen:
                    return
                seen.discard(who)
            callback(*who)

        self.watch_alive(keys.all_alive(self.run), on_alive)

    def close(self, timeout: float | None = None) -> bool:
        """Undeclare everything and close the session; a second call does nothing.

        ``timeout``: give up waiting after that many seconds and return False, the close left running in a
        daemon thread. A router's close can wait up to the lease (STALL_TOLERANCE_S) for each link of a
        client that went away without closing its session (roles end with ``os._exit``), so a process that
        must end on time (the launcher after Ctrl-C) bounds it and then ends with ``os._exit``."""
        if self._closed:
            return True
        self._closed = True
        if timeout is None:
            self._close()
            return True
        if not within(timeout, self._close, name="bus-close"):
            log.warning("%s: the Zenoh session did not close within %.0f s; leaving it to the process's exit",
                        self.drops.role, timeout)
            return False
        return True

    def _close(self) -> None:
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except (zenoh.ZError, RuntimeError):  # RuntimeError: another thread is inside this publisher's put
                pass
        self._declared.clear()
        try:
            if self._token is not None:
                self._token.undeclare()
                self._token = None
            self.session.close()
        except zenoh.ZError as exc:  # "close operation timed out" (Zenoh's own 10 s): the OS closes the sockets
            log.warning("%s: closing the Zenoh session: %s", self.drops.role, zenoh_said(exc))
