"""An actor stuck on an old policy version, in a real PPO run: its data is dropped, never used as fresh."""

import threading
import time

import numpy as np

from lanebus.common.archive.mcap_file import read_messages
from lanebus.common.bus import keys, wire
from lanebus.common.config import BusConfig, EnvConfig, EvalConfig, OnPolicyConfig, PPOConfig, RunConfig
from lanebus.deploy.launch.launcher import train
from tests.helpers import join_run_as_role

STUCK = 7  # the stuck actor's id (the run's real actor is 0)


def _stuck_actor(bus_cfg, pieces: int, sent: list, done: threading.Event):
    """Joins the run as actor 7 and keeps sending well-formed episodes made by policy version 0."""
    deadline = time.monotonic() + 60
    bus = join_run_as_role(bus_cfg, "stale", "actor", STUCK)
    version = {"v": 0}
    with bus:
        bus.subscribe(keys.metrics("stale", "learner", 0), "Metrics",
                      lambda _k, m: version.__setitem__("v", int(m.values.get("policy/version", 0))))
        pub = bus.publisher(keys.rollout("stale", STUCK))
        while version["v"] < 2 and time.monotonic() < deadline:  # wait until version 0 is old
            time.sleep(0.05)
        for seq in range(pieces):
            t = 10
            msg = wire.Rollout(actor_id=STUCK, episode_id=seq, seq=seq, policy_version=0,
                               observations=wire.from_numpy(np.zeros((t + 1, 4), np.float32)),
                               actions=wire.from_numpy(np.zeros(t, np.int64)),
                               rewards=wire.from_numpy(np.ones(t, np.float32)),
                               log_probs=wire.from_numpy(np.full(t, np.log(0.5), np.float32)), terminated=True)
            pub.put(wire.encode(msg))
            sent.append(t)
    done.set()


def test_a_stuck_actors_data_is_dropped_and_counted(tmp_path, endpoint):
    cfg = RunConfig(run="stale", algo="ppo", steps=6000, actors=1, actor_ids=STUCK + 1, out=str(tmp_path), env=EnvConfig(id="CartPole-v1"),
                    ppo=PPOConfig(hidden=(16,), steps_per_update=256, epochs=2, minibatch_size=64),
                    onpolicy=OnPolicyConfig(max_lag=1, stale="drop"),
                    bus=BusConfig(connect=endpoint, listen=endpoint), eval=EvalConfig(episodes=1))
    sent, done = [], threading.Event()
    stuck = threading.Thread(target=_stuck_actor, args=(cfg.bus, 20, sent, done), daemon=True)
    stuck.start()
    summary = train(cfg, quiet=True)
    stuck.join(10)
    assert done.is_set() and sum(sent) == 200
    learner = summary["learner"]
    assert learner[f"ingest/rollouts/{STUCK}"] == 20  # they all arrived ...
    assert learner["onpolicy/dropped_steps"] >= 200  # ... and none was used: every step is counted as dropped
    assert learner["onpolicy/dropped_fraction"] > 0 and learner["policy/lag_max"] >= 2
    archived = [m for m in read_messages(summary["archive"]) if m.topic == keys.rollout("stale", STUCK)]
    assert len(archived) == 20  # and the record of them is complete
