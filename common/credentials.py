"""Per-run bus credentials and access control: who may join a local run's router, and what they may send.

``lanebus train`` makes two users per run, each with a random password, and its
embedded router admits only Zenoh clients that present one of them (Zenoh's
usrpwd authentication), with access control on top:

- the **role** user (the recorder, learner and actors the launcher starts; they get
  its file through ``$LANEBUS_ROLE_CREDENTIALS``) may publish data, but not on the
  run's ``control`` key: only the launcher, which is the router itself, can stop a run;
- the **monitor** user (any tool the same user starts against the endpoint finds
  it with no flags) may subscribe and query, and publish nothing.

Both files are readable only by the user who started the run, found by the
router's endpoint, and removed when the run ends. Anyone else cannot open a
session at all.

    run = RunCredentials.create("tcp/127.0.0.1:7450", run="local")   # the launcher
    found = RunCredentials.find("tcp/127.0.0.1:7450")                 # a role (role user) or a tool (monitor)
"""

from __future__ import annotations

import json
import os
import re
import secrets
from dataclasses import dataclass
from pathlib import Path

__all__ = ["RunCredentials", "Credential", "credentials_dir", "ROLE_CREDENTIALS_ENV", "access_control"]

ROLE_CREDENTIALS_ENV = "LANEBUS_ROLE_CREDENTIALS"  # the role user's file, set by the launcher for its roles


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


def access_control(run_prefix: str, role_user: str, monitor_user: str) -> dict:
    """Zenoh's ``access_control`` section: roles may not publish on ``<run>/control``; monitors publish nothing."""
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [
            {"id": "control-is-the-launchers", "messages": ["put", "delete"], "flows": ["ingress"],
             "permission": "deny", "key_exprs": [f"{run_prefix}/control"]},
            {"id": "read-only", "messages": ["put", "delete", "liveliness_token", "declare_queryable"],
             "flows": ["ingress"], "permission": "deny", "key_exprs": ["**"]},
        ],
        "subjects": [{"id": "roles", "usernames": [role_user]}, {"id": "monitors", "usernames": [monitor_user]}],
        "policies": [{"rules": ["control-is-the-launchers"], "subjects": ["roles"]},
                     {"rules": ["read-only"], "subjects": ["monitors"]}],
    }


@dataclass(frozen=True)
class RunCredentials:
    endpoint: str
    run: str
    role: Credential
    monitor: Credential

    @staticmethod
    def _paths(endpoint: str) -> tuple[Path, Path, Path]:
        # not Path.with_suffix: the endpoint's dots ("127.0.0.1") would make it drop the port
        folder, stem = credentials_dir(), _stem(endpoint)
        return folder / f"{stem}.monitor.json", folder / f"{stem}.role.json", folder / f"{stem}.users"

    @property
    def monitor_file(self) -> Path:
        return self._paths(self.endpoint)[0]

    @property
    def role_file(self) -> Path:
        return self._paths(self.endpoint)[1]

    @property
    def users_file(self) -> Path:
        """The router's dictionary of admitted ``user:password`` lines."""
        return self._paths(self.endpoint)[2]

    @classmethod
    def create(cls, endpoint: str, run: str) -> "RunCredentials":
        creds = cls(endpoint, run, Credential(f"lanebus-{run}-role", secrets.token_urlsafe(24)),
                    Credential(f"lanebus-{run}-monitor", secrets.token_urlsafe(24)))
        folder = credentials_dir()
        folder.mkdir(parents=True, exist_ok=True)
        os.chmod(folder, 0o700)
        for path, who in ((creds.monitor_file, creds.monitor), (creds.role_file, creds.role)):
            _write_private(path, json.dumps({"endpoint": endpoint, "run": run, "user": who.user,
                                             "password": who.password}))
        _write_private(creds.users_file, "".join(f"{c.user}:{c.password}\n" for c in (creds.role, creds.monitor)))
        return creds

    @staticmethod
    def find(endpoint: str) -> Credential | None:
        """What this process presents to the router on ``endpoint``: the role user if the launcher started it
        (``$LANEBUS_ROLE_CREDENTIALS``), else the run's monitor user if this user started the run, else None."""
        role = os.environ.get(ROLE_CREDENTIALS_ENV)
        for path in ([Path(role)] if role else []) + [RunCredentials._paths(endpoint)[0]]:
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if data.get("endpoint") == endpoint:
                return Credential(data["user"], data["password"])
        return None

    @staticmethod
    def find_monitor(endpoint: str) -> tuple[Credential, str] | None:
        """The read-only monitor user for the router on ``endpoint`` and its run, if this user started that run
        (``lanebus monitor`` presents it and nothing else, even in a role's environment); None if not."""
        try:
            data = json.loads(RunCredentials._paths(endpoint)[0].read_text())
            if data.get("endpoint") != endpoint:
                return None
            return Credential(str(data["user"]), str(data["password"])), str(data.get("run", ""))
        except (OSError, ValueError, KeyError, AttributeError):
            return None

    @staticmethod
    def find_role(endpoint: str) -> tuple[Credential, str] | None:
        """The role user for the router on ``endpoint`` and the run it belongs to, for a tool that publishes
        (``lanebus replay``): ``$LANEBUS_ROLE_CREDENTIALS`` if that file is this endpoint's, else the role file
        of the run this user started there; None if neither."""
        role = os.environ.get(ROLE_CREDENTIALS_ENV)
        for path in ([Path(role)] if role else []) + [RunCredentials._paths(endpoint)[1]]:
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if data.get("endpoint") == endpoint:
                return Credential(data["user"], data["password"]), str(data.get("run", ""))
        return None

    @staticmethod
    def load_role(endpoint: str) -> Credential | None:
        """The role user of the run on ``endpoint`` (what the launcher hands its roles), if this user started it."""
        try:
            data = json.loads(RunCredentials._paths(endpoint)[1].read_text())
        except (OSError, ValueError):
            return None
        return Credential(data["user"], data["password"])

    def remove(self) -> None:
        for p in (self.monitor_file, self.role_file, self.users_file):
            try:
                p.unlink()
            except FileNotFoundError:
                pass
