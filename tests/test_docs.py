"""The docs cannot drift from the code: every command README.md and docs/ show in a ```bash block is checked.

Quick tier: each `lanebus` command parses with the real parser; each `python bench/...` script exists and its
--help names every flag the docs give it; each `docker`/`kubectl` line names files that exist and, where it runs a
lanebus verb, flags that parse. Slow tier: each page's commands run in order, as a user pastes them, from a
scratch folder beside the checkout, at the smallest size that shows they work (`lanebus` and `python` are
wrapped to add small-size flags: later flags win; see _PRELUDE)."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lanebus.deploy.cli.commands import build_parser
from tests.helpers import ROOT, free_port

PAGES = [ROOT / "README.md", *sorted(p for p in (ROOT / "docs").glob("*.md") if p.name != "results.md")]
# set-up lines a reader runs once, which this suite's own environment already is
SET_UP = ("python3 -m venv", "python -m venv", ". .venv/bin/activate", "source .venv/bin/activate", "pip install",
          "python -m pip install", "git clone", "cd ")
SUITE = ("python -m pytest",)  # the suite itself: what these lines run is this run
STATIC_ONLY = ("docker", "kubectl")  # checked for the files and flags they name: they need a daemon or a cluster


def _blocks(page: Path) -> list[tuple[int, str, list[str]]]:
    """(first line, language, lines) of each ```bash and ```python block."""
    out, current = [], None
    for number, line in enumerate(page.read_text().splitlines(), 1):
        fence = line.strip()
        if current is None and fence in ("```bash", "```python"):
            current = (number + 1, fence[3:], [])
        elif current is not None and fence.startswith("```"):
            out.append(current)
            current = None
        elif current is not None:
            current[2].append(line)
    return out


def commands_of(body: list[str], first: int) -> list[tuple[int, str]]:
    out, pending, start = [], "", first
    for number, line in enumerate(body, first):
        text = line.strip()
        if not pending and (not text or text.startswith("#")):
            continue
        if not pending:
            start = number
        if text.endswith("\\"):
            pending += text[:-1] + " "
            continue
        out.append((start, pending + text))
        pending = ""
    return out


def commands(page: Path) -> list[tuple[int, str]]:
    """(line number, command) of every command in the page's ```bash blocks, continuations joined."""
    return [c for first, lang, body in _blocks(page) if lang == "bash" for c in commands_of(body, first)]


ALL = [(page, number, cmd) for page in PAGES for number, cmd in commands(page)]
IDS = [f"{p.relative_to(ROOT)}:{n}" for p, n, _ in ALL]


def _kind(cmd: str) -> str:
    if cmd.startswith(SET_UP):
        return "set-up"
    if cmd.startswith(SUITE):
        return "suite"
    first = shlex.split(cmd, comments=True)[0] if shlex.split(cmd, comments=True) else ""
    if first in STATIC_ONLY:
        return "static"
    return "run"


def _lanebus_argv(cmd: str) -> list[list[str]]:
    """Every `lanebus ...` argument list on the line (a pipeline or `&&` may hold several)."""
    words = shlex.split(cmd, comments=True)
    out, current = [], None
    for w in words:
        if w in ("|", "&&", "||", ";", "&"):
            current = None
        elif w == "lanebus":
            current = []
            out.append(current)
        elif current is not None:
            current.append(w)
    return out


def test_the_docs_show_commands_and_every_page_is_reached_from_the_readme():
    assert len(ALL) >= 30 and all(_kind(c) for _, _, c in ALL)
    readme = (ROOT / "README.md").read_text()
    unlinked = [p.name for p in PAGES[1:] if f"docs/{p.name}" not in readme]
    assert unlinked == [], f"README.md links to no docs/{unlinked}"


@pytest.mark.parametrize("page, number, cmd", ALL, ids=IDS)
def test_every_lanebus_command_parses(page, number, cmd):
    parser = build_parser()
    for argv in _lanebus_argv(cmd):
        try:
            parser.parse_args(argv)
        except SystemExit as exc:
            assert exc.code == 0, f"{page.name}:{number}: `lanebus {' '.join(argv)}` does not parse"


def _bench_flags() -> dict[str, set[str]]:
    flags: dict[str, set[str]] = {}
    for _, _, cmd in ALL:
        words = shlex.split(cmd, comments=True)
        for i, w in enumerate(words[:-1]):
            if w in ("python", "python3") and words[i + 1].startswith("bench/"):
                flags.setdefault(words[i + 1], set()).update(
                    x.split("=")[0] for x in words[i + 2:] if x.startswith("--"))
    return flags


@pytest.mark.parametrize("script, flags", sorted(_bench_flags().items()))
def test_every_bench_script_the_docs_run_exists_and_takes_its_flags(script, flags):
    assert (ROOT / script).is_file(), script
    res = subprocess.run([sys.executable, script, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    missing = [f for f in flags if not re.search(rf"(^|\s|\[){re.escape(f)}\b", res.stdout)]
    assert missing == [], f"{script} --help does not know {missing}"


@pytest.mark.parametrize("page, number, cmd", [a for a in ALL if _kind(a[2]) == "static"],
                         ids=[i for i, a in zip(IDS, ALL) if _kind(a[2]) == "static"])
def test_docker_and_kubectl_lines_name_files_that_exist_and_verbs_that_parse(page, number, cmd):
    words = shlex.split(cmd, comments=True)
    paths = [w.split("=", 1)[-1] for w in words if re.match(r"^(--[\w-]+=)?(deploy|docs|bench|tests)/", w)]
    missing = [p for p in paths if not (ROOT / p.rstrip("/")).exists()]
    assert missing == [], f"{page.name}:{number}: {missing} do not exist"
    if words[:2] == ["docker", "run"]:  # docker run [options] IMAGE VERB ...: the verb's flags parse
        image = next(i for i, w in enumerate(words) if w.startswith("lanebus:"))
        if len(words) > image + 1:
            try:
                build_parser().parse_args(words[image + 1:])
            except SystemExit as exc:
                assert exc.code == 0, f"{page.name}:{number}: the container's lanebus arguments do not parse"


# ---- Slow tier: the pages' commands, run ----------------------------------------------------------------------
# Small sizes, appended after the doc's own flags (the last of a flag wins), and every endpoint this test's own
# loopback port. Each ```bash block is one recipe: what a reader leaves running in another terminal (a router, a
# recorder or actor started by hand, a coordinator without local actors, the Foxglove bridge, a live
# `lanebus tensorboard`) runs in the background until the block's last command is done (a coordinator's run until
# its budget), and is then stopped (Ctrl-C).
_PRELUDE = r"""
set -euo pipefail
EP="tcp/127.0.0.1:$LANEBUS_TEST_PORT"
BG=(); BG_RUNS=()
_has() { local f=$1; shift; [[ " $* " == *" $f "* || " $* " == *" $f="* ]]; }
_bus() { if _has --bus.connect "$@" || _has --bus.listen "$@"; then :; else echo --bus.listen "$EP" --bus.connect "$EP"; fi; }
_connect() { _has --bus.connect "$@" || echo --bus.connect "$EP"; }
_bg() { "$@" & BG+=($!); }
lanebus() {
  local verb=$1
  case "$verb" in
    train)
      local size=(--steps 300 --eval.episodes 2 --eval.select-every 0 --eval.planner false)
      _has --actors "$@" || _has --cores "$@" || size+=(--actors 1)
      _has --resume "$@" && size=(--steps 600)
      if [[ -n "${WATCHED:-}" ]]; then  # "terminal 1" of a block that watches it: up until the block ends (Ctrl-C)
        _bg command lanebus "$@" --steps 1000000 --eval.episodes 2 --eval.select-every 0 --quiet $(_bus "$@")
      elif _has --roles "$@" && [[ " $* " != *actors* ]]; then
        timeout 300 "$(type -P lanebus)" "$@" "${size[@]}" --quiet $(_bus "$@") & BG_RUNS+=($!)
      else command lanebus "$@" "${size[@]}" --quiet $(_bus "$@"); fi ;;
    collect) command lanebus "$@" --steps 200 --quiet $(_bus "$@") ;;
    eval) command lanebus "$@" --eval.episodes 2 --eval.planner false ;;
    learn) command lanebus "$@" --offline.updates 200 --eval.episodes 2 --eval.planner false --quiet ;;
    router) _has --bus.listen "$@" || set -- "$@" --bus.listen "$EP"; _bg command lanebus "$@"; sleep 3 ;;
    record) _bg command lanebus "$@" $(_connect "$@"); sleep 3 ;;
    actor) _bg command lanebus "$@" $(_connect "$@") ;;
    foxglove) [[ -n "${WATCHED:-}" && -z "${LOOKED:-}" ]] && { sleep 6; LOOKED=1; }
              _bg command lanebus "$@" --port 0 $(_connect "$@"); sleep 3 ;;
    monitor) [[ -n "${WATCHED:-}" && -z "${LOOKED:-}" ]] && { sleep 6; LOOKED=1; }
             command lanebus "$@" --once 2 $(_connect "$@") ;;
    tensorboard) if _has --run "$@"; then  # live: like the bridge, up until the block ends (Ctrl-C)
                   [[ -n "${WATCHED:-}" && -z "${LOOKED:-}" ]] && { sleep 6; LOOKED=1; }
                   _bg command lanebus "$@" $(_connect "$@"); sleep 3
                 else command lanebus "$@"; fi ;;
    replay) command lanebus "$@" $(_connect "$@") ;;
    *) command lanebus "$@" ;;
  esac
}
python() {
  case "${1:-}" in
    bench/*) local script=$1; shift; command python "$script" "$@" $(bench_size "$script") ;;
    *) command python "$@" ;;
  esac
}
bench_size() {
  case "$1" in
    bench/env_speed.py) echo --repeats 1 --episodes 1 ;;
    bench/actor_efficiency.py) echo --actors-list 1 --repeats 1 --seconds 2 --steps-per-actor 200 ;;
    bench/learner_throughput.py) echo --updates 100 --repeats 1 --seconds 2 --actors 1 ;;
    bench/piece_cost.py) echo --calls 200 --repeats 1 ;;
    bench/policy_forward.py) echo --calls 100 --repeats 1 --env-steps 50 ;;
    bench/broadcast_latency.py) echo --actors-list 2 --steps 1000 ;;
    bench/sb3_side_by_side.py) echo --steps 300 --episodes 2 --actors 1 ;;
    bench/lane_switch_figures.py) echo -- --steps 300 --eval.episodes 2 --eval.select-every 0 --eval.planner false ;;
    bench/lane_share.py|bench/best_vs_last.py) echo --episodes 2 ;;
    bench/planner_room.py) echo --seeds 1 --horizon 1 --processes 1 -- --env.duration 3 ;;
    bench/task_room.py) echo --only default --seeds 1 --horizon 1 --processes 1 ;;
    bench/references.py) echo --check ;;
    bench/learning.py) echo --steps 300 --eval.episodes 2 --eval.select-every 0 --eval.planner false --actors 1 ;;  # after its --
    bench/report.py) echo --quick ;;
  esac
}
_end_block() {
  for p in "${BG_RUNS[@]}"; do wait "$p"; done   # runs whose roles were started by hand end at their budget
  for p in "${BG[@]}"; do kill -INT "$p" 2>/dev/null || true; done
  for p in "${BG[@]}"; do wait "$p" 2>/dev/null || true; done
  BG=(); BG_RUNS=()
}
trap '_end_block' EXIT
"""
# A page whose commands need what another page's commands make: the secrets recipe of deploying.md for mTLS.
_NEEDS = {"multi-host.md": ("deploying.md", "mkdir -p secrets")}


def _endpoints(cmd: str) -> str:
    return re.sub(r"\b(tcp|tls|quic)/[\w.\[\]:-]+:\d+", r"\1/127.0.0.1:$LANEBUS_TEST_PORT", cmd)


_NETNS = ["unshare", "-rn", "sh", "-c", 'ip link set lo up && exec "$@"', "sh"]


def _netns() -> list[str]:
    """A page's commands in a network namespace of their own (loopback only) where this machine allows one, so
    that two pages run side by side never meet on a port their commands leave at its default; else nothing."""
    usable = shutil.which("unshare") and subprocess.run([*_NETNS, "true"], capture_output=True).returncode == 0
    return _NETNS if usable else []


def _script(page: Path) -> str:
    lines = [_PRELUDE]
    if page.name in _NEEDS:
        other, first = _NEEDS[page.name]
        (block,) = [b for b in _blocks(ROOT / "docs" / other) if b[2] and b[2][0].strip() == first]
        lines += block[2]
    for number, language, body in _blocks(page):
        if language == "python":
            lines += [f"echo '>>> {page.name}:{number}' >&2", "command python - <<'PYTHON_BLOCK'", *body, "PYTHON_BLOCK"]
            continue
        # a run in a block that also watches it plays "terminal 1": it goes on while the monitor looks at it
        watched = any(re.match(r"lanebus (monitor|foxglove|tensorboard --run)", c) for _, c in commands_of(body, number))
        lines.append(f"WATCHED={'1' if watched else ''}; LOOKED=")
        for n, cmd in commands_of(body, number):
            if _kind(cmd) == "run":
                lines += [f"echo \">>> {page.name}:{n} at $SECONDS s\" >&2", _endpoints(cmd)]
        lines.append("_end_block")
    return "\n".join(lines) + "\n"


def _runnable(page: Path) -> bool:
    return any(lang == "python" or any(_kind(c) == "run" for _, c in commands_of(body, n))
               for n, lang, body in _blocks(page))


@pytest.mark.parametrize("page", [p for p in PAGES if _runnable(p)], ids=lambda p: str(p.relative_to(ROOT)))
def test_each_pages_commands_run_in_order(page, tmp_path):
    work = tmp_path / "work"  # the checkout's files a command names, never its runs/ or docs/figures
    work.mkdir()
    for name in ("deploy", "bench", "pyproject.toml", "README.md"):
        (work / name).symlink_to(ROOT / name)
    (work / "docs" / "figures").mkdir(parents=True)
    env = {**os.environ, "LANEBUS_TEST_PORT": str(free_port()), "COLUMNS": "120"}
    res = subprocess.run([*_netns(), "bash", "-c", _script(page)], cwd=work, capture_output=True, text=True, timeout=900, env=env)
    last = res.stderr.rfind(">>> ")
    assert res.returncode == 0, f"exit {res.returncode} after {res.stderr[last:][:3000] if last >= 0 else page.name}"
