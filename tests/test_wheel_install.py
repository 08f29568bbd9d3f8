"""The wheel holds the whole product under the one import name: built from this checkout, installed (not
editable) into a fresh virtual environment, it answers `lanebus --help` and trains and evaluates CartPole from a
folder that is not the checkout, so no module or package data is missing from it."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.helpers import ROOT, free_port


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Built from a copy of the checkout's files (tracked, and untracked ones git does not ignore): setuptools
    writes build/ inside the source folder, and two workers building from the checkout itself collide there."""
    out, source = tmp_path_factory.mktemp("wheel"), tmp_path_factory.mktemp("source")
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, check=True, timeout=60).stdout.decode().split("\0")
    for name in filter(None, listed):
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out), str(source)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    (path,) = out.glob("lanebus-*.whl")
    return path


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; its dependencies come from this test's environment (a .pth file
    naming its site-packages: no editable finder of the checkout is read from there)."""
    env_dir = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True, timeout=120)
    target = Path(subprocess.run([str(env_dir / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 capture_output=True, text=True, check=True).stdout.strip())
    deps = sysconfig.get_paths()["purelib"]
    (target / "_outer_deps.pth").write_text(deps + "\n")
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(env_dir / "bin" / "python"), "install", "--quiet",
                          "--no-deps", "--no-index", str(wheel)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return env_dir


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if ".venv" not in p)
    return env


def test_the_wheel_gains_one_import_name_and_carries_its_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"lanebus"}  # no common/, actors/ ... of its own
    for data in ("lanebus/common/bus/lanebus.proto", "lanebus/deploy/configs/cartpole_dqn.toml",
                 "lanebus/deploy/zenoh/router-acl.json5"):
        assert data in names, data


def test_the_installed_wheel_runs_help_and_a_cartpole_run(venv, tmp_path):
    work = tmp_path / "elsewhere"  # not the checkout: nothing of it on sys.path
    work.mkdir()
    env, bin_dir = _clean_env(), venv / "bin"
    found = subprocess.run([str(bin_dir / "python"), "-c", "import lanebus.deploy.cli.commands as m, importlib.util as u; "
                            "print(m.__file__); print(u.find_spec('common'))"],
                           cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert found.returncode == 0, found.stderr
    where, common = found.stdout.split()
    assert str(venv) in where and str(ROOT) not in where and common == "None"

    shown = subprocess.run([str(bin_dir / "lanebus"), "--help"], cwd=work, env=env, capture_output=True, text=True,
                           timeout=120)
    assert shown.returncode == 0 and "train" in shown.stdout and "inspect" in shown.stdout, shown.stderr

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = subprocess.run([str(bin_dir / "lanebus"), "train", "--env", "CartPole-v1", "--steps", "400", "--actors", "1",
                          "--dqn.hidden", "16", "--eval.episodes", "2", "--eval.select-every", "0", "--run", "wheel",
                          "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
                         cwd=work, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    (run_dir,) = (work / "runs").glob("wheel-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    policies = [r["policy"] for r in summary["eval"]]
    assert any(p.endswith("(greedy)") for p in policies) and "random" in policies, policies
    assert (run_dir / "checkpoint.safetensors").exists() and (run_dir / "archive.mcap").exists()
