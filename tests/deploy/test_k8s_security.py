"""What the Kubernetes manifests in deploy/k8s/ promise about security, read from the YAML (no cluster): every pod
meets the restricted Pod Security Standard (the checks of its official profile, baseline's included) with a
read-only root filesystem, every container requests and limits CPU and memory, each pod mounts only its own
identity's files of the Secrets, images are pinned, the router has probes, a NetworkPolicy admits only the roles
to the router's port and no ingress elsewhere, and the learner's Job retries into `lanebus train --resume`.
The schema of the same files is checked in tests/deploy/test_deploy_files.py."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
import yaml

from lanebus.deploy.cli.commands import ROLES, build_parser
from lanebus.deploy.launch.zenoh_configs import ZENOH_DIR, role_config_file
from tests.helpers import ROOT

K8S = ROOT / "deploy" / "k8s"
DOCS = [(p.name, d) for p in sorted(K8S.glob("*.yaml")) for d in yaml.safe_load_all(p.read_text()) if d is not None]
KINDS = {"Pod", "Deployment", "StatefulSet", "DaemonSet", "ReplicaSet", "Job", "CronJob", "ReplicationController"}

# Least privilege: each workload and the (Secret, key) pairs it may mount; each key is mounted under its own name.
# The router reads users.txt (router-acl.json5); a role presents its identity's client file (over tcp/ it reads
# nothing else: the CA in it is for tls/ endpoints); the learner's pod runs `train --roles learner,recorder`, the
# coordinator, which hands the learner and recorder processes it starts their own files (deploy/launch/processes.py).
ALLOWED_SECRETS = {
    "lanebus-router": {("lanebus-secrets-router", "users.txt")},
    "lanebus-learner": {("lanebus-secrets-coordinator", "client-coordinator.json5"),
                        ("lanebus-secrets-learner", "client-learner.json5"),
                        ("lanebus-secrets-recorder", "client-recorder.json5")},
    "lanebus-actor": {("lanebus-secrets-actor", "client-actor.json5")},
}
STARTED = {"learner": "learner", "recorder": "recorder", "actors": "actor"}  # `train --roles` -> their identities
NEVER_IN_A_SECRET = ("ca.key",)  # the CA's key signs certificates: it stays off the cluster

# The restricted profile (https://kubernetes.io/docs/concepts/security/pod-security-standards/), baseline included
RESTRICTED_VOLUMES = {"configMap", "csi", "downwardAPI", "emptyDir", "ephemeral", "persistentVolumeClaim", "projected",
                      "secret"}
ADDABLE_CAPABILITIES = {"NET_BIND_SERVICE"}
SECCOMP_TYPES = {"RuntimeDefault", "Localhost"}
SELINUX_TYPES = {"", "container_t", "container_init_t", "container_kvm_t", "container_engine_t"}
SAFE_SYSCTLS = {"kernel.shm_rmid_forced", "net.ipv4.ip_local_port_range", "net.ipv4.ip_unprivileged_port_start",
                "net.ipv4.tcp_syncookies", "net.ipv4.ping_group_range", "net.ipv4.ip_local_reserved_ports",
                "net.ipv4.tcp_keepalive_time", "net.ipv4.tcp_fin_timeout", "net.ipv4.tcp_keepalive_intvl",
                "net.ipv4.tcp_keepalive_probes"}


def _pods() -> dict[str, tuple[str, dict, dict, dict]]:
    """name -> (kind, the workload, its pod spec, its pod labels) for every object that makes pods."""
    out = {}
    for _, d in DOCS:
        kind = d["kind"]
        if kind not in KINDS:
            assert "template" not in d.get("spec", {}), f"{kind} {d['metadata']['name']} makes pods: add it to KINDS"
            continue
        if kind == "Pod":
            spec, labels = d["spec"], d["metadata"].get("labels", {})
        else:
            template = (d["spec"]["jobTemplate"]["spec"] if kind == "CronJob" else d["spec"])["template"]
            spec, labels = template["spec"], template["metadata"].get("labels", {})
        out[d["metadata"]["name"]] = kind, d, spec, labels
    return out


PODS = _pods()


def _containers(spec: dict) -> list[dict]:
    return [*spec.get("initContainers", []), *spec["containers"], *spec.get("ephemeralContainers", [])]


def _image_uid() -> int:
    """The uid the image's user is made with (deploy/docker/Dockerfile: useradd --uid N)."""
    (uid,) = re.findall(r"useradd\b[^\n]*--uid (\d+)", (ROOT / "deploy" / "docker" / "Dockerfile").read_text())
    return int(uid)


def _quantity(text: str | int | float) -> float:
    """A Kubernetes quantity (250m, 1, 512Mi, 2Gi) as a number."""
    m = re.fullmatch(r"([0-9.]+)(m|Ki|Mi|Gi|Ti|k|M|G|T)?", str(text))
    assert m, f"not a quantity: {text!r}"
    scale = {None: 1, "m": 1e-3, "k": 1e3, "M": 1e6, "G": 1e9, "T": 1e12,
             "Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "Ti": 2**40}[m.group(2)]
    return float(m.group(1)) * scale


def _selects(selector: dict, labels: dict) -> bool:
    """Whether a label selector (matchLabels and matchExpressions) selects ``labels``."""
    if not selector.get("matchLabels", {}).items() <= labels.items():
        return False
    for e in selector.get("matchExpressions", []):
        key, op, values = e["key"], e["operator"], e.get("values", [])
        ok = {"In": key in labels and labels[key] in values, "NotIn": key not in labels or labels[key] not in values,
              "Exists": key in labels, "DoesNotExist": key not in labels}[op]
        if not ok:
            return False
    return True


def _secret_sources(spec: dict) -> list[tuple[str, dict]]:
    """(volume, its secret source) for every secret volume and every secret of a projected volume."""
    out = []
    for v in spec.get("volumes", []):
        if "secret" in v:
            out.append((v["name"], {"name": v["secret"]["secretName"], **v["secret"]}))
        for source in v.get("projected", {}).get("sources", []):
            if "secret" in source:
                out.append((v["name"], source["secret"]))
    return out


def test_the_manifests_make_the_pods_of_every_role():
    assert set(PODS) == set(ALLOWED_SECRETS)
    assert {name: kind for name, (kind, *_) in PODS.items()} == {
        "lanebus-router": "Deployment", "lanebus-actor": "Deployment", "lanebus-learner": "Job"}


@pytest.mark.parametrize("name", sorted(PODS))
def test_every_pod_meets_the_restricted_pod_security_standard(name):
    _, _, spec, _ = PODS[name]
    pod = spec.get("securityContext", {})
    for host in ("hostNetwork", "hostPID", "hostIPC"):
        assert spec.get(host, False) is False, f"{name}: {host}"
    for v in spec.get("volumes", []):
        types = set(v) - {"name"}
        assert len(types) == 1 and types <= RESTRICTED_VOLUMES, f"{name}: volume {v['name']} is {types}"
    assert set(s["name"] for s in pod.get("sysctls", [])) <= SAFE_SYSCTLS, name
    assert pod.get("seLinuxOptions", {}).get("type", "") in SELINUX_TYPES, name
    assert pod.get("appArmorProfile", {}).get("type", "RuntimeDefault") != "Unconfined", name
    assert spec.get("automountServiceAccountToken") is False, f"{name}: no role needs the API's token"
    uid = _image_uid()
    assert (pod.get("runAsUser"), pod.get("runAsGroup"), pod.get("fsGroup")) == (uid, uid, uid), name
    for c in _containers(spec):
        sc = c.get("securityContext", {})
        where = f"{name}/{c['name']}"
        assert sc.get("privileged", False) is False, where
        assert sc.get("allowPrivilegeEscalation") is False, where
        assert "ALL" in sc.get("capabilities", {}).get("drop", []), where
        assert set(sc.get("capabilities", {}).get("add", [])) <= ADDABLE_CAPABILITIES, where
        assert sc.get("runAsNonRoot", pod.get("runAsNonRoot")) is True, where
        assert sc.get("runAsUser", pod.get("runAsUser")) not in (None, 0), where
        assert sc.get("seccompProfile", pod.get("seccompProfile", {})).get("type") in SECCOMP_TYPES, where
        assert sc.get("procMount", "Default") == "Default", where
        assert sc.get("seLinuxOptions", {}).get("type", "") in SELINUX_TYPES, where
        assert sc.get("appArmorProfile", {}).get("type", "RuntimeDefault") != "Unconfined", where
        assert not sc.get("windowsOptions", {}).get("hostProcess", False), where
        assert not [p for p in c.get("ports", []) if p.get("hostPort")], f"{where}: a host port"
        assert sc.get("readOnlyRootFilesystem") is True, where


@pytest.mark.parametrize("name", sorted(PODS))
def test_every_place_lanebus_writes_is_a_volume(name):
    """With a read-only root filesystem: /tmp, the caches (XDG_CACHE_HOME, MPLCONFIGDIR) and the run's own
    folders (/runs, /archive) are mounted volumes."""
    _, _, spec, _ = PODS[name]
    for c in spec["containers"]:
        mounts = {m["mountPath"]: m for m in c.get("volumeMounts", [])}
        env = {e["name"]: e.get("value") for e in c.get("env", [])}
        writable = [p for p, m in mounts.items() if not m.get("readOnly")]
        assert "/tmp" in writable, name
        for var in ("XDG_CACHE_HOME", "MPLCONFIGDIR"):
            assert env.get(var) and any(env[var] == p or env[var].startswith(p + "/") for p in writable), (name, var)
        args = c.get("args", [])
        for flag in ("--out", "--archive"):
            if flag in args:
                target = args[args.index(flag) + 1]
                assert any(target == p or target.startswith(p + "/") for p in writable), (name, flag)


@pytest.mark.parametrize("name", sorted(PODS))
def test_every_container_requests_and_limits_cpu_and_memory(name):
    _, _, spec, _ = PODS[name]
    for c in _containers(spec):
        resources = c.get("resources", {})
        for what in ("cpu", "memory"):
            request, limit = resources.get("requests", {}).get(what), resources.get("limits", {}).get(what)
            assert request is not None and limit is not None, f"{name}/{c['name']}: {what}"
            assert 0 < _quantity(request) <= _quantity(limit), f"{name}/{c['name']}: {what}"


def test_every_image_is_pinned_and_every_pod_runs_the_same_one():
    images = {c["image"] for _, _, spec, _ in PODS.values() for c in _containers(spec)}
    assert len(images) == 1, images  # one image for every role
    for image in images:
        name, _, digest = image.partition("@")
        if digest:
            assert re.fullmatch(r"sha256:[0-9a-f]{64}", digest), image
        else:
            tag = name.rsplit("/", 1)[-1].partition(":")[2]
            assert tag and tag != "latest", f"{image}: a tag other than latest, or a digest"


@pytest.mark.parametrize("name", sorted(PODS))
def test_each_pod_mounts_only_its_own_identitys_files(name):
    _, _, spec, _ = PODS[name]
    mounted = set()
    for volume, source in _secret_sources(spec):
        items = source.get("items")
        assert items, f"{name}: volume {volume} mounts the whole Secret {source['name']}: list its items"
        for item in items:
            assert item["path"] == item["key"], f"{name}: {item}"  # the file name its config names
            mounted.add((source["name"], item["key"]))
    assert mounted == ALLOWED_SECRETS[name]
    assert not [k for _, k in mounted if k in NEVER_IN_A_SECRET]
    for v in spec.get("volumes", []):  # the Secret's files: the pod's user and group only, never world-readable
        mode = (v.get("secret") or v.get("projected") or {}).get("defaultMode")
        if "secret" in v or "projected" in v:
            assert mode is not None and mode & 0o007 == 0, f"{name}: volume {v['name']} mode {mode!r}"
    for c in _containers(spec):  # secrets reach a pod through the volumes above only
        assert "envFrom" not in c and not [e for e in c.get("env", []) if "secretKeyRef" in e.get("valueFrom", {})]
        # the files this pod's command reads are those it mounts
        (mount,) = [m for m in c["volumeMounts"] if m["name"] in {v for v, _ in _secret_sources(spec)}]
        files = {k for _, k in mounted}
        args = c["args"]
        config = args[args.index("--bus.config-file") + 1]
        if args[0] == "router":
            text = (ZENOH_DIR / Path(config).name).read_text()
            needed = set(re.findall(r'"secrets/([^"]+)"', text))
        else:
            started = args[args.index("--roles") + 1].split(",") if args[0] == "train" else []
            needed = {Path(p).name for p in [config, *(role_config_file(config, STARTED[r]) for r in started)]}
            assert mount["mountPath"] == str(Path(c["workingDir"]) / Path(config).parent)
        assert needed and needed <= files, f"{name}: reads {needed}, mounts {files}"


def test_no_two_workloads_share_a_secret():
    owners = {}
    for name, (_, _, spec, _) in PODS.items():
        for _, source in _secret_sources(spec):
            owners.setdefault(source["name"], set()).add(name)
    assert all(len(o) == 1 for o in owners.values()), owners


def test_the_router_has_probes_on_its_port():
    _, _, spec, _ = PODS["lanebus-router"]
    (router,) = spec["containers"]
    ports = {p["name"]: p["containerPort"] for p in router["ports"]}
    assert ports == {"zenoh": 7447}
    for probe in ("readinessProbe", "livenessProbe"):
        port = router[probe]["tcpSocket"]["port"]
        assert ports.get(port, port) == 7447, probe


def _policies() -> list[dict]:
    return [d for _, d in DOCS if d["kind"] == "NetworkPolicy"]


def test_a_network_policy_admits_only_the_roles_to_the_routers_port():
    _, _, _, router_labels = PODS["lanebus-router"]
    roles = {name: labels for name, (_, _, _, labels) in PODS.items() if name != "lanebus-router"}
    for_router = [p for p in _policies() if _selects(p["spec"]["podSelector"], router_labels)]
    rules = [r for p in for_router if "Ingress" in p["spec"]["policyTypes"] for r in p["spec"].get("ingress", [])]
    assert rules, "no NetworkPolicy admits anything to the router"
    for rule in rules:
        assert rule.get("ports") == [{"protocol": "TCP", "port": 7447}], rule
        assert rule.get("from"), "a rule with no `from` admits every source"
        for peer in rule["from"]:
            assert set(peer) == {"podSelector"}, f"only pods of this namespace: {peer}"
            admitted = {n for n, labels in roles.items() if _selects(peer["podSelector"], labels)}
            assert admitted == set(roles), admitted
            assert not _selects(peer["podSelector"], {"app.kubernetes.io/name": "lanebus"})  # unlabelled: no
            assert not _selects(peer["podSelector"], {"app.kubernetes.io/component": "actor"})  # another app's


def test_no_other_ingress_reaches_a_lanebus_pod():
    defaults = [p for p in _policies() if "Ingress" in p["spec"]["policyTypes"] and not p["spec"].get("ingress")]
    assert any(all(_selects(p["spec"]["podSelector"], labels) for *_, labels in PODS.values()) for p in defaults)
    for name, (*_, labels) in PODS.items():
        if name == "lanebus-router":
            continue
        admitting = [p["metadata"]["name"] for p in _policies()
                     if _selects(p["spec"]["podSelector"], labels) and p["spec"].get("ingress")]
        assert admitting == [], f"{name} is admitted ingress by {admitting}"


def _learner_container() -> tuple[dict, dict]:
    _, job, spec, _ = PODS["lanebus-learner"]
    (c,) = spec["containers"]
    return job, c


def _run_learner_command(tmp_path: Path, folders: dict[str, list[str]]) -> list[str]:
    """The learner container's command, run by /bin/sh with /runs moved into ``tmp_path`` (folders: name ->
    files in it) and a `lanebus` that prints its arguments; returns them."""
    _, c = _learner_container()
    runs = tmp_path / "runs"
    runs.mkdir()
    for folder, files in folders.items():
        (runs / folder).mkdir()
        for f in files:
            (runs / folder / f).write_text("")
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    (bin_ / "lanebus").write_text('#!/bin/sh\nfor a in "$@"; do echo "$a"; done\n')
    (bin_ / "lanebus").chmod(0o755)
    sh, dash_c, script, name = c["command"]
    assert (sh, dash_c) == ("/bin/sh", "-c") and "$(" not in script  # Kubernetes would expand $(NAME)
    args = [a.replace("$(LANEBUS_RUN)", "k8s").replace("$(LANEBUS_ACTOR_IDS)", "64").replace("$(LANEBUS_STEPS)", "80")
            for a in c["args"]]
    res = subprocess.run([sh, dash_c, script.replace("/runs/", f"{runs}/"), name, *args], capture_output=True,
                         text=True, timeout=30, env={"PATH": f"{bin_}:/usr/bin:/bin", "LANEBUS_RUN": "k8s"})
    assert res.returncode == 0, res.stderr
    return res.stdout.splitlines()


def test_the_learner_job_is_retried_and_a_retry_resumes_the_run(tmp_path):
    job, c = _learner_container()
    assert job["spec"]["backoffLimit"] > 0
    args = c["args"]
    assert args[0] == "train" and args[0] in ROLES
    # the recorder in the same run folder: a resumed learner catches up from the archive there (learner/role.py)
    assert set(args[args.index("--roles") + 1].split(",")) == {"learner", "recorder"}
    parser = build_parser()
    for argv in (args, [*args, "--resume", "/runs/k8s-20260101-000000"]):  # both commands the script may run
        _, unknown = parser.parse_known_args(argv)
        assert not [a for a in unknown if a.startswith("-")], argv
    (tmp_path / "fresh").mkdir()
    fresh = _run_learner_command(tmp_path / "fresh", {})
    assert fresh[0] == "train" and "--resume" not in fresh  # nothing to continue: a new run folder under --out
    (tmp_path / "retry").mkdir()
    retried = _run_learner_command(tmp_path / "retry", {
        "k8s-20260101-000000": ["config.json", "resume.safetensors", "summary.json"],  # finished: not continued
        "k8s-20260102-000000": ["config.json", "resume.safetensors"],
        "k8s-20260102-000000-2": ["config.json", "resume.safetensors"],  # the newest unfinished one
        "k8s-20260103-000000": ["config.json"],  # died before its first resume state: nothing to resume
        "k8s-b-20260104-000000": ["config.json", "resume.safetensors"],  # another run's
    })
    assert retried[-2] == "--resume" and retried[-1].endswith("/runs/k8s-20260102-000000-2"), retried
