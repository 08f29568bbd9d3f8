"""Per-run bus credentials: who may join a local run's router.

``lanebus train`` makes a user name and a random password for each run and its
embedded router admits only Zenoh clients that present them (Zenoh's own
usrpwd authentication). They are kept in a file only the user who started the
run can read, found by the router's endpoint, so every role it starts, and any
monitor or tool that user starts against the same endpoint, joins with no
flags; anyone else cannot open a session at all. The file goes when the run ends.

    creds = RunCredentials.create("tcp/127.0.0.1:7450", run="local")   # the launcher
    found = RunCredentials.find("tcp/127.0.0.1:7450")                   # any role or tool
"""

from __future__ import annotations

import json
import os
import re
import secrets
from dataclasses import dataclass
from pathlib import Path

__all__ = ["RunCredentials", "credentials_dir"]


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
class RunCredentials:
    endpoint: str
    run: str
    user: str
    password: str

    @property
    def path(self) -> Path:
        return credentials_dir() / f"{_stem(self.endpoint)}.json"

    @property
    def users_file(self) -> Path:
        """The router's dictionary of admitted ``user:password`` lines."""
        return credentials_dir() / f"{_stem(self.endpoint)}.users"

    @classmethod
    def create(cls, endpoint: str, run: str) -> "RunCredentials":
        creds = cls(endpoint, run, f"lanebus-{run}", secrets.token_urlsafe(24))
        folder = credentials_dir()
        folder.mkdir(parents=True, exist_ok=True)
        os.chmod(folder, 0o700)
        _write_private(creds.path, json.dumps({"endpoint": endpoint, "run": run, "user": creds.user,
                                               "password": creds.password}))
        _write_private(creds.users_file, f"{creds.user}:{creds.password}\n")
        return creds

    @classmethod
    def find(cls, endpoint: str) -> "RunCredentials | None":
        """The credentials of the run whose router listens on ``endpoint``, if this user started it."""
        path = credentials_dir() / f"{_stem(endpoint)}.json"
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        return cls(data["endpoint"], data["run"], data["user"], data["password"])

    def remove(self) -> None:
        for p in (self.path, self.users_file):
            try:
                p.unlink()
            except FileNotFoundError:
                pass
