"""A run's router admits only its users, one per role, and lets each say only its part: the learner alone
publishes weights, credit, generation and status, actors (and replay) alone rollouts and fitness, the
monitor nothing, nobody but the launcher control; the user who started the run joins with no flags; anyone else cannot open
a session."""

import os
import stat
import time

import pytest

from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import RUN_IDENTITIES, RunCredentials
from lanebus.common.bus.session import Bus, BusError
from lanebus.common.config import BusConfig

RUN = "sealed"
# what each identity may put, by key under lanebus/<run>/ (written out by hand: the router must agree)
SUFFIXES = ("weights", "credit", "status", "generation", "rollout/0", "fitness/0", "control", "metrics/learner/0",
            "metrics/actor/0", "metrics/recorder/0")
MAY_PUT = {
    "learner": {"weights", "credit", "status", "generation", "metrics/learner/0"},
    "actor": {"rollout/0", "fitness/0", "metrics/actor/0"},
    "recorder": {"metrics/recorder/0"},
    "monitor": set(),
    "replay": {"rollout/0", "fitness/0", "metrics/learner/0", "metrics/actor/0", "metrics/recorder/0"},
}
MAY_HOLD_TOKEN = {"learner": {"learner"}, "actor": {"actor"}, "recorder": {"recorder"}, "monitor": set(), "replay": set()}


def _wait(pred, timeout=3.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.05)
    return pred()


@pytest.fixture
def creds_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path / "creds"))
    return tmp_path / "creds"


def test_each_role_says_only_its_part(endpoint, creds_dir):
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    creds = RunCredentials.create(endpoint, RUN)
    assert set(creds.users) == set(MAY_PUT) and len({c.user for c in creds.users.values()}) == len(MAY_PUT)
    for path in [creds.file(i) for i in RUN_IDENTITIES] + [creds.users_file]:
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(creds_dir).st_mode) == 0o700
    heard, tokens = [], set()
    prefix = keys.run_prefix(RUN) + "/"
    with Bus(cfg, RUN, "launcher", 0, mode="router", listen=endpoint, credentials=creds) as launcher:
        with Bus(cfg, RUN, "recorder", 0, token=False, credentials=RunCredentials.load(endpoint, "recorder")) as ear:
            ear.subscribe_raw(keys.everything(RUN), lambda s: heard.append(
                (str(s.key_expr).removeprefix(prefix), s.payload.to_bytes().decode())))
            ear.watch_alive(keys.all_alive(RUN), lambda k, alive: alive and tokens.add(k))
            time.sleep(0.3)
            sessions = {i: Bus(cfg, RUN, i, 0, token=False, credentials=RunCredentials.load(endpoint, i))
                        for i in MAY_PUT}
            held = []
            try:
                for n, (identity, bus) in enumerate(sessions.items()):
                    for suffix in SUFFIXES:
                        bus.session.put(prefix + suffix, identity.encode())
                    for role in ("launcher", "learner", "actor", "recorder"):  # token id n: whose it is
                        held.append(bus.session.liveliness().declare_token(keys.alive(RUN, role, 10 + n)))
                launcher.session.put(prefix + "control", b"launcher")
                assert _wait(lambda: ("control", "launcher") in heard and len(tokens) >= 3)
                time.sleep(0.5)
            finally:
                for bus in sessions.values():
                    bus.close()
    for identity, allowed in MAY_PUT.items():
        assert {s for s, who in heard if who == identity} == allowed, identity
    assert {s for s, who in heard if who == "launcher"} == {"control"}  # only the launcher (the router) stops a run
    for n, identity in enumerate(MAY_PUT):
        assert {keys.alive_role(k)[0] for k in tokens if keys.alive_role(k)[1] == 10 + n} == MAY_HOLD_TOKEN[identity]
    creds.remove()
    assert RunCredentials.find(endpoint) is None and RunCredentials.load(endpoint, "learner") is None


def test_only_the_learner_answers_weight_queries(endpoint, creds_dir):
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    creds = RunCredentials.create(endpoint, RUN)
    with Bus(cfg, RUN, "launcher", 0, mode="router", listen=endpoint, credentials=creds):
        with Bus(cfg, RUN, "actor", 0, credentials=RunCredentials.load(endpoint, "actor")) as actor, \
                Bus(cfg, RUN, "monitor", 0, token=False) as monitor:
            actor.serve(keys.weights(RUN), lambda: wire.Weights(version=666))  # a forged answer: never routed
            time.sleep(0.3)
            assert monitor.query(keys.weights(RUN), "Weights", timeout=1.0) is None
            with Bus(cfg, RUN, "learner", 0, credentials=RunCredentials.load(endpoint, "learner")) as learner:
                learner.serve(keys.weights(RUN), lambda: wire.Weights(version=3))
                time.sleep(0.3)
                answers = [monitor.query(keys.weights(RUN), "Weights", timeout=1.0) for _ in range(3)]
    assert [a.version for a in answers] == [3, 3, 3]
    creds.remove()


def test_who_may_join(endpoint, creds_dir):
    cfg = BusConfig(connect=endpoint, listen=endpoint)
    creds = RunCredentials.create(endpoint, RUN)
    with Bus(cfg, RUN, "launcher", 0, mode="router", listen=endpoint, credentials=creds):
        with pytest.raises(BusError, match="credentials"):  # presents none
            Bus(BusConfig(connect=endpoint, auth=False), RUN, "intruder", 0)
        (creds_dir / "elsewhere").mkdir()
        os.environ["LANEBUS_CREDENTIALS_DIR"] = str(creds_dir / "elsewhere")  # another user: nothing to find
        with pytest.raises(BusError):
            Bus(cfg, RUN, "intruder", 1)
        os.environ["LANEBUS_CREDENTIALS_DIR"] = str(creds_dir)
        with Bus(cfg, RUN, "monitor", 0, token=False) as found:  # the user who started it: no flags
            assert found.session is not None
    assert RunCredentials.find(endpoint) == creds.monitor
    creds.remove()


def test_two_runs_on_one_host_keep_their_own_credentials(creds_dir):
    a = RunCredentials.create("tcp/127.0.0.1:7450", "a")
    b = RunCredentials.create("tcp/127.0.0.1:7451", "b")
    files = {a.file(i) for i in RUN_IDENTITIES} | {b.file(i) for i in RUN_IDENTITIES} | {a.users_file, b.users_file}
    assert len(files) == 2 * (len(RUN_IDENTITIES) + 1)
    assert RunCredentials.load("tcp/127.0.0.1:7450", "actor") == a.user("actor")
    assert RunCredentials.find("tcp/127.0.0.1:7451") == b.monitor
    assert RunCredentials.find_replay("tcp/127.0.0.1:7451") == (b.user("replay"), "b")


def test_may_put_says_what_the_router_does():
    """`lanebus replay` asks lanebus.common.bus.access.may_put before it sends: it must agree with the table the router is
    checked against above, and no rule of one run names another run's keys."""
    from lanebus.common.bus.access import may_put

    prefix = keys.run_prefix(RUN) + "/"
    for identity, allowed in MAY_PUT.items():
        assert {s for s in SUFFIXES if may_put(identity, prefix + s, RUN)} == allowed, identity
    assert may_put("replay", keys.weights("other"), RUN) and may_put("replay", keys.credit("other"), RUN)
    assert not may_put("monitor", keys.rollout("other", 0), RUN)
