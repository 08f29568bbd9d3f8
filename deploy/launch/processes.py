"""The run's role processes on this host: starting one (``RoleStarter``: its command line, credentials, Zenoh
config file and cores), the process and its log (``_Role``), and ending them all (``_end_all``).

Each role runs as ``python -m lanebus.deploy.cli <verb> --config <run folder>/config.json ...``, its output
appended to its log in the run folder, and gets SIGTERM when the launcher dies, however it dies (Linux).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus.credentials import ROLE_CREDENTIALS_ENV, RunCredentials
from lanebus.common.config import RunConfig
from lanebus.deploy.launch.placement import CorePlan
from lanebus.deploy.launch.zenoh_configs import role_config_file

__all__ = ["RunFailed", "RoleStarter"]


class RunFailed(RuntimeError):
    """A role process died or never came up; the message holds the tail of its log."""


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the launcher dies, however it dies (Linux).

    A killed launcher takes the run's router with it, and Zenoh clients do not hear that
    their peers' liveliness tokens are gone; without this the roles would run on as orphans.
    SIGTERM lets each role finish cleanly (the recorder finishes its archive).
    """
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class _Role:
    def __init__(self, name: str, argv: list[str], log_path: Path, env: dict | None = None):
        self.name, self.log_path = name, log_path
        self._log = open(log_path, "ab")  # a restarted role appends to its log
        self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                     preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    def failed(self) -> bool:
        return self.proc.poll() not in (None, 0)

    def tail(self, lines: int = 25) -> str:
        self._log.flush()
        text = self.log_path.read_text(errors="replace").splitlines()[-lines:]
        return f"--- last lines of {self.log_path} ---\n" + "\n".join(text)

    def wait(self, timeout: float) -> bool:
        try:
            self.proc.wait(timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def end(self, timeout: float = 10.0) -> None:
        """Ask the process (ours, by pid) to end; kill it if it does not."""
        if self.proc.poll() is None:
            self.proc.terminate()
            if not self.wait(timeout):
                self.proc.kill()
                self.proc.wait()
        self._log.close()


class RoleStarter:
    """``start(name, verb, extra)``: one role process of the run, kept in ``roles``; every start of a role,
    restarts included, the same way."""

    def __init__(self, cfg: RunConfig, folder: RunFolder, creds: RunCredentials | None, cores: CorePlan | None,
                 roles: list[_Role]):
        self.cfg, self.folder, self.creds, self.cores, self.roles = cfg, folder, creds, cores, roles
        self.role_cmd = [sys.executable, "-m", "lanebus.deploy.cli"]

    def __call__(self, name: str, role: str, extra: list[str]) -> _Role:
        cfg, cores = self.cfg, self.cores
        # each role presents its own identity, so the router lets it say only its part (common/bus/access.py)
        identity = {"record": "recorder"}.get(role, role)
        env = {**os.environ, ROLE_CREDENTIALS_ENV: str(self.creds.file(identity))} if self.creds is not None else None
        own = role_config_file(cfg.bus.config_file, identity) if cfg.bus.config_file else ""
        if own != cfg.bus.config_file:  # its own identity's client file, beside the coordinator's
            if not Path(own).is_file():
                raise RunFailed(f"--bus.config-file {cfg.bus.config_file}: the {identity} this run starts presents "
                                f"its own identity's file, {own}, which is not there (docs/multi-host.md)")
            extra = ["--bus.config-file", own, *extra]
        if cores is not None:  # every start of a role, restarts included, on the same cores
            on = cores.learner if role == "learner" else cores.recorder if role == "record" else \
                cores.actors[int(extra[extra.index("--id") + 1])]
            extra = extra + ["--cores", ",".join(map(str, on))]
        r = _Role(name, self.role_cmd + [role, "--config", str(self.folder.config)] + extra, self.folder.log(name), env)
        self.roles.append(r)
        return r


def _end_all(roles: list[_Role], grace: float = 10.0) -> None:
    """End every role process still running, all at once: SIGTERM to each, then SIGKILL to those still there
    ``grace`` s later (one after another, a stuck role would hold up the next for its own grace)."""
    running = [r for r in roles if r.proc.poll() is None]
    for r in running:
        r.proc.terminate()
    deadline = time.monotonic() + grace
    for r in running:
        r.wait(max(deadline - time.monotonic(), 0.0))
    for r in roles:
        r.end(timeout=0.0)  # kills what is left, closes every log
