"""Issue 8's attack, as a test: a client that knows the schema and holds the run's replay credentials (an
insider, who may put experience and metrics: without credentials it could not even connect, see
tests/common/bus/test_access.py) throws, during a CartPole DQN run, every well-formed malicious message of the
issue's table, STOP and FINISHED included, and 10,000+ random and mutated payloads at every key the learner,
the actors and the recorder subscribe to. The router's access control refuses whatever it sends on the
learner's keys (weights, credit, generation, status) and on control; what a compromised learner could still
send, forged weight versions and a forged FINISHED, goes out once more with the learner's own credentials,
for the actors and the launcher to refuse. No role crashes, each rejection is counted by reason, the run
still learns (a greedy return of at least 250, where random plays 22), nothing the real actor sent is lost,
and every message under a protobuf schema in the archive decodes with mcap-protobuf-support alone.
"""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from lanebus import deploy
from lanebus.common.archive.mcap_file import RAW_ENCODING, read_messages
from lanebus.common.bus import keys, wire
from lanebus.common.bus.weights import to_message
from lanebus.common.config import BusConfig
from lanebus.common.networks import q_network
from tests.helpers import join_run_as_role

CONFIG = Path(deploy.__file__).parent / "configs" / "cartpole_dqn.toml"
RUN = "fuzz"
PAYLOADS = 10_500


def _rollout(actor=0, seq=0, t=8, actions=None, rewards=None, obs=None):
    return wire.Rollout(actor_id=actor, seq=seq, episode_id=0, policy_version=0,
                        observations=wire.from_numpy(np.zeros((t + 1, 4), np.float32) if obs is None else obs),
                        actions=wire.from_numpy(np.zeros(t, np.int64) if actions is None else actions),
                        rewards=wire.from_numpy(np.ones(t, np.float32) if rewards is None else rewards),
                        log_probs=wire.from_numpy(np.full(t, -0.69, np.float32)))


def _weights(version, names_ok=True, nan=False):
    state = q_network((4,), 2, (128, 128)).state_dict()
    if nan:
        state = {k: v.fill_(float("nan")) for k, v in state.items()}
    if not names_ok:
        state = {f"evil.{k}": v for k, v in state.items()}
    return to_message(state, version=version, algo="dqn")


def _templates():
    """One well-formed message per key the run's roles subscribe to."""
    gen = wire.Generation(generation=1, base_seed=5, population=4, sigma=0.1, actors=1, prev_coefficients=[0.1] * 4)
    return {
        keys.rollout(RUN, 0): _rollout(seq=0),
        keys.weights(RUN): _weights(1),
        keys.credit(RUN): wire.Credit(insert_limit=1, inserted=10, received={0: 5}),
        keys.control(RUN): wire.Control(command=wire.Control.NONE, reason="fuzz"),
        keys.status(RUN): wire.Control(command=wire.Control.NONE, reason="fuzz"),
        keys.metrics(RUN, "learner", 0): wire.Metrics(role="learner", id=0, values={"learner/updates": 1.0}),
        keys.generation(RUN): gen,
        keys.fitness(RUN, 0): wire.Fitness(actor_id=0, generation=1, perturbation=1, sign=1, episode_return=1.0,
                                           env_steps=10),
    }


def _mutate(rng, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 6))):
        op = rng.integers(4)
        if op == 0 and b:  # flip a byte
            b[int(rng.integers(len(b)))] ^= int(rng.integers(1, 256))
        elif op == 1 and b:  # cut
            del b[int(rng.integers(len(b))):]
        elif op == 2:  # insert random bytes
            at = int(rng.integers(len(b) + 1))
            b[at:at] = rng.bytes(int(rng.integers(1, 16)))
        elif b:  # repeat a slice
            i = int(rng.integers(len(b)))
            b[i:i] = b[i:i + int(rng.integers(1, 32))]
    return bytes(b)


def _attack(bus_cfg: BusConfig, report: dict, done: threading.Event) -> None:
    deadline = time.monotonic() + 120
    bus = join_run_as_role(bus_cfg, RUN, "intruder", 0, token=False, timeout=120)  # an insider: the replay user
    learner = join_run_as_role(bus_cfg, RUN, "learner", 99, token=False, timeout=120)  # the learner's own user
    progress = {"steps": 0.0}
    with bus, learner:
        bus.subscribe(keys.metrics(RUN, "learner", 0), "Metrics",
                      lambda _k, m: progress.__setitem__("steps", m.values.get("learner/env_steps", 0.0)))
        while progress["steps"] < 1000 and time.monotonic() < deadline + 120:  # training is under way
            time.sleep(0.1)
        at_start = progress["steps"]

        def put(key, data, session=bus.session):  # reliable and blocking, as the run's own publishers
            session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)

        # the table, one by one
        r0 = keys.rollout(RUN, 0)
        table = [
            (r0, _rollout(seq=10**6 - 1, actions=np.full(8, 7, np.int64))),      # action out of range
            (r0, _rollout(seq=10**6, actions=np.full(8, -1, np.int64))),         # negative action
            (r0, _rollout(seq=10**6 + 1, rewards=np.full(8, np.nan, np.float32))),
            (r0, _rollout(seq=10**6 + 2, obs=np.full((9, 4), np.inf, np.float32))),
            (r0, _rollout(seq=10**6 + 3, t=1_000_000)),                          # a 32 MB piece
            (keys.weights(RUN), _weights(2**62, names_ok=False)),
            (keys.weights(RUN), _weights(10**9, nan=True)),
            (keys.control(RUN), wire.Control(command=wire.Control.STOP, reason="forged")),  # refused by the router
            (keys.control(RUN), wire.Control(command=wire.Control.STOP, role="actor", reason="forged")),
            (keys.status(RUN), wire.Control(command=wire.Control.FINISHED, reason="forged")),
        ]
        for key, msg in table:
            put(key, wire.encode(msg))
        # what the router lets only the learner's user say: a compromised learner's forgeries
        for key, msg in table[5:7] + table[9:]:
            put(key, wire.encode(msg), session=learner.session)
        for actor in range(1000, 21000):  # 20,000 made-up actor ids
            put(keys.rollout(RUN, actor), wire.encode(_rollout(actor=actor)))
        rng = np.random.default_rng(0)
        templates = [(k, wire.encode(m)) for k, m in _templates().items()]
        sent = 0
        while sent < PAYLOADS:
            key, good = templates[sent % len(templates)]
            data = rng.bytes(int(rng.integers(0, 600))) if rng.random() < 0.4 else _mutate(rng, good)
            put(key, data)
            sent += 1
            if sent % 500 == 0:
                time.sleep(0.02)  # let the run breathe: this is an attack on correctness, not on bandwidth
        report.update(sent=sent, table=len(table), ids=20_000, steps_at_start_and_end=(at_start, progress["steps"]))
    done.set()


def test_a_fuzzed_run_loses_nothing_and_still_learns(tmp_path, endpoint):
    bus_cfg = BusConfig(connect=endpoint, listen=endpoint)
    report, done = {}, threading.Event()
    attacker = threading.Thread(target=_attack, args=(bus_cfg, report, done), daemon=True)
    attacker.start()
    res = subprocess.run(
        [sys.executable, "-m", "lanebus.deploy.cli", "train", "--config", str(CONFIG), "--run", RUN, "--out", str(tmp_path),
         "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        capture_output=True, text=True, timeout=900)
    attacker.join(30)
    assert res.returncode == 0, res.stderr[-4000:]
    assert done.is_set() and report["sent"] == PAYLOADS, report
    assert report["steps_at_start_and_end"][1] < 40_000, report  # the whole attack hit a run in training
    (run_dir,) = tmp_path.glob(f"{RUN}-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    learner = summary["learner"]
    # It learned: nothing poisoned the learner or the actor's weights (random and the constant policies score
    # far below 250; the CartPole DQN test asks an untouched run of this config for >= 400). The router refuses
    # credits from the replay user (common/bus/access.py): a forged or mutated credit, taken as the learner's
    # until its next real one, would let the actor run ahead of the updates.
    dropped = {k.split("/", 2)[2]: v for k, v in learner.items() if k.startswith("bus/dropped/")}
    print(f"fuzzed run: eval {summary['eval'][0]['mean_return']:.1f}, learner dropped {dropped}, "
          f"rejected {summary['rejected']}, ignored FINISHED {summary['ignored_finished']}")
    assert summary["eval"][0]["mean_return"] >= 250, summary["eval"]
    # every table row was refused for its reason, and the learner counted it
    assert dropped.get("bad_action", 0) >= 2 and dropped.get("not_finite", 0) >= 2, dropped
    assert dropped.get("piece_too_long", 0) + dropped.get("bad_shape", 0) >= 1, dropped
    assert dropped.get("unknown_actor", 0) >= 20_000, dropped
    assert summary["ignored_finished"] == 1  # the learner user's forged FINISHED changed nothing; the
    # replay user's never arrived
    assert learner["learner/finished"] == 1  # and the forged STOPs never reached anyone: the run ran to its budget
    assert not any(m.topic == keys.control(RUN) and m.type_name == "Control" and b"forged" in m.data
                   for m in read_messages(run_dir / "archive.mcap"))
    actor = summary["rejected"].get("actor/0", {})
    assert actor.get("bad_version", 0) == 2, summary["rejected"]  # the learner user's forged 2**62 and 10**9
    assert "undecodable" not in actor, actor  # the replay user's mutated weights, credits, generations: refused
    archived = list(read_messages(run_dir / "archive.mcap"))
    learner_keys = {keys.weights(RUN), keys.credit(RUN), keys.status(RUN), keys.generation(RUN)}
    assert not any(m.topic in {keys.rejected_channel(k) for k in learner_keys} for m in archived)
    versions = [wire.decode("Weights", m.data).version for m in archived if m.topic == keys.weights(RUN)]
    final = max(v for v in versions if v < 10**9)  # the learner user's two forgeries aside
    assert final == learner["policy/version"]
    forged = [m for m in archived if m.topic == keys.status(RUN) and b"forged" in m.data]
    assert len(forged) == 1  # the learner user's: the replay user's FINISHED never reached the recorder
    # the real actor's pieces all arrived and were used: no forged number made them look repeated
    published = summary["roles"]["actor/0"]["actor/rollouts_published"]
    assert learner["ingest/rollouts/0"] == published and learner["ingest/seq_gaps"] == 0
    assert summary["archive_check"]["complete"], summary["archive_check"]
    assert summary["archive_check"]["seq_gaps"] == {}  # the forged numbers 10**6.. are not gaps of the run
    assert not any("handler_error" in r for r in summary["rejected"].values()), summary["rejected"]
    # the archive: every message under a protobuf schema decodes with mcap-protobuf-support alone
    with open(run_dir / "archive.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summ = reader.get_summary()
        proto_topics = [c.topic for c in summ.channels.values() if c.message_encoding == "protobuf"]
        raw_topics = [c.topic for c in summ.channels.values() if c.message_encoding == RAW_ENCODING]
        decoded = sum(1 for _ in reader.iter_decoded_messages(topics=proto_topics))
    expected = sum(summ.statistics.channel_message_counts[c.id] for c in summ.channels.values()
                   if c.message_encoding == "protobuf")
    assert decoded == expected > 0
    assert raw_topics and len(summ.channels) < 50  # rejected payloads kept, in a few channels, not 20,000
