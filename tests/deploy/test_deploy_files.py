"""The deploy files parse and say what a user needs: the Zenoh configs are what common/bus/access.py makes, the compose
file follows the compose spec and its actor service scales, every Kubernetes manifest passes the Kubernetes schema
(strict), selectors select, every command is a real `lanebus` subcommand with real flags, and the image pins
torch's CPU build. No container runtime is needed (the router files are started for real in
tests/common/bus/test_shipped_zenoh_configs.py)."""

from __future__ import annotations

import copy
import json
import re

import jsonschema
import kubernetes_validate
import pytest
import yaml

from lanebus.common.bus.access import DEPLOY_IDENTITIES
from lanebus.deploy.cli.commands import ROLES, build_parser
from lanebus.deploy.launch.zenoh_configs import CONFIGMAP, ZENOH_DIR, config_files, configmap
from tests.helpers import ROOT

DEPLOY = ROOT / "deploy"
# the compose spec's JSON schema, as docker-compose 1.29.2 (PyPI) ships it in compose/config/compose_spec.json
COMPOSE_SCHEMA = json.loads((ROOT / "tests" / "data" / "compose_spec.json").read_text())
IDENTITY_OF = {"train": "coordinator", "learner": "learner", "actor": "actor", "record": "recorder",
               "monitor": "monitor"}


def _k8s_docs() -> list[tuple[str, dict]]:
    return [(p.name, d) for p in sorted((DEPLOY / "k8s").glob("*.yaml")) for d in yaml.safe_load_all(p.read_text())
            if d is not None]


def _compose() -> dict:
    return yaml.safe_load((DEPLOY / "docker" / "compose.yaml").read_text())


def _check_command(args: list[str]) -> None:
    """``args`` (a `lanebus` command line without the program) names a subcommand and only flags it has."""
    assert args[0] in ROLES, f"{args[0]!r} is not a lanebus subcommand"
    _, unknown = build_parser().parse_known_args(args)
    assert not [a for a in unknown if a.startswith("-")], args


def test_the_shipped_zenoh_configs_are_what_the_access_control_function_makes():
    made = config_files()
    assert {p.name for p in ZENOH_DIR.glob("*.json5")} == set(made)
    for name, text in made.items():
        assert (ZENOH_DIR / name).read_text() == text, f"{name} drifted: run python -m lanebus.deploy.launch.zenoh_configs"
    assert CONFIGMAP.read_text() == configmap()
    assert yaml.safe_load(CONFIGMAP.read_text())["data"] == made
    assert {f"client-{i}.json5" for i in DEPLOY_IDENTITIES} <= set(made)
    assert {"router-plain.json5", "router-acl.json5", "router-tls.json5", "router-mtls.json5"} <= set(made)


def test_the_compose_file_follows_the_compose_spec_and_its_actors_scale():
    compose = _compose()
    validator = jsonschema.Draft201909Validator(COMPOSE_SCHEMA)
    validator.validate(compose)
    broken = copy.deepcopy(compose)
    broken["services"]["actor"]["replicas_please"] = 4  # the schema does catch what compose would refuse
    assert not validator.is_valid(broken)
    services = compose["services"]
    assert set(services) == {"router", "learner", "recorder", "actor"}
    actor = services["actor"]
    assert "container_name" not in actor and "ports" not in actor  # `--scale actor=N` needs both absent
    assert "--id" not in actor["command"]  # ids are handed out by the coordinator
    assert services["router"]["ports"] == ["7447:7447"] and services["router"]["command"][0] == "router"
    assert services["learner"]["command"][:1] == ["train"] and "learner" in services["learner"]["command"]
    for name, service in services.items():
        command = [re.sub(r"\$\{(\w+):-([^}]*)\}", r"\2", a) for a in service["command"]]
        _check_command(command)
        if name != "router":
            run = service["command"][service["command"].index("--run") + 1]
            assert run == "${LANEBUS_RUN:-compose}", name  # one run name for every service
    assert compose["x-lanebus"]["build"] == {"context": "../..", "dockerfile": "deploy/docker/Dockerfile"}


def test_every_kubernetes_manifest_passes_the_kubernetes_schema():
    docs = _k8s_docs()
    assert {d["kind"] for _, d in docs} == {"ConfigMap", "Deployment", "Service", "Job", "PersistentVolumeClaim",
                                            "NetworkPolicy"}
    version = kubernetes_validate.latest_version()
    for name, doc in docs:
        kubernetes_validate.validate(doc, version, strict=True)
    deployment = copy.deepcopy(next(d for _, d in docs if d["kind"] == "Deployment"))
    deployment["spec"]["template"]["spec"]["containers"][0]["argz"] = ["typo"]  # strict: unknown fields fail
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(deployment, version, strict=True)


def test_kubernetes_selectors_select_and_every_reference_exists():
    docs = [d for _, d in _k8s_docs()]
    by_kind = {}
    for d in docs:
        by_kind.setdefault(d["kind"], {})[d["metadata"]["name"]] = d
    pods = {}
    for kind in ("Deployment", "Job"):
        for name, d in by_kind[kind].items():
            labels = d["spec"]["template"]["metadata"]["labels"]
            if kind == "Deployment":
                assert d["spec"]["selector"]["matchLabels"].items() <= labels.items(), name
            pods[name] = d["spec"]["template"]["spec"], labels
    (service,) = by_kind["Service"].values()
    selected = [n for n, (_, labels) in pods.items() if service["spec"]["selector"].items() <= labels.items()]
    assert selected == ["lanebus-router"]
    assert by_kind["Deployment"]["lanebus-actor"]["spec"]["replicas"] >= 1
    claims = set(by_kind["PersistentVolumeClaim"])
    assert any(v.get("persistentVolumeClaim") for v in pods["lanebus-learner"][0]["volumes"])  # its run folder
    run = by_kind["ConfigMap"]["lanebus-run"]["data"]
    zenoh = by_kind["ConfigMap"]["lanebus-zenoh"]["data"]
    for name, (spec, _) in pods.items():
        for volume in spec["volumes"]:
            if "configMap" in volume:
                assert volume["configMap"]["name"] in by_kind["ConfigMap"]
            if "persistentVolumeClaim" in volume:
                assert volume["persistentVolumeClaim"]["claimName"] in claims
        (container,) = spec["containers"]
        env = {e["name"]: run[e["valueFrom"]["configMapKeyRef"]["key"]] for e in container.get("env", [])
               if "configMapKeyRef" in e.get("valueFrom", {})}
        args = [re.sub(r"\$\((\w+)\)", lambda m, env=env: env[m.group(1)], a) for a in container["args"]]
        _check_command(args)
        config = args[args.index("--bus.config-file") + 1]
        if args[0] == "router":
            assert config.removeprefix("zenoh/") in zenoh  # a file of the mounted ConfigMap
        else:  # each role presents its own identity
            assert config == f"secrets/client-{IDENTITY_OF[args[0]]}.json5", name
        assert container["workingDir"] == "/etc/lanebus"  # where the configs' relative secrets/ paths point


def test_the_image_pins_torchs_cpu_build_and_runs_as_a_user():
    lines = [ln.strip() for ln in (DEPLOY / "docker" / "Dockerfile").read_text().splitlines() if ln.strip()
             and not ln.strip().startswith("#")]
    assert lines[0] == "FROM python:3.12-slim"
    torch = next(i for i, ln in enumerate(lines) if "torch==" in ln)
    assert "--index-url https://download.pytorch.org/whl/cpu" in lines[torch] and "torch==2.13.0" in lines[torch]
    assert '"torch==2.13.0"' in (ROOT / "pyproject.toml").read_text()  # the same pin as the project's
    install = next(i for i, ln in enumerate(lines) if ln.startswith("RUN pip install ."))
    assert torch < install  # torch is there first, so the install pulls no CUDA build
    users = [ln.split()[1] for ln in lines if ln.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")
    assert lines[-2:] == ['ENTRYPOINT ["lanebus"]', 'CMD ["--help"]']
    for line in lines:
        if line.startswith("COPY "):
            for source in line.split()[1:-1]:
                assert (ROOT / source).exists(), source


@pytest.mark.parametrize("path", sorted((ROOT / "deploy" / "configs").glob("*.toml")),
                         ids=lambda p: p.name)
def test_every_shipped_run_config_loads_and_says_how_to_run_it(path):
    """A recipe docs/configuration.md lists must still parse into a RunConfig (no key renamed under it) and say
    its own command line."""
    from lanebus.common.config import RunConfig
    from lanebus.common.config.options import from_dict, load_toml

    cfg = from_dict(RunConfig, load_toml(path))
    assert f"lanebus train --config deploy/configs/{path.name}" in path.read_text()
    assert cfg.steps > 0 and cfg.algo in ("dqn", "reinforce", "ppo", "es", "hillclimb")


@pytest.mark.parametrize("guarded, base", [
    ("lane_switch_dqn_guarded.toml", ["--config", "deploy/configs/lane_switch_dqn_50k.toml", "--env.guard-gap-m", "2"]),
    ("lane_switch_ppo_guarded.toml", ["--config", "deploy/configs/lane_switch_ppo.toml",
                                      "--env.observation", "kinematics+road", "--env.guard-gap-m", "2",
                                      "--ppo.entropy-coef", "0.1"])])
def test_the_guarded_recipes_are_the_commands_their_figures_were_measured_with(guarded, base, monkeypatch):
    """Each guarded recipe is `base` (its unguarded recipe with the guard on) written out; it must resolve to the same run config."""
    from lanebus.common.config.options import to_dict
    from lanebus.deploy.cli.commands import build_parser, resolve_config

    monkeypatch.chdir(ROOT)
    parser = build_parser()
    resolved = [to_dict(resolve_config(parser.parse_args(["train", *argv])))
                for argv in (["--config", f"deploy/configs/{guarded}"], base)]
    assert resolved[0] == resolved[1] and resolved[0]["env"]["guard_gap_m"] == 2.0
