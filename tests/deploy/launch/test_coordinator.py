"""The coordinator's queryables through a real router: a role started by hand gets the run's config.json byte
for byte and a free actor id, a full run refuses with its reason, and no coordinator is a clear error."""

import json
import os
import subprocess
import sys
import threading
import time

import pytest

from lanebus.common.bus import keys
from lanebus.common.bus.session import Bus
from lanebus.deploy.launch.coordinator import ActorIds, Coordinator, JoinRefused, NoCoordinator, join_run
from tests.helpers import free_port

CONFIG = json.dumps({"run": "c1", "steps": 1234, "bus": {"connect": "tcp/10.9.9.9:7447"}}, indent=2).encode()


def test_a_role_gets_the_config_and_ids_until_none_is_left(router):
    with Bus(router, "c1", "launcher", 0) as bus:
        coordinator = Coordinator(bus, "c1", CONFIG)
        with Bus(router, "c1", "tool", 0, token=False) as tool:  # the reply is config.json as written
            assert tool.query_bytes(keys.run_config("c1"), timeout=5) == CONFIG
        data, ident = join_run(router, "c1", wait_s=10)
        assert data == json.loads(CONFIG) and ident is None
        coordinator.open_join(ActorIds(first=1, limit=3))
        assert [join_run(router, "c1", wait_s=10, actor=True)[1] for _ in range(2)] == [1, 2]
        with pytest.raises(JoinRefused, match=r"run 'c1' has no free actor id: ids 1..2 are all taken"):
            join_run(router, "c1", wait_s=10, actor=True)


def test_an_actor_asks_again_until_the_coordinator_hands_out_ids(router):
    """The coordinator serves its config at once and ids only once its learner is up: an actor waits for them."""
    with Bus(router, "c2", "launcher", 0) as bus:
        coordinator = Coordinator(bus, "c2", CONFIG)
        result = {}

        asking = threading.Thread(target=lambda: result.update(id=join_run(router, "c2", wait_s=20, actor=True)[1]))
        asking.start()
        time.sleep(3)
        assert asking.is_alive()  # still asking
        coordinator.open_join(ActorIds(first=0, limit=1))
        asking.join(20)
        assert result == {"id": 0}


def test_no_coordinator_is_a_clear_error_after_the_wait(router):
    start = time.monotonic()
    with pytest.raises(NoCoordinator, match=r"no coordinator for run nobody at tcp/127\.0\.0\.1:\d+ within 3 s: is "
                                            r"`lanebus train --run nobody` running"):
        join_run(router, "nobody", wait_s=3)
    assert 2.5 < time.monotonic() - start < 15


def test_lanebus_actor_without_a_coordinator_or_a_router_exits_with_one_line(router):
    for where in (router.connect, f"tcp/127.0.0.1:{free_port()}"):  # a router with no run; no router at all
        res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "actor", "--bus.connect", where, "--run", "nobody",
                              "--wait-s", "3"], capture_output=True, text=True, timeout=120)
        assert res.returncode == 1, res.stderr
        last = res.stderr.strip().splitlines()[-1]
        assert last.startswith(f"lanebus actor: error: no coordinator for run nobody at {where}"), res.stderr
        assert "Traceback" not in res.stderr


def test_an_actor_by_hand_against_trains_own_router_is_refused_not_silently_muted(tmp_path, endpoint):
    """From the run's host, a role started by hand against `train`'s embedded router has only the read-only
    monitor user (the router would drop everything it published): it says so and exits, holding no id."""
    env = {**os.environ, "LANEBUS_CREDENTIALS_DIR": str(tmp_path / "creds")}
    env.pop("LANEBUS_ROLE_CREDENTIALS", None)
    train = subprocess.Popen(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "200000", "--actors", "1",
         "--actor-ids", "2", "--dqn.hidden", "16", "--run", "own", "--out", str(tmp_path), "--bus.listen", endpoint,
         "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    try:
        res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "actor", "--bus.connect", endpoint, "--run", "own"],
                             capture_output=True, text=True, timeout=180, env=env)
        assert res.returncode == 1, res.stderr
        assert res.stderr.strip().splitlines()[-1] == (
            f"lanebus actor: error: the router at {endpoint} is the one `lanebus train` embeds for run own: it admits "
            "the roles train starts and, from here, read-only tools only; for roles such as `lanebus actor` started "
            "by hand run `lanebus router` and `lanebus train --bus.connect` (docs/multi-host.md)")
        assert train.poll() is None  # the run goes on
    finally:
        train.terminate()
        train.wait(60)
