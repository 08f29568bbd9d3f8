"""`lanebus monitor` in a real terminal (tmux) against a live CartPole run, as a user runs it: started before
the run (no router yet), it finds the run with only --bus.connect, shows both actors' rows with their env
steps growing between two captures some seconds apart, every role alive, and, once the run is interrupted,
keeps the last state marked ended. Each capture is written to the test's folder (screen_*.txt)."""

import os
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest

from tests.cartpole_run import start_run
from tests.helpers import ROOT

pytestmark = [
              pytest.mark.skipif(shutil.which("tmux") is None,
                                 reason="tmux is not installed (apt-get install tmux): this test drives "
                                        "`lanebus monitor` in a real terminal through tmux")]


def _actor_rows(screen: str) -> dict[int, int]:
    """{actor id: env steps} from the actors table of a captured screen."""
    lines = screen.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("actor ") and "steps" in line and "/s" in line:
            rows = {}
            for row in lines[i + 2:]:  # past the header's rule
                found = re.match(r"^(\d+)\s+([\d,]+)\s", row)
                if not found:
                    break
                rows[int(found.group(1))] = int(found.group(2).replace(",", ""))
            return rows
    return {}


def test_the_dashboard_follows_a_live_run_in_a_terminal(tmp_path, endpoint, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    monkeypatch.delenv("LANEBUS_ROLE_CREDENTIALS", raising=False)
    tmux = ["tmux", "-S", str(tmp_path / "tmux.sock")]
    monitor = (f"cd {ROOT} && env LANEBUS_CREDENTIALS_DIR={tmp_path / 'creds'} {sys.executable} -m lanebus.deploy.cli "
               f"monitor --bus.connect {endpoint} 2>{tmp_path / 'monitor.err'}; sleep 600")
    screens: list[str] = []

    def capture(name: str) -> str:
        out = subprocess.run(tmux + ["capture-pane", "-p", "-t", "mon"], capture_output=True, text=True,
                             check=True).stdout
        (tmp_path / f"screen_{name}.txt").write_text(out)
        screens.append(out)
        return out

    run = None
    # the terminal's own size, not a LINES/COLUMNS of this process (pytest-xdist's workers set 24 x 80)
    env = {k: v for k, v in os.environ.items() if k not in ("LINES", "COLUMNS")}
    subprocess.run(tmux + ["new-session", "-d", "-s", "mon", "-x", "160", "-y", "60", monitor], check=True,
                   env={**env, "TERM": "xterm-256color"})
    try:
        deadline = time.monotonic() + 30
        while "lanebus monitor" not in capture("before") and time.monotonic() < deadline:
            time.sleep(0.5)
        before = screens[-1]
        assert "waiting for a run" in before and "no session" in before, before  # no router on the endpoint yet

        # a budget it does not reach before the SIGINT below: on a quiet machine CartPole's actors step 2000/s
        # each, and 20k steps ended between the two captures (CI: the learner was "stopping" by the second).
        # (2M steps once ran on 120 s after the SIGINT in CI: the launcher had started with SIGINT ignored, as a
        # background job does, and did not hear it; deploy/cli/signals.py ctrl_c_interrupts, tests/deploy/launch/test_sigint.py)
        run = start_run(tmp_path, endpoint, "tmuxmon", ("--steps", "2000000"))
        deadline = time.monotonic() + 300
        first: dict[int, int] = {}
        while time.monotonic() < deadline and run.poll() is None:
            first = _actor_rows(capture("first"))
            if set(first) == {0, 1} and min(first.values()) > 0:
                break
            time.sleep(1.0)
        screen1 = screens[-1]
        assert set(first) == {0, 1} and min(first.values()) > 0, screen1
        assert "run tmuxmon (newest on the bus)" in screen1

        time.sleep(6)
        panels = ("learner", "recorder", "rejected messages", "episode return against env steps")
        for _ in range(20):  # a capture can land in the middle of a redraw (rich rewrites the screen in place)
            screen2 = capture("second")
            if all(p in screen2 for p in panels) and set(_actor_rows(screen2)) == {0, 1}:
                break
            time.sleep(0.5)
        second = _actor_rows(screen2)
        assert set(second) == {0, 1}, screen2
        assert all(second[a] > first[a] for a in (0, 1)), (first, second)  # env steps grew on both actors
        for role in ("launcher/0", "recorder/0", "learner/0", "actor/0", "actor/1"):
            assert re.search(rf"^{re.escape(role)}\s+alive", screen2, re.M), (role, screen2)
        for panel in panels:
            assert panel in screen2, panel

        run.send_signal(signal.SIGINT)  # the run ends: every role's token goes, and the router with them
        run.communicate(timeout=120)
        deadline = time.monotonic() + 60
        while "● ended" not in capture("ended") and time.monotonic() < deadline:
            time.sleep(1.0)
        ended = screens[-1]
        assert "● ended" in ended, ended
        assert set(_actor_rows(ended)) == {0, 1}  # the last state stays on the screen
        assert "Traceback" not in (tmp_path / "monitor.err").read_text()
    finally:
        subprocess.run(tmux + ["kill-server"], capture_output=True, check=False)
        if run is not None and run.poll() is None:
            run.kill()
            run.communicate(timeout=60)
