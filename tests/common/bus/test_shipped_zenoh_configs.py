"""The shipped Zenoh configs (deploy/zenoh/) with real `lanebus router` processes: each router file starts as
shipped; with access control an actor cannot publish weights and a monitor reaches nobody; with TLS and
user/password a wrong password cannot join; with mutual TLS a client without a certificate cannot join.
Certificates are made here with openssl (a CA, the router's for 127.0.0.1/localhost, a client's)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lanebus.common.bus import keys, wire
from lanebus.common.bus.access import DEPLOY_IDENTITIES
from lanebus.common.bus.session import Bus, BusError
from lanebus.common.config import BusConfig
from lanebus.deploy.launch.zenoh_configs import PASSWORD_PLACEHOLDER, ZENOH_DIR
from tests.helpers import free_port

RUN = "secure"
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make certificates")


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _cert(cwd: Path, name: str, cn: str, ext: str) -> None:
    """A P-256 key (PKCS#8) and a certificate signed by ca.pem, with the extensions ``ext``."""
    (cwd / f"{name}.ext").write_text(ext)
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key",
             "-out", f"{name}.csr", "-subj", f"/CN={cn}", cwd=cwd)
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext", cwd=cwd)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    """A folder laid out as the configs expect: secrets/{ca,router,client}.pem, their keys, users.txt."""
    work = tmp_path_factory.mktemp("secure")
    secrets = work / "secrets"
    secrets.mkdir()
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", "ca.key", "-out", "ca.pem", "-days", "2", "-subj", "/CN=lanebus test CA", cwd=secrets)
    _cert(secrets, "router", "localhost", "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                                          "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n")
    _cert(secrets, "client", "lanebus-host-1", "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature\n"
                                                "extendedKeyUsage=clientAuth\n")
    (secrets / "users.txt").write_text("".join(f"{i}:{_password(i)}\n" for i in DEPLOY_IDENTITIES))
    return work


def _password(identity: str) -> str:
    return f"pw-of-{identity}-0123456789"


@pytest.fixture
def in_workdir(workdir, monkeypatch) -> Path:
    monkeypatch.chdir(workdir)  # the configs' secrets/ paths are relative to where a process starts
    return workdir


def _router(work: Path, name: str, endpoint: str):
    """`lanebus router --bus.config-file deploy/zenoh/<name>` (the file as shipped), started in ``work``."""
    log = work / f"router-{free_port()}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "router", "--bus.config-file",
                                 str(ZENOH_DIR / name), "--bus.listen", endpoint],
                                cwd=work, stdout=out, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while "listening on" not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    if "listening on" not in log.read_text():
        proc.kill()
        pytest.fail(f"lanebus router with {name} did not start: {log.read_text()[-2000:]}")
    return proc


class _Router:
    def __init__(self, work: Path, name: str, protocol: str = "tcp"):
        self.endpoint = f"{protocol}/127.0.0.1:{free_port()}"
        self.proc = _router(work, name, self.endpoint)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait(10)


def _client(work: Path, endpoint: str, identity: str, mtls: bool = False, password: str | None = None) -> BusConfig:
    """A role's BusConfig with the shipped client file of ``identity``, its password filled in as a user would."""
    name = f"client-{identity}{'-mtls' if mtls else ''}.json5"
    text = (ZENOH_DIR / name).read_text()
    assert PASSWORD_PLACEHOLDER in text
    filled = work / f"filled-{free_port()}-{name}"
    filled.write_text(text.replace(PASSWORD_PLACEHOLDER, password or _password(identity)))
    return BusConfig(connect=endpoint, config_file=str(filled))


def _wait(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.05)
    return pred()


def _versions_heard(bus: Bus, out: list) -> None:
    bus.subscribe(keys.weights(RUN), "Weights", lambda _k, m: out.append(m.version))


def _learner_reaches_monitor(monitor_cfg: BusConfig, learner_cfg: BusConfig, version: int) -> bool:
    """Opens a monitor and a learner session with these configs; True if the learner's weights put (``version``)
    reaches the monitor: the positive control beside each refusal."""
    seen = []
    with Bus(monitor_cfg, RUN, "monitor", 0, token=False) as monitor, Bus(learner_cfg, RUN, "learner", 0) as learner:
        _versions_heard(monitor, seen)
        time.sleep(0.3)
        learner.publisher(keys.weights(RUN)).put(wire.encode(wire.Weights(version=version)))
        return _wait(lambda: seen == [version])


def test_an_actor_cannot_publish_weights_and_only_the_coordinator_stops_a_run(in_workdir):
    work = in_workdir
    with _Router(work, "router-acl.json5") as router:
        heard, stops, rollouts = [], [], []
        with Bus(_client(work, router.endpoint, "actor"), RUN, "actor", 0) as forger, \
                Bus(_client(work, router.endpoint, "actor"), RUN, "actor", 1) as victim, \
                Bus(_client(work, router.endpoint, "learner"), RUN, "learner", 0) as learner, \
                Bus(_client(work, router.endpoint, "coordinator"), RUN, "launcher", 0) as coordinator:
            _versions_heard(victim, heard)  # where forged weights would land: another actor's weights subscription
            victim.subscribe(keys.control(RUN), "Control", lambda _k, m: stops.append(m.reason))
            learner.subscribe(keys.rollouts(RUN), "Rollout", lambda _k, m: rollouts.append(m.actor_id))
            time.sleep(0.5)
            forged = wire.encode(wire.Weights(version=666))
            forger.publisher(keys.weights(RUN)).put(forged)
            forger.session.put(f"{keys.run_prefix(RUN)}/*", forged)  # a wildcard put passes the router: dropped there
            learner.publisher(keys.control(RUN)).put(wire.encode(wire.Control(reason="learner")))
            forger.publisher(keys.rollout(RUN, 0)).put(wire.encode(wire.Rollout(actor_id=0)))  # its own part
            learner.publisher(keys.weights(RUN)).put(wire.encode(wire.Weights(version=1)))  # the positive control
            coordinator.publisher(keys.control(RUN)).put(wire.encode(wire.Control(reason="coordinator")))
            assert _wait(lambda: heard and stops and rollouts)
            time.sleep(0.5)
            assert victim.drops.counts["wildcard_key"] == 2  # on its weights and its control subscription
    assert heard == [1]  # the learner's weights, never the actor's
    assert stops == ["coordinator"] and rollouts == [0]


def test_a_monitor_reads_everything_and_reaches_nobody(in_workdir):
    work = in_workdir
    with _Router(work, "router-acl.json5") as router:
        seen, heard, tokens = [], [], []
        with Bus(_client(work, router.endpoint, "recorder"), RUN, "recorder", 0) as recorder, \
                Bus(_client(work, router.endpoint, "learner"), RUN, "learner", 0) as learner:
            recorder.subscribe_raw(keys.everything(RUN), lambda s: heard.append(str(s.key_expr)))
            recorder.watch_alive(keys.all_alive(RUN), lambda k, alive: alive and tokens.append(k))
            with Bus(_client(work, router.endpoint, "monitor"), RUN, "monitor", 0, token=False) as monitor:
                _versions_heard(monitor, seen)
                time.sleep(0.5)
                monitor.publisher(keys.weights(RUN)).put(wire.encode(wire.Weights(version=666)))
                monitor.publisher(keys.rollout(RUN, 0)).put(wire.encode(wire.Rollout(actor_id=0)))
                monitor.publisher(keys.control(RUN)).put(wire.encode(wire.Control(reason="monitor")))
                held = monitor.session.liveliness().declare_token(keys.alive(RUN, "learner", 9))
                learner.publisher(keys.weights(RUN)).put(wire.encode(wire.Weights(version=1)))
                assert _wait(lambda: 1 in seen and heard)
                time.sleep(0.5)
                held.undeclare()
    assert seen == [666, 1]  # the run's data, and its own put back from its own session only
    assert heard == [keys.weights(RUN)]  # only the learner's put: nothing the monitor sent
    assert keys.alive(RUN, "learner", 9) not in tokens and keys.alive(RUN, "learner", 0) in tokens


def test_tls_with_a_wrong_password_cannot_join_and_the_right_one_can(in_workdir):
    work = in_workdir
    with _Router(work, "router-tls.json5", "tls") as router:
        with pytest.raises(BusError, match=f"could not reach the lanebus router at {router.endpoint}.*wrong user or "
                                           "password"):
            Bus(_client(work, router.endpoint, "actor", password="not-the-password"), RUN, "actor", 0)
        with pytest.raises(BusError):  # plain TCP to a TLS listener: no session either
            Bus(BusConfig(connect=router.endpoint.replace("tls/", "tcp/"), auth=False), RUN, "actor", 1)
        assert _learner_reaches_monitor(_client(work, router.endpoint, "monitor"),
                                        _client(work, router.endpoint, "learner"), 2)


def test_mutual_tls_refuses_a_client_without_a_certificate(in_workdir):
    work = in_workdir
    with _Router(work, "router-mtls.json5", "tls") as router:
        with pytest.raises(BusError, match="missing or untrusted certificate"):  # the right password, no certificate
            Bus(_client(work, router.endpoint, "learner"), RUN, "learner", 0)
        assert _learner_reaches_monitor(_client(work, router.endpoint, "monitor", mtls=True),
                                        _client(work, router.endpoint, "learner", mtls=True), 3)


def test_the_plain_router_config_admits_anyone(in_workdir):
    work = in_workdir
    with _Router(work, "router-plain.json5") as router:
        cfg = BusConfig(connect=router.endpoint, auth=False)
        assert _learner_reaches_monitor(cfg, cfg, 4)


def test_only_the_coordinator_hands_out_the_config_and_actor_ids(in_workdir):
    """An actor that declares the `join` or `config` queryable (to hand out taken ids, or a config of its own)
    is never asked: queries reach only the coordinator's."""
    work = in_workdir
    with _Router(work, "router-acl.json5") as router:
        with Bus(_client(work, router.endpoint, "actor"), RUN, "actor", 0) as actor, \
                Bus(_client(work, router.endpoint, "monitor"), RUN, "monitor", 0, token=False) as monitor:
            queryables = [actor.session.declare_queryable(key, lambda q, key=key: q.reply(key, b'{"forged": 1}'))
                          for key in (keys.join(RUN), keys.run_config(RUN))]
            time.sleep(0.3)

            def answers(key: str) -> list[bytes]:
                return [r.ok.payload.to_bytes() for r in monitor.session.get(key, timeout=1.0) if r.ok is not None]

            assert answers(keys.join(RUN)) == [] and answers(keys.run_config(RUN)) == []
            with Bus(_client(work, router.endpoint, "coordinator"), RUN, "launcher", 0) as coordinator:
                coordinator.session.declare_queryable(keys.join(RUN), lambda q: q.reply(keys.join(RUN), b'{"id": 0}'))
                time.sleep(0.3)
                assert answers(keys.join(RUN)) == [b'{"id": 0}']
            for q in queryables:
                q.undeclare()


def _fill_secrets(work: Path, identities=DEPLOY_IDENTITIES) -> None:
    """secrets/client-<identity>.json5 for ``identities``, as a user fills them in (their passwords)."""
    for identity in identities:
        text = (ZENOH_DIR / f"client-{identity}.json5").read_text()
        (work / "secrets" / f"client-{identity}.json5").write_text(text.replace(PASSWORD_PLACEHOLDER,
                                                                                 _password(identity)))


def test_a_whole_run_through_the_access_controlled_router_with_a_file_per_identity(in_workdir, tmp_path):
    """`lanebus train` as a client of `lanebus router` with router-acl.json5: the coordinator presents
    client-coordinator.json5 and starts every role with its own identity's file beside it, and nothing the
    run needs is denied (rollouts in, weights out, STOP, the archive)."""
    work = in_workdir
    _fill_secrets(work)
    with _Router(work, "router-acl.json5") as router:
        res = subprocess.run(
            [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "1500", "--actors", "1",
             "--dqn.hidden", "16", "--dqn.weights-every", "25", "--eval.episodes", "2", "--eval.select-every", "0",
             "--run", "acl", "--out", str(tmp_path), "--bus.connect", router.endpoint,
             "--bus.config-file", "secrets/client-coordinator.json5", "--quiet"],
            cwd=work, capture_output=True, text=True, timeout=400, check=False)
    assert res.returncode == 0, res.stderr[-3000:]
    (run_dir,) = tmp_path.glob("acl-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    learner = summary["learner"]
    assert learner["learner/env_steps"] >= 1500 and learner["ingest/rollouts/0"] > 0
    assert learner["policy/version"] >= 2 and summary["archive_check"]["complete"]
    assert summary["rejected"] == {} or all(not v for v in summary["rejected"].values())
    counts = json.loads((run_dir / "recorder_summary.json").read_text())["counts"]
    assert counts.get("lanebus/acl/weights", 0) >= 2 and counts.get("lanebus/acl/control", 0) >= 1  # through the router
    config = json.loads((run_dir / "config.json").read_text())
    assert config["bus"]["config_file"] == "secrets/client-coordinator.json5"


def test_a_role_without_its_own_identity_file_is_named(in_workdir, tmp_path):
    work = in_workdir
    lonely = work / "lonely"
    lonely.mkdir(exist_ok=True)
    (lonely / "client-coordinator.json5").write_text((ZENOH_DIR / "client-coordinator.json5").read_text().replace(
        PASSWORD_PLACEHOLDER, _password("coordinator")))
    with _Router(work, "router-acl.json5") as router:
        res = subprocess.run(
            [sys.executable, "-m", "lanebus.deploy.cli", "train", "--env", "CartPole-v1", "--steps", "500", "--actors", "1",
             "--run", "lonely", "--out", str(tmp_path), "--bus.connect", router.endpoint,
             "--bus.config-file", "lonely/client-coordinator.json5", "--quiet"],
            cwd=work, capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode != 0
    assert "lonely/client-recorder.json5, which is not there" in res.stderr and "Traceback" not in res.stderr
