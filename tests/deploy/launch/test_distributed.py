"""Two actor processes, a learner and a recorder on a real Zenoh router: nothing is lost.

Checks, from the archive and the learner's own counts: weights reach every actor,
every rollout sequence number reaches the learner with no gap, the archive holds
every rollout and weights message that was published, and malformed rollouts
from a misbehaving publisher are counted and dropped without harm.
"""

import threading
from collections import defaultdict
from pathlib import Path

import numpy as np

from lanebus.common.archive.mcap_file import read_messages, read_metadata
from lanebus.common.bus import keys, wire
from lanebus.common.config import BusConfig, DQNConfig, EnvConfig, EvalConfig, RunConfig
from lanebus.deploy.launch.launcher import train
from tests.helpers import join_run_as_role


def _inject_bad_rollouts(bus_cfg, done: threading.Event):
    """A misbehaving publisher joins the running job: garbage bytes, then a rollout that does not add up."""
    learner_up = threading.Event()
    bus = join_run_as_role(bus_cfg, "dist", "intruder", 0, token=False)  # the role user's rights
    with bus:
        bus.watch_alive(keys.all_alive("dist"), lambda k, alive: alive and k.endswith("learner/0") and learner_up.set())
        if learner_up.wait(60):
            bus.publisher(keys.rollout("dist", 7)).put(b"\x08\xff\xff garbage")
            bad = wire.Rollout(actor_id=8, observations=wire.from_numpy(np.zeros((5, 4), np.float32)),
                               actions=wire.from_numpy(np.zeros(1, np.int64)),
                               rewards=wire.from_numpy(np.zeros(1, np.float32)),
                               log_probs=wire.from_numpy(np.zeros(1, np.float32)))
            bus.publisher(keys.rollout("dist", 8)).put(wire.encode(bad))
        done.set()


def test_two_actors_learner_and_recorder_lose_nothing(tmp_path, endpoint):
    cfg = RunConfig(run="dist", steps=3000, actors=2, out=str(tmp_path), env=EnvConfig(id="CartPole-v1"),
                    dqn=DQNConfig(hidden=(32, 32), learning_starts=200, weights_every=25, unroll=8),
                    bus=BusConfig(connect=endpoint, listen=endpoint), eval=EvalConfig(episodes=2))
    injected = threading.Event()
    intruder = threading.Thread(target=_inject_bad_rollouts, args=(cfg.bus, injected), daemon=True)
    intruder.start()
    summary = train(cfg, quiet=True)
    intruder.join(10)
    assert injected.is_set()
    archive = Path(summary["archive"])
    learner = summary["learner"]

    seqs, versions_used = defaultdict(list), defaultdict(set)
    actor_final, weights_in_archive, controls, bad_archived = {}, 0, [], 0
    for m in read_messages(archive):
        if m.topic == keys.rejected_channel(keys.rollout("dist", 7)):
            assert m.type_name == "raw"  # archived as they came, on a schema-less channel of their own
            bad_archived += 1
        elif m.type_name == "Rollout":
            r = wire.decode("Rollout", m.data)
            assert m.topic == keys.rollout("dist", r.actor_id)
            seqs[r.actor_id].append(r.seq)
            versions_used[r.actor_id].add(r.policy_version)
        elif m.type_name == "Weights":
            weights_in_archive += 1
        elif m.type_name == "Metrics" and m.topic.startswith(keys.metrics("dist", "actor", 0)[:-1]):
            v = wire.decode("Metrics", m.data)
            if v.values.get("actor/final"):
                actor_final[v.id] = dict(v.values)
        elif m.type_name == "Control":
            c = wire.decode("Control", m.data)
            controls.append((c.wall_time, c.command, c.role))

    assert sorted(actor_final) == [0, 1], "each actor's last metrics message is archived"
    for a in (0, 1):
        published = int(actor_final[a]["actor/rollouts_published"])
        assert published > 0
        assert seqs[a] == list(range(published)), f"actor {a}: archive must hold seq 0..{published - 1}"
        assert learner[f"ingest/rollouts/{a}"] == published, f"actor {a}: learner missed rollouts"
        assert actor_final[a]["actor/weights_received"] >= 2  # the queryable's answer + broadcasts
        assert actor_final[a]["policy/version"] > 0 and max(versions_used[a]) > 0
    assert learner["ingest/seq_gaps"] == 0 and learner["ingest/out_of_order"] == 0
    # the bad messages were counted and dropped; the learner lived on
    assert learner["bus/dropped"] == 2 and bad_archived == 2
    assert learner["bus/dropped/undecodable"] == 1 and learner["bus/dropped/bad_rollout"] == 1
    assert weights_in_archive == learner["learner/weights_published"] >= 2
    assert learner["learner/env_steps"] >= cfg.steps and learner["learner/updates"] > 0
    # the learner's FINISHED, then the launcher's STOP for the actors, then for every role, by the publishers'
    # own stamps: Zenoh keeps each publisher's order, not the order across them, so the launcher's STOP can
    # reach the recorder before the FINISHED it answers (a CI run archived them so)
    assert [(cmd, role) for _, cmd, role in sorted(controls)] == [
        (wire.Control.FINISHED, ""), (wire.Control.STOP, "actor"), (wire.Control.STOP, "")]
    assert '"steps": 3000' in read_metadata(archive)["config"]["json"]
    assert Path(summary["checkpoint"]).is_file()
    # an env without a "stay" action gets random and one constant policy per action as references
    assert [r["policy"] for r in summary["eval"]] == ["dqn (greedy)", "random", "always-0", "always-1"]
