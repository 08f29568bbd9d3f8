"""A short CartPole DQN run started as a user would, and the pids of its role processes (tests that stop or
kill one role)."""

import os
import subprocess
import sys
import time
from pathlib import Path

STEPS = 20000  # the run's env-step budget


def start_run(tmp_path, endpoint, run: str, extra: tuple[str, ...] = (), preexec_fn=None) -> subprocess.Popen:
    """`lanebus train` on CartPole, 20k steps, 2 actors, a small network, 2 evaluation episodes (``extra``:
    more flags; ``preexec_fn``: run in the child before it starts, e.g. to start it as a shell's background job)."""
    return subprocess.Popen(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", str(STEPS), "--actors", "2",
         "--dqn.hidden", "32", "32", "--eval.episodes", "2", "--eval.select-every", "0", "--run", run,
         "--out", str(tmp_path), "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn)


def role_pid(run_root, role: str, ident: int | None = None, timeout: float = 120.0) -> int | None:
    """The pid of the run's ``role`` process (``ident``: the actor's --id), waiting for it to start."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                cmd = open(f"/proc/{entry}/cmdline", "rb").read().split(b"\0")
            except OSError:
                continue
            if (b"lanebus.deploy.cli" in cmd and role.encode() in cmd and any(str(run_root).encode() in c for c in cmd)
                    and (ident is None or (b"--id" in cmd and cmd[cmd.index(b"--id") + 1] == str(ident).encode()))):
                return int(entry)
        time.sleep(0.2)
    return None


def wait_until_training(run_root, run: str, actors=(0, 1), timeout: float = 180.0) -> None:
    """Until the run's archive (its first piece, read while it is written) holds a rollout from each of
    ``actors``: training is under way then, however slowly the machine started the roles. AssertionError if
    it never does."""
    from lanebus.common.archive.mcap_file import read_messages
    from lanebus.common.bus import keys

    wanted = {keys.rollout(run, a) for a in actors}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for archive in Path(run_root).glob(f"{run}-*/archive.mcap"):
            seen = {m.topic for m in read_messages(archive, topics=wanted)}
            if seen == wanted:
                return
        time.sleep(0.5)
    raise AssertionError(f"no rollouts from actors {list(actors)} in run {run!r}'s archive within {timeout:.0f} s")
