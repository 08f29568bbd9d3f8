"""What many tests share: the repository's root, free loopback ports, joining a run as one of its roles, the
credential files of a launcher that died, and crafted arrays that no receiver may take."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig

ROOT = Path(__file__).resolve().parents[1]  # the repository's root


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def join_run_as_role(bus_cfg: BusConfig, run: str, role: str, ident: int = 0, token: bool = True,
                     timeout: float = 60.0) -> Bus:
    """A Bus into a run that `train()` is starting, as the run's ``role`` identity (what that role gets; a role
    lanebus has no identity for, e.g. "intruder", gets the replay user's: an insider who may put experience and
    metrics, never the learner's keys or control): waits until the launcher has written them and its router is up."""
    from lanebus.common.bus.credentials import RUN_IDENTITIES, RunCredentials
    from lanebus.common.bus.session import BusError

    deadline = time.monotonic() + timeout
    while True:
        creds = RunCredentials.load(bus_cfg.connect, role if role in RUN_IDENTITIES else "replay")  # train() writes it first
        try:
            if creds is None:
                raise BusError(f"no run on {bus_cfg.connect} yet")
            return Bus(bus_cfg, run, role, ident, token=token, credentials=creds)
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def credentials_of_a_dead_launcher(endpoint: str, run: str = "local") -> None:
    """A real process writes a run's credential files for ``endpoint`` and dies without removing them, as a
    launcher killed with SIGKILL does (into ``$LANEBUS_CREDENTIALS_DIR``)."""
    code = f"import os; from lanebus.common.bus.credentials import RunCredentials; RunCredentials.create({endpoint!r}, {run!r}); os._exit(0)"
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=60)


def middle_lane_scene(env):
    """A road scene set up by hand: ``env``'s ego (lane switching, reset) moved to the middle lane and left alone
    on the road; returns ``place(lane, ahead, dv=0.0)``, which puts a car ``ahead`` m ahead of the ego (negative:
    behind) in lane 0, 1 or 2, as fast as the ego plus ``dv``."""
    road, ego = env.unwrapped.road, env.unwrapped.vehicle
    _from, _to, _ = ego.lane_index
    lanes = [road.network.get_lane((_from, _to, i)) for i in range(3)]
    s, _ = lanes[ego.lane_index[2]].local_coordinates(ego.position)
    ego.lane_index = ego.target_lane_index = (_from, _to, 1)
    ego.position = lanes[1].position(s, 0.0)
    road.vehicles = [ego]

    def place(lane: int, ahead: float, dv: float = 0.0) -> None:
        car = ego.create_from(ego)
        car.lane_index = car.target_lane_index = (_from, _to, lane)
        car.position, car.speed = lanes[lane].position(s + ahead, 0.0), ego.speed + dv
        road.vehicles.append(car)

    return place


def load_bench(script: str, monkeypatch):
    """``bench/<script>.py`` as a module (bench/ is no package), registered in sys.modules for the test's length
    (its dataclasses need it)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"bench_{script}", ROOT / "bench" / f"{script}.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)
    spec.loader.exec_module(module)
    return module


def crafted_arrays() -> dict[str, dict]:
    """Array messages (as keyword arguments of ``wire.Array``) that parse but must never decode, by what is wrong:
    each once made numpy raise a bare ValueError (or would make it allocate what it cannot)."""
    huge = 2**32 - 1  # the largest uint32 dimension
    return {
        "65_dims": dict(dtype="float32", shape=[1] * 65, data=b"\0" * 4),
        "too_big": dict(dtype="float32", shape=[0, huge, huge, huge], data=b""),
        "zero_last": dict(dtype="float32", shape=[huge, huge, 0], data=b""),
        "huge_dims": dict(dtype="float32", shape=[65536] * 4, data=b""),
        "short_data": dict(dtype="float32", shape=[3], data=b"12345"),
        "bad_dtype": dict(dtype="object", shape=[1], data=b"x"),
        "big_endian": dict(dtype=">f4", shape=[1], data=b"1234"),
    }


def wait_until(pred, timeout: float = 5.0) -> bool:
    """Polls ``pred`` every 20 ms until it is true or ``timeout`` s have passed; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()
