"""Shared fixtures: free loopback ports and a real Zenoh router per test (multicast off)."""

from __future__ import annotations

import os

import pytest

from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
from tests.helpers import free_port


@pytest.fixture(autouse=True, scope="session")
def _own_credentials_and_cache_dirs(tmp_path_factory):
    """The suite's runs write and find their bus credentials in a folder of their own, never the user's
    (``$LANEBUS_CREDENTIALS_DIR``; subprocesses inherit it), and share one reference cache of their own
    (``$LANEBUS_CACHE_DIR``: the references' results on the same env and seeds are computed once per session);
    tests that need one of their own set it again."""
    before = {k: os.environ.get(k) for k in ("LANEBUS_CREDENTIALS_DIR", "LANEBUS_CACHE_DIR")}
    os.environ["LANEBUS_CREDENTIALS_DIR"] = str(tmp_path_factory.mktemp("credentials"))
    # one cache for every xdist worker of this session (its results are written whole, then renamed into place)
    shared = tmp_path_factory.getbasetemp()
    shared = shared.parent if shared.name.startswith("popen-gw") else shared
    (shared / "reference-cache").mkdir(exist_ok=True)
    os.environ["LANEBUS_CACHE_DIR"] = str(shared / "reference-cache")
    yield
    for key, value in before.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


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
# in which no test starts a training run. The guard below holds the quick tier to that: a quick test may start a
# `train`, `learner`, `actor`, `collect` or `learn` process only to see it refuse (exit 1 or 2 on its own: a bad
# option, no router, no coordinator); one that finishes, is stopped by a signal, or is still running when the test
# ends fails the test, naming the command. A test that starts a training run is listed here (a file, or one test's
# node id), and so is a test that spends most of a minute on simulation (whole-episode comparisons with stock
# highway-env, the expert's reference episodes).
SLOW = (  # longest first: tests go to the workers one at a time in this order (pyproject's addopts), so no long
    #       one is left for the end
    "tests/system/test_lane_switch_learning.py",
    "tests/test_docs.py::test_each_pages_commands_run_in_order",
    "tests/system/test_cartpole_learning.py",
    "tests/system/test_offline_learning.py::test_offline_cql_learns_cartpole_from_an_archive",
    "tests/deploy/launch/test_resume_run.py",
    "tests/system/test_policy_gradient_learning.py",
    "tests/system/test_fuzz_bus.py",
    "tests/system/test_actor_selection.py",
    "tests/deploy/launch/test_multi_host.py",
    "tests/bench/test_report.py::test_tiny_report_names_its_run_and_gives_every_row_a_figure_or_a_reason",
    "tests/system/test_search_learning.py",
    "tests/system/test_learning_bench.py::test_a_budget_stops_a_seed_and_the_same_command_resumes_it_then_reports",
    "tests/system/test_lane_switch_smoke.py::test_lane_switch_train_smoke_run",
    "tests/system/test_lane_switch_smoke.py::test_a_masked_ppo_run_archives_every_mask_and_acts_within_them",
    "tests/deploy/launch/test_stalls.py",
    "tests/deploy/launch/test_stalled_subscriber.py",
    "tests/deploy/launch/test_learner_restart.py",
    "tests/deploy/launch/test_actor_restart.py",
    "tests/deploy/launch/test_router.py",
    "tests/common/envs/test_fast_sim.py::test_the_kinematics_observation_is_the_stock_array",
    "tests/common/envs/test_fast_sim.py::test_whole_episodes_equal_stock_highway_env",
    "tests/deploy/launch/test_cores.py",
    "tests/deploy/observe/test_monitor_terminal.py",
    "tests/deploy/launch/test_remote_recorder.py",
    "tests/deploy/launch/test_recorder_restart.py",
    "tests/actors/test_collect.py",
    "tests/common/bus/test_shipped_zenoh_configs.py::test_a_whole_run_through_the_access_controlled_router_with_a_file_per_identity",
    "tests/deploy/launch/test_distributed.py",
    "tests/deploy/launch/test_launcher_killed.py",
    "tests/test_wheel_install.py",
    "tests/deploy/launch/test_coordinator.py::test_an_actor_by_hand_against_trains_own_router_is_refused_not_silently_muted",
    "tests/deploy/launch/test_sigint.py",
    "tests/learner/policy_gradient/test_staleness.py",
    "tests/actors/evaluation/test_reference_store.py::test_the_shipped_planner_replays_to_the_same_return",
    "tests/deploy/api/test_python_api.py::test_train_returns_the_runs_result_and_its_paths",
)

_TRAINING_VERBS = {"train", "learner", "actor", "collect", "learn"}
_TRAINING_SCRIPTS = ("bench/report.py", "bench/actor_efficiency.py", "bench/broadcast_latency.py",
                     "bench/sb3_side_by_side.py", "bench/lane_switch_figures.py",
                     "bench/learning.py")  # each starts `lanebus train`
_REFUSALS = (1, 2)  # the exit codes of a command that refused to start (argparse's 2, a role's one-line error's 1)


def _slow_rank(nodeid: str) -> int | None:
    """The test's place in SLOW, None if it is a quick one."""
    return next((i for i, s in enumerate(SLOW)
                 if nodeid == s or nodeid.startswith(s + "::") or nodeid.startswith(s + "[")), None)


def pytest_collection_modifyitems(config, items):
    ranks = {item.nodeid: _slow_rank(item.nodeid) for item in items}
    for item in items:
        if ranks[item.nodeid] is not None:
            item.add_marker(pytest.mark.slow)
    # the slow tests first, longest first, then the quick ones in file order (a stable sort keeps it)
    items.sort(key=lambda item: len(SLOW) if ranks[item.nodeid] is None else ranks[item.nodeid])


def _training_command(args) -> str | None:
    argv = [str(a) for a in (args if isinstance(args, (list, tuple)) else str(args).split())]
    for i, a in enumerate(argv):
        if a.endswith(_TRAINING_SCRIPTS) and "--help" not in argv:
            return " ".join(argv[i:i + 3])
        if a.endswith("lanebus.deploy.cli") or a.endswith("/lanebus") or a == "lanebus":
            verb = next((x for x in argv[i + 1:] if not x.startswith("-")), "")
            if verb in _TRAINING_VERBS:
                return " ".join(argv[i:i + 4])
    return None


@pytest.fixture(autouse=True)
def _quick_tier_starts_no_training_run(request, monkeypatch):
    """In the quick tier, every `train`/`learner`/`actor`/`collect`/`learn` process a test starts must refuse:
    exit 1 or 2 by itself. Anything else is a training run: list the test in SLOW above."""
    if request.node.get_closest_marker("slow"):
        yield
        return
    import subprocess as sp

    started = []  # (command, process)
    real = sp.Popen

    class Guarded(real):
        def __init__(self, args, *a, **kw):
            super().__init__(args, *a, **kw)
            command = _training_command(args)
            if command:
                started.append((command, self))

    monkeypatch.setattr(sp, "Popen", Guarded)  # train() in the test's own process starts its roles through it too
    yield
    for command, proc in started:
        assert proc.poll() in _REFUSALS, (
            f"{request.node.nodeid} ran a training process in the quick tier ({command}: exit code "
            f"{proc.returncode}): list it in SLOW in tests/conftest.py")
