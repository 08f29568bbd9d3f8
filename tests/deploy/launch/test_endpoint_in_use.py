"""A second `lanebus train` on the endpoint of a run that is still going is refused before it binds anything,
naming that run, and the run already there keeps its credentials (its roles would otherwise be refused)."""

import subprocess
import sys
import time

from lanebus.common.bus.credentials import RunCredentials
from tests.helpers import ROOT


def test_a_second_train_on_a_live_runs_endpoint_names_that_run_and_leaves_it_alone(tmp_path, endpoint):
    # the first run's launcher, as far as the endpoint is concerned: its credential files, and it lives on
    code = (f"import sys, time; from lanebus.common.bus.credentials import RunCredentials; "
            f"RunCredentials.create({endpoint!r}, 'first'); print('up', flush=True); time.sleep(120)")
    first = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().strip() == "up"
        held = {i: RunCredentials.load(endpoint, i) for i in ("actor", "learner", "monitor")}
        start = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--run",
                              "second", "--out", str(tmp_path), "--bus.listen", endpoint, "--bus.connect", endpoint],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
        assert f"lanebus train: error: {endpoint} is in use by run 'first'" in res.stderr
        assert f"pid {first.pid}" in res.stderr and "another --bus.listen" in res.stderr
        assert time.monotonic() - start < 60 and not list(tmp_path.glob("second-*"))  # refused before a run folder
        assert {i: RunCredentials.load(endpoint, i) for i in held} == held
    finally:
        first.kill()
        first.wait()
