"""Per-run bus credentials: who may join a local run's router, each role as its own user.

``lanebus train`` makes one user per identity per run (learner, actor, recorder, monitor, replay), each
with a random password, and its embedded router admits only Zenoh clients that present one of them
(Zenoh's usrpwd authentication), with the access control of common/bus/access.py on top: only the learner
may publish weights, credit, generation and status, only actors rollouts and fitness, the monitor
nothing; only the launcher, which is the router itself, publishes control.

- each role the launcher starts gets its own identity's file through ``$LANEBUS_ROLE_CREDENTIALS``;
- the **monitor** user: any tool the same user starts against the endpoint finds it with no flags;
- the **replay** user: ``lanebus replay`` onto a live run (any data key, never control).

Every file is readable only by the user who started the run, found by the router's endpoint, and
removed when the run ends. Anyone else cannot open a session at all. Each file names its launcher (host,
pid and the pid's start time): a file whose launcher is gone (killed with SIGKILL, so it could not remove
it) is never presented, since a later router on the same port is another run that would refuse it, and the
next ``lanebus train`` deletes it.

    run = RunCredentials.create("tcp/127.0.0.1:7450", run="local")   # the launcher
    found = RunCredentials.find("tcp/127.0.0.1:7450")                 # a role (its own user) or a tool (monitor)
"""

from __future__ import annotations

import json
import os
import re
import secrets
import socket
from dataclasses import dataclass
from pathlib import Path

from lanebus.common.bus.access import IDENTITIES

__all__ = ["RunCredentials", "Credential", "EndpointInUse", "credentials_dir", "remove_stale", "ROLE_CREDENTIALS_ENV", "RUN_IDENTITIES"]

ROLE_CREDENTIALS_ENV = "LANEBUS_ROLE_CREDENTIALS"  # a role's own identity file, set by the launcher for each role
# a local run's identities: its coordinator is the router itself and needs no user
RUN_IDENTITIES = tuple(i for i in IDENTITIES if i != "coordinator")


def credentials_dir() -> Path:
    """``$LANEBUS_CREDENTIALS_DIR``, else ``$XDG_RUNTIME_DIR/lanebus``, else ``~/.cache/lanebus/bus`` (mode 0700)."""
    base = os.environ.get("LANEBUS_CREDENTIALS_DIR")
    if base:
        return Path(base)
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    return Path(runtime) / "lanebus" if runtime else Path.home() / ".cache" / "lanebus" / "bus"


def _stem(endpoint: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", endpoint)


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


@dataclass(frozen=True)
class Credential:
    """One Zenoh usrpwd identity."""

    user: str
    password: str


def _start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (/proc/PID/stat field 22), None where there is no
    /proc; with the pid it tells the launcher from a later process that got its pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]  # the command name, in parentheses, may hold spaces


def _state(pid: int) -> str | None:
    """The process's state letter (/proc/PID/stat field 3: R, S, Z, ...), None where there is no /proc."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def _owner() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(), "start": _start_time(os.getpid())}


def _owner_alive(owner) -> bool:
    """Whether the launcher that wrote a file still runs. A file with no owner (written before owners were
    recorded) counts as gone; one from another host (a shared home) counts as alive: there is no telling."""
    if not isinstance(owner, dict) or not isinstance(owner.get("pid"), int):
        return False
    if owner.get("host") != socket.gethostname():
        return True
    pid = owner["pid"]
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # someone else's process now has the pid: its start time below tells
    if _state(pid) == "Z":  # killed, not yet reaped by its parent: it holds nothing any more
        return False
    start = _start_time(pid)
    return start is None or owner.get("start") in (None, start)


def _identity_file(endpoint: str, identity: str) -> Path:
    # not Path.with_suffix: the endpoint's dots ("127.0.0.1") would make it drop the port
    return credentials_dir() / f"{_stem(endpoint)}.{identity}.json"


def _read(path: Path, endpoint: str, identity: str | None = None) -> tuple[Credential, str] | None:
    """(credential, run) from an identity file of ``endpoint`` (and of ``identity``, if given) whose launcher
    still runs, else None."""
    try:
        data = json.loads(path.read_text())
        if data.get("endpoint") != endpoint or (identity is not None and data.get("identity") != identity):
            return None
        if not _owner_alive(data.get("owner")):
            return None
        return Credential(str(data["user"]), str(data["password"])), str(data.get("run", ""))
    except (OSError, ValueError, KeyError, AttributeError):
        return None


class EndpointInUse(RuntimeError):
    """Another live launcher's run holds the endpoint's credential files."""


def _live_holder(endpoint: str) -> dict | None:
    """The contents of an identity file of ``endpoint`` whose launcher still runs (its run, its owner), else None."""
    for path in sorted(credentials_dir().glob(f"{_stem(endpoint)}.*.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict) and data.get("endpoint") == endpoint and _owner_alive(data.get("owner")):
            return data
    return None


def remove_stale(folder: Path) -> list[Path]:
    """Deletes the files of runs whose launcher is gone (identity files and their router's users file);
    returns what it deleted. A file it cannot read or parse is left alone: it may be one being written."""
    gone = []
    for path in sorted(folder.glob("*.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict) and not _owner_alive(data.get("owner")):
            gone.append(path)
    for path in gone:
        path.unlink(missing_ok=True)
    stems = {p.name.rsplit(".", 2)[0] for p in gone}
    live = {p.name.rsplit(".", 2)[0] for p in folder.glob("*.json")}
    users = [folder / f"{stem}.users" for stem in sorted(stems - live) if (folder / f"{stem}.users").exists()]
    for path in users:
        path.unlink(missing_ok=True)
    return gone + users


@dataclass(frozen=True)
class RunCredentials:
    """A local run's users, one per identity of RUN_IDENTITIES, and their files."""

    endpoint: str
    run: str
    users: dict[str, Credential]

    def user(self, identity: str) -> Credential:
        return self.users[identity]

    def file(self, identity: str) -> Path:
        """The identity's file (endpoint, run, identity, user, password; mode 0600)."""
        return _identity_file(self.endpoint, identity)

    @property
    def monitor(self) -> Credential:
        return self.users["monitor"]

    @property
    def monitor_file(self) -> Path:
        return self.file("monitor")

    @property
    def users_file(self) -> Path:
        """The router's dictionary of admitted ``user:password`` lines."""
        return credentials_dir() / f"{_stem(self.endpoint)}.users"

    @property
    def usernames(self) -> dict[str, str]:
        """identity -> user name, what common/bus/access.py builds the router's access control from."""
        return {identity: c.user for identity, c in self.users.items()}

    @classmethod
    def create(cls, endpoint: str, run: str) -> "RunCredentials":
        """New users for a run on ``endpoint``, written to their files; EndpointInUse, touching nothing, if a
        launcher that still runs holds that endpoint's files (another run there: its roles would be refused)."""
        creds = cls(endpoint, run, {i: Credential(f"lanebus-{run}-{i}", secrets.token_urlsafe(24))
                                    for i in RUN_IDENTITIES})
        folder = credentials_dir()
        folder.mkdir(parents=True, exist_ok=True)
        os.chmod(folder, 0o700)
        remove_stale(folder)
        holder = _live_holder(endpoint)
        if holder is None and creds.users_file.exists():  # a users file with no live identity file: a leftover
            creds.users_file.unlink(missing_ok=True)
        if holder is None:
            try:  # the users file is the claim: created exclusively, so of two launchers starting at once one wins
                fd = os.open(creds.users_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            except FileExistsError:
                holder = _live_holder(endpoint) or {"run": "?", "owner": {}}
        if holder is not None:
            owner = holder.get("owner") or {}
            raise EndpointInUse(f"{endpoint} is in use by run {holder.get('run', '?')!r} (its launcher, pid "
                                f"{owner.get('pid', '?')} on {owner.get('host', '?')}, still runs): give this run "
                                f"another --bus.listen, or end that one first")
        with os.fdopen(fd, "w") as f:
            f.write("".join(f"{c.user}:{c.password}\n" for c in creds.users.values()))
        owner = _owner()
        for identity, who in creds.users.items():
            _write_private(creds.file(identity), json.dumps({"endpoint": endpoint, "run": run, "identity": identity,
                                                             "user": who.user, "password": who.password,
                                                             "owner": owner}))
        return creds

    @staticmethod
    def find(endpoint: str) -> Credential | None:
        """What this process presents to the router on ``endpoint``: its own identity's file if the launcher
        started it (``$LANEBUS_ROLE_CREDENTIALS``), else the run's monitor user if this user started the run,
        else None."""
        role = os.environ.get(ROLE_CREDENTIALS_ENV)
        for path in ([Path(role)] if role else []) + [_identity_file(endpoint, "monitor")]:
            found = _read(path, endpoint)
            if found is not None:
                return found[0]
        return None

    @staticmethod
    def find_monitor(endpoint: str) -> tuple[Credential, str] | None:
        """The read-only monitor user for the router on ``endpoint`` and its run, if this user started that run
        (``lanebus monitor`` presents it and nothing else, even in a role's environment); None if not."""
        return _read(_identity_file(endpoint, "monitor"), endpoint, "monitor")

    @staticmethod
    def find_replay(endpoint: str) -> tuple[Credential, str] | None:
        """The replay user for the router on ``endpoint`` and the run it belongs to, for a tool that publishes
        recorded data (``lanebus replay``): ``$LANEBUS_ROLE_CREDENTIALS`` if that file is this endpoint's replay
        user, else the replay file of the run this user started there; None if neither."""
        role = os.environ.get(ROLE_CREDENTIALS_ENV)
        for path in ([Path(role)] if role else []) + [_identity_file(endpoint, "replay")]:
            found = _read(path, endpoint, "replay")
            if found is not None:
                return found
        return None

    @staticmethod
    def load(endpoint: str, identity: str) -> Credential | None:
        """``identity``'s user of the run on ``endpoint`` (what the launcher hands that role), if this user
        started it."""
        found = _read(_identity_file(endpoint, identity), endpoint, identity)
        return found[0] if found else None

    def remove(self) -> None:
        for p in [self.file(i) for i in self.users] + [self.users_file]:
            try:
                p.unlink()
            except FileNotFoundError:
                pass
