"""SIGINT stops a run however it was started: a shell without job control (a script's `lanebus train ... &`,
a CI step) starts background jobs with SIGINT ignored, and Python then installs no handler of its own. Such
a launcher used to train on after `kill -INT` (the monitor test's CI failure of 5c3d0ba: not ended 120 s
after its SIGINT)."""

import signal
import time

from tests.cartpole_run import start_run, wait_until_training


def _as_a_background_job() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_sigint_stops_a_run_started_with_sigint_ignored(tmp_path, endpoint, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    monkeypatch.delenv("LANEBUS_ROLE_CREDENTIALS", raising=False)
    run = start_run(tmp_path, endpoint, "bgjob", ("--steps", "2000000"), preexec_fn=_as_a_background_job)
    try:
        wait_until_training(tmp_path, "bgjob")
        start = time.monotonic()
        run.send_signal(signal.SIGINT)
        _, err = run.communicate(timeout=120)
        assert run.returncode == 130, err[-3000:]
        assert time.monotonic() - start < 30, err[-3000:]  # 2M CartPole steps would take many minutes
        assert "interrupted; every role was stopped and the archive finished" in err
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate(timeout=60)
