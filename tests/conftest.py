"""Shared fixtures: free loopback ports and a real Zenoh router per test (multicast off)."""

from __future__ import annotations

import os

import pytest

from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
from tests.helpers import free_port


@pytest.fixture(autouse=True, scope="session")
def _own_credentials_dir(tmp_path_factory):
    """The suite's runs write and find their bus credentials in a folder of their own, never the user's
    (``$LANEBUS_CREDENTIALS_DIR``; subprocesses inherit it); tests that need one of their own set it again."""
    before = os.environ.get("LANEBUS_CREDENTIALS_DIR")
    os.environ["LANEBUS_CREDENTIALS_DIR"] = str(tmp_path_factory.mktemp("credentials"))
    yield
    if before is None:
        os.environ.pop("LANEBUS_CREDENTIALS_DIR", None)
    else:
        os.environ["LANEBUS_CREDENTIALS_DIR"] = before


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(endpoint):
    """A router on its own free port; yields the BusConfig that clients use to reach it."""
    bus_cfg = BusConfig(connect=endpoint, listen=endpoint)
    with Bus(bus_cfg, run="test", role="router", ident=0, mode="router", listen=endpoint, token=False):
        yield bus_cfg


# ---- Tiers, assigned here and nowhere else -------------------------------------------------------------------
# `python -m pytest` (what CI runs) runs every test; `python -m pytest -m "not slow"` is the edit loop's quick tier,
# in which no test starts a training run: the guard below fails a quick test that starts `lanebus train`, a learner,
# an actor, `collect` or `learn` process, so a test that does must be listed here.
SLOW = (
    "tests/test_wheel_install.py",
    "tests/actors/test_collect.py",
    "tests/deploy/observe/test_monitor_terminal.py",
    "tests/deploy/launch/test_multi_host.py",
    "tests/deploy/launch/test_actor_restart.py",
    "tests/deploy/launch/test_recorder_restart.py",
    "tests/deploy/launch/test_resume_run.py",
    "tests/deploy/launch/test_stalls.py",
    "tests/deploy/launch/test_learner_restart.py",
    "tests/system/test_lane_switch_learning.py",
    "tests/system/test_policy_gradient_learning.py",
    "tests/system/test_fuzz_bus.py",
    "tests/system/test_offline_learning.py",
    "tests/system/test_search_learning.py",
    "tests/system/test_cartpole_learning.py",
)

_TRAINING_VERBS = {"train", "learner", "actor", "collect", "learn"}


def _tier_slow(nodeid: str) -> bool:
    return any(nodeid == s or nodeid.startswith(s + "::") or nodeid.startswith(s + "[") for s in SLOW)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _tier_slow(item.nodeid):
            item.add_marker(pytest.mark.slow)


def _starts_a_training_run(args) -> str | None:
    argv = [str(a) for a in (args if isinstance(args, (list, tuple)) else str(args).split())]
    for i, a in enumerate(argv):
        if a.endswith("lanebus.deploy.cli") or a.endswith("/lanebus"):
            verb = next((x for x in argv[i + 1:] if not x.startswith("-")), "")
            if verb in _TRAINING_VERBS:
                return " ".join(argv[i:i + 4])
    return None


@pytest.fixture(autouse=True)
def _quick_tier_starts_no_training_run(request, monkeypatch):
    """A quick-tier test that starts a training run fails, naming the command: tier it slow in SLOW above."""
    if request.node.get_closest_marker("slow"):
        yield
        return
    import subprocess as sp

    real = sp.Popen

    class Guarded(real):
        def __init__(self, args, *a, **kw):
            started = _starts_a_training_run(args)
            if started:
                raise AssertionError(f"{request.node.nodeid} starts a training run ({started}) in the quick tier: "
                                     "list it in SLOW in tests/conftest.py")
            super().__init__(args, *a, **kw)

    monkeypatch.setattr(sp, "Popen", Guarded)  # train() in the test's own process starts its roles through it too
    yield
