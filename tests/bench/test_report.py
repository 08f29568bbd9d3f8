"""bench/report.py, the generated results page: run at its tiny size into tmp_path, as a user runs it.

The tiny size is seconds-long runs (its figures mean nothing); what is checked is what a reader of
docs/results.md relies on: the header names the command, the commit, the date and the machine; every section
is there; every row holds a figure parsed from a real run or says plainly why not ("failed: ...",
"not measured: ..."); the pictures exist and are PNGs; and a benchmark that fails leaves its rows saying so
with its command, the page still written and the exit code 1. It starts training runs (the default run,
several benchmarks), so it is a slow-tier test.
"""

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

from tests.helpers import load_bench

ROOT = Path(__file__).resolve().parents[2]
SECTIONS = ("## Learning", "## Speed", "## What a default run prints", "## Test suite")
# the stages this test runs for real: the default run and its pictures, one in-process bench, one bench of processes
ONLY = ("task-room", "default-run", "curves", "driving", "env-speed", "ingest")  # seeds, band: below


def _report(monkeypatch):
    return load_bench("report", monkeypatch)


def _rows(page: str, section: str) -> list[list[str]]:
    """The table rows (cells) of one section, header and rule left out."""
    body = page.split(section, 1)[1].split("\n## ", 1)[0]
    rows = [re.split(r"(?<!\\)\|", line.strip())[1:-1] for line in body.splitlines() if line.startswith("| ")]
    return [[c.strip() for c in r] for r in rows if r and r[0].strip() != "what"]


def test_tiny_report_names_its_run_and_gives_every_row_a_figure_or_a_reason(tmp_path):
    out = tmp_path / "docs" / "results.md"
    cmd = [sys.executable, "bench/report.py", "--size", "tiny", "--only", *ONLY, "--out", str(out),
           "--work", str(tmp_path / "work")]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    page = out.read_text()
    head = page.split("\n## ", 1)[0]

    # the header: command as typed, commit, UTC date, machine and load, the generated-page warning, the size
    assert f"--size tiny --only {' '.join(ONLY)}" in head and "bench/report.py" in head
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    assert f"- commit: {commit.strip()}" in head
    assert re.search(r"- date: \d{4}-\d\d-\d\d \d\d:\d\d UTC", head)
    assert re.search(r"- machine: .+, \d+ cores, [\d.]+ GiB memory; load average [\d.]+, [\d.]+, [\d.]+", head)
    assert "do not edit it by hand" in head and "tiny run" in head
    assert head.splitlines()[:3][2].startswith("- command: `")  # the command is among the first lines
    for section in SECTIONS:
        assert f"\n{section}\n" in page, section

    # every row: a figure from a run, or an explicit reason; never an empty cell or a placeholder
    learning, speed, suite = (_rows(page, s) for s in ("## Learning", "## Speed", "## Test suite"))
    for what, figure, goal, met, command in learning + speed + suite:
        assert figure and goal and met and command.startswith("`"), (what, figure)
        reason = figure.startswith(("failed:", "not measured"))
        assert reason or re.search(r"\d", figure), (what, figure)
        assert (met in ("failed", "not measured")) == reason and met in ("yes", "no", "—", "failed", "not measured")
    ran = [r for r in learning + speed if not r[1].startswith(("failed:", "not measured"))]
    assert not [r for r in learning + speed if r[1].startswith("failed:")], "a stage failed:\n" + res.stderr[-4000:]

    # the default run's rows: its greedy policy and the references on the same seeds, the paired differences
    # (against always-stay, the expert and the best rule)
    by_what = {r[0].split(",")[0]: r for r in learning}
    for name in ("dqn (greedy)", "always-stay", "expert", "farthest-gap", "guard-decides", "random"):
        assert re.match(r"-?\d+\.\d\d ± \d+\.\d\d;", by_what[name][1]), by_what[name]
    paired = [r for r in learning if "paired seed by seed" in r[0]]
    difference = r"[-+]\d+\.\d\d ± \d+\.\d\d"
    assert len(paired) == 3 and all(re.match(difference + r" \((beats|ties|below)\)", r[1]) for r in paired)
    assert by_what["CartPole-v1 DQN"][1].startswith("not measured in this report (`--only")  # left out here
    # the planner among the references, the room on the default task, the runs over training seeds
    assert re.match(r"-?\d+\.\d\d ± \d+\.\d\d;", by_what["planner"][1]), by_what["planner"]
    assert re.match(r"-?\d+% \(the best rule's", next(r for r in learning if r[0].startswith("share of the way"))[1])
    (room,) = [r for r in learning if r[0].startswith("room on task default")]
    assert re.match(difference + r" \(planner ", room[1]) and room[2].startswith("≥ +1.5")

    # the speed rows this test ran: figures from the benches' own output
    fast = next(r for r in ran if r[0].startswith("fast ÷ stock"))
    assert re.match(r"\d+\.\d\d× \(", fast[1]) and fast[4] == "`python bench/env_speed.py --repeats 1 --episodes 1`"
    assert re.match(r"[\d,]+; nothing lost: (yes|no)", next(r for r in ran if r[0].startswith("transitions/s"))[1])
    updates = next(r for r in speed if r[0].startswith("DQN updates/s"))
    if importlib.util.find_spec("stable_baselines3") is None:
        assert updates[1].startswith("not measured: stable-baselines3 not installed")
    assert all(r[1] == "not measured in this report (run with --suite)" for r in suite) and len(suite) == 2

    # what the default run printed, verbatim, and the pictures
    printed = page.split("## What a default run prints", 1)[1].split("```text\n", 1)[1].split("\n```", 1)[0]
    assert printed.startswith("lanebus: run 'report-default'") and "evaluation over 2 fixed seeds" in printed
    assert re.search(r"dqn \(greedy\) vs always-stay: " + difference + r" \(paired s.e., seed by seed\)", printed)
    for name in ("results_curves.png", "results_driving.png"):
        assert f"](figures/{name})" in page
        assert (out.parent / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_failing_benchmark_leaves_its_rows_failed_with_its_command_and_exit_code_1(tmp_path, monkeypatch):
    report = _report(monkeypatch)
    monkeypatch.setitem(report.BUDGETS["env-speed"], "tiny", ["--repeats", "0"])  # env_speed.py refuses it
    out = tmp_path / "results.md"
    rc = report.main(["--size", "tiny", "--only", "env-speed", "--out", str(out), "--work", str(tmp_path / "work")])
    assert rc == 1
    rows = [r for r in _rows(out.read_text(), "## Speed") if r[4] == "`python bench/env_speed.py --repeats 0`"]
    assert len(rows) == 3
    for what, figure, goal, met, command in rows:
        assert met == "failed" and figure.startswith("failed: exit code 2:") and "--repeats" in figure, figure


def test_the_seeds_rows_read_bench_learnings_report(tmp_path, monkeypatch):
    """The seeds stage's rows from a learning.json as bench/learning.py writes it (its own slow test runs it)."""
    _report(monkeypatch)  # puts bench/ on sys.path for its parts
    from report_core import Result
    from report_parse import parse_seeds

    (tmp_path / "learning").mkdir()
    trained = {"policy": "dqn (greedy)", "mean_return": 31.2, "ci": [30.9, 31.5], "iqm": 31.4, "iqm_ci": [31.0, 31.7],
               "crash_rate": 0.004, "share": 0.82}
    against = {"best_rule": "guard-decides", "best_rule_return": 31.64, "per_seed": [{}] * 5, "beats": 4,
               "mean_difference": 0.21, "ci": [0.05, 0.4]}
    (tmp_path / "learning" / "learning.json").write_text(json.dumps(
        {"seeds": [0, 1, 2, 3, 4], "episodes": 100, "policies": [trained], "against_best_rule": against}))
    rows = parse_seeds(Result(rc=0, seconds=1.0, stdout="", stderr="", log=tmp_path / "log"), {"work": tmp_path, "shown": {"seeds": "cmd"}})
    assert rows[0].what.startswith("dqn (greedy) over 5 training seeds 0–4")
    assert rows[0].figure == "31.20 [30.90, 31.50]; IQM 31.40 [31.00, 31.70]; crash rate 0.4%; share 82%"
    assert rows[1].figure.startswith("4 of 5; mean difference +0.21 [+0.05, +0.40]") and rows[1].met == "yes"
