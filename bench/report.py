"""The project's current figures in one page: runs the learning references and the benchmarks, rewrites docs/results.md.

One command measures every figure the README reports, each beside its goal, and writes them into one
generated page (``--out``, default docs/results.md) with the pictures beside it (docs/figures/results_*.png):

- **Learning**: the default ``lanebus train`` (DQN on lanebus/LaneSwitch-v0 at its default budget), its
  greedy policy beside always-stay, the expert and random on the default evaluation seeds (mean ± s.e., the
  paired differences, crashes, speed), its learning curve (``lanebus plot``) and frames of its greedy policy
  driving (``lanebus eval --video``); a CartPole DQN run (deploy/configs/cartpole_dqn.toml) as the fast sanity line.
- **Speed**: bench/env_speed.py (fast simulator ÷ stock), bench/learner_throughput.py (DQN updates/s ÷
  stable-baselines3's when it is installed; transitions/s taken in), bench/actor_efficiency.py,
  bench/broadcast_latency.py and bench/sb3_side_by_side.py (when stable-baselines3 is installed).
- **What a default run prints**: the default run's own output, verbatim.
- **Test suite**: the time of ``python -m pytest -m "not slow"`` and ``python -m pytest``, only with ``--suite``.

Every figure is parsed from the tool's own output (summary.json of a run folder, a bench's JSON, a bench's
printed summary), never typed in. A stage that fails leaves its rows saying "failed" with its command, the
report goes on, and the exit code is 1 at the end. Each command runs in a network namespace of its own
(``unshare -rn``, loopback only) where the machine allows it, so another run on this machine's port 7450
cannot collide with the report's; the commands shown are what measures each figure alone. Run folders and
logs go to ``--work`` (default runs/report/<UTC time>/).

    python bench/report.py                  # full size: each bench's defaults, the default run's budget (~30-40 min)
    python bench/report.py --quick          # every budget shrunk: about 10 minutes on 2 cores
    python bench/report.py --suite          # and the test suite's two timings (25-45 minutes more)
    python bench/report.py --quick --only learning --out /tmp/results.md   # some stages; the rest say "not measured"
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIZES = ("full", "quick", "tiny")  # tiny: only for tests/bench/test_report.py (seconds-long runs, figures meaningless)
SB3_MISSING = "not measured: stable-baselines3 not installed (`pip install -e '.[bench]'`)"
NO_SUITE = "not measured in this report (run with --suite)"
FAILED = "failed"


# ---- rows, stages, results ------------------------------------------------------------------------------------
@dataclass
class Row:
    what: str
    figure: str
    goal: str
    met: str  # "yes", "no", "—" (no goal), "failed", "not measured"
    command: str


@dataclass
class Result:
    """What one stage's command did."""

    rc: int | None  # None: it ran past its timeout
    seconds: float
    stdout: str
    stderr: str
    log: Path


class StageError(Exception):
    """A stage that cannot give its figures (a failed command, output without the figure); the message says why."""


@dataclass
class Stage:
    key: str
    section: str  # "learning", "pictures", "speed", "suite"
    title: str  # for progress lines
    shown: str  # the command that measures it alone, as typed
    expected: list[tuple[str, str]]  # (what, goal) of its rows: what a failed or skipped stage's rows say
    argv: Callable[[dict], list[str]]  # the command to run, built when its turn comes (it may need an earlier stage's run)
    parse: Callable[[Result, dict], list[Row]]
    timeout: float = 3600.0
    netns: bool = True
    skip: str = ""  # non-empty: not measured, and why
    rows: list[Row] = field(default_factory=list)
    result: Result | None = None
    error: str = ""


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _code(cmd: str) -> str:
    return f"`{cmd}`" if cmd else ""


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def _yes(ok: bool) -> str:
    return "yes" if ok else "no"


# ---- running commands -------------------------------------------------------------------------------------------
def netns_prefix() -> list[str]:
    """``unshare -rn`` with loopback up, where this machine allows it, else nothing (the run shares its ports)."""
    if not shutil.which("unshare") or not shutil.which("ip"):
        return []
    prefix = ["unshare", "-rn", "sh", "-c", 'ip link set lo up && exec "$@"', "sh"]
    try:
        ok = subprocess.run([*prefix, "true"], capture_output=True, timeout=20).returncode == 0
    except (OSError, subprocess.SubprocessError):
        ok = False
    return prefix if ok else []


def run_command(argv: list[str], log: Path, timeout: float, env: dict, progress: Callable[[str], None]) -> Result:
    """Runs ``argv`` in the repository root, its stdout and stderr into ``log``.out / .err; kills its process
    group past ``timeout`` seconds (rc None)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    out_path, err_path = log.with_suffix(".out"), log.with_suffix(".err")
    start = time.monotonic()
    with open(out_path, "w") as out, open(err_path, "w") as err:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True)
        rc: int | None = None
        next_note = 120.0
        while True:
            try:
                rc = proc.wait(timeout=5.0)
                break
            except subprocess.TimeoutExpired:
                spent = time.monotonic() - start
                if spent > timeout:
                    os.killpg(proc.pid, 15)
                    try:
                        proc.wait(timeout=20)
                    except subprocess.TimeoutExpired:
                        os.killpg(proc.pid, 9)
                        proc.wait()
                    rc = None
                    break
                if spent > next_note:
                    progress(f"    ... still running ({_duration(spent)})")
                    next_note += 120.0
    return Result(rc, time.monotonic() - start, out_path.read_text(errors="replace"),
                  err_path.read_text(errors="replace"), log)


def _why(res: Result, timeout: float) -> str:
    if res.rc is None:
        return f"ran past its {_duration(timeout)} timeout"
    tail = [line.strip() for line in re.split(r"[\r\n]+", res.stderr) if line.strip()]
    last = tail[-1][:200] if tail else "no output on stderr"
    return f"exit code {res.rc}: {last}"


# ---- the learning runs ------------------------------------------------------------------------------------------
def _run_dir(out: Path, run: str) -> Path:
    found = sorted(out.glob(f"{run}-*/summary.json"))
    if not found:
        raise StageError(f"no {run}-*/summary.json under {out}")
    return found[-1].parent


def _fmt_ret(r: dict) -> str:
    return f"{r['mean_return']:.2f} ± {r['stderr_return']:.2f}"


def parse_default_run(res: Result, ctx: dict) -> list[Row]:
    from lanebus.actors.evaluation.evaluate import EvalResult, compare

    run_dir = _run_dir(ctx["runs"], "report-default")
    ctx["default_run_dir"] = run_dir
    summary = json.loads((run_dir / "summary.json").read_text())
    config = json.loads((run_dir / "config.json").read_text())
    by = {r["policy"]: r for r in summary["eval"]}
    greedy_name = next(p for p in by if p.endswith("(greedy)"))
    greedy, stay = by[greedy_name], by["always-stay"]
    n = greedy["episodes"]
    steps = int(summary["learner"]["learner/env_steps"])
    cmd = ctx["shown"]["default-run"]
    seeds = f"{n} seeds {config['eval']['seed']}–{config['eval']['seed'] + n - 1}"
    budget = f"budget {config['steps']} env steps, {config['actors']} actors"
    rows = [Row(f"{greedy_name}, greedy return on {seeds} ({budget})",
                f"{_fmt_ret(greedy)}; crashed in {round(greedy['crash_rate'] * n)} of {n}; "
                f"{greedy['mean_speed']:.2f} m/s; {greedy['lane_changes']:.1f} lane changes",
                "beats always-stay (rows below)", "—", cmd)]
    for name in ("always-stay", "expert", "random"):
        if name in by:
            r = by[name]
            rows.append(Row(f"{name}, same seeds", f"{_fmt_ret(r)}; crashed in {round(r['crash_rate'] * n)} of {n}; "
                            f"{r['mean_speed']:.2f} m/s", "— (reference)", "—", cmd))
    a, b = EvalResult(**greedy), EvalResult(**stay)
    diff, se, verdict = compare(a, b)
    rows.append(Row(f"{greedy_name} − always-stay, paired seed by seed", f"{diff:+.2f} ± {se:.2f} ({verdict})",
                    "beats by > 1 return point and > 2 paired s.e. (the learning test)",
                    _yes(verdict == "beats" and diff > 1.0), cmd))
    if "expert" in by:
        diff, se, verdict = compare(a, EvalResult(**by["expert"]))
        rows.append(Row(f"{greedy_name} − expert, paired seed by seed", f"{diff:+.2f} ± {se:.2f} ({verdict})",
                        "≥ −1 (README: a default run ends about half a point below the expert)",
                        _yes(diff >= -1.0), cmd))
    crashes = round(greedy["crash_rate"] * n)
    rows.append(Row(f"{greedy_name} crash rate", f"{greedy['crash_rate']:.2%} ({crashes} of {n})",
                    "≤ 2% (the learning test)", _yes(greedy["crash_rate"] <= 0.02), cmd))
    dv = greedy["mean_speed"] - stay["mean_speed"]
    rows.append(Row(f"{greedy_name} speed − always-stay's", f"{dv:+.2f} m/s", "> +1 m/s (the learning test)",
                    _yes(dv > 1.0), cmd))
    rows.append(Row("training time; the whole command",
                    f"{summary['train_seconds']:.0f} s for {steps} env steps "
                    f"({summary['learner'].get('learner/steps_per_s', 0):.0f} env steps/s); {_duration(res.seconds)} "
                    "with the evaluation", "— (README: 122–142 s of training on a quiet hour)", "—", cmd))
    return rows


def parse_cartpole(res: Result, ctx: dict) -> list[Row]:
    run_dir = _run_dir(ctx["runs"], "report-cartpole")
    summary = json.loads((run_dir / "summary.json").read_text())
    greedy = next(r for r in summary["eval"] if r["policy"].endswith("(greedy)"))
    steps = int(summary["learner"]["learner/env_steps"])
    return [Row(f"CartPole-v1 DQN, greedy return on {greedy['episodes']} seeds", f"{_fmt_ret(greedy)} "
                f"({steps} env steps, {summary['train_seconds']:.0f} s of training)",
                "≥ 400 (the learning test; 500 is the cap)", _yes(greedy["mean_return"] >= 400),
                ctx["shown"]["cartpole"])]


def parse_curves(res: Result, ctx: dict) -> list[Row]:
    path = ctx["figures"] / "results_curves.png"
    if not path.is_file() or path.stat().st_size == 0:
        raise StageError(f"lanebus plot wrote no {path}")
    ctx["images"]["curves"] = path
    return []


def parse_driving(res: Result, ctx: dict) -> list[Row]:
    from PIL import Image

    gif = ctx["work"] / "driving.gif"
    if not gif.is_file():
        raise StageError(f"lanebus eval --video wrote no {gif}")
    m = re.search(r"video: .*\((\d+) frames, (\d+) steps, return ([-\d.]+)\)", res.stdout + res.stderr)
    with Image.open(gif) as im:
        n = im.n_frames
        picks = sorted({0, n // 3, 2 * n // 3, n - 1})
        frames = []
        for i in picks:
            im.seek(i)
            frames.append(im.convert("RGB"))
    w, h = frames[0].size
    gap = 6
    strip = Image.new("RGB", (w, len(frames) * h + (len(frames) - 1) * gap), "white")
    for k, frame in enumerate(frames):
        strip.paste(frame, (0, k * (h + gap)))
    path = ctx["figures"] / "results_driving.png"
    strip.save(path)
    ctx["images"]["driving"] = path
    ctx["driving_note"] = (f"frames {', '.join(str(i + 1) for i in picks)} of {n}" +
                           (f"; the episode: {m.group(2)} steps, return {m.group(3)}" if m else ""))
    return []


# ---- the speed benches ------------------------------------------------------------------------------------------
def parse_env_speed(res: Result, ctx: dict) -> list[Row]:
    med = {s: float(v) for s, v in re.findall(r"^(stock|fast)\s*: median\s+([\d.]+) steps/s", res.stdout, re.M)}
    m = re.search(r"ratio fast/stock: median ([\d.]+)x, min ([\d.]+)x, max ([\d.]+)x", res.stdout)
    if len(med) != 2 or not m:
        raise StageError("bench/env_speed.py printed no medians")
    ratio = float(m.group(1))
    cmd = ctx["shown"]["env-speed"]
    return [Row("env steps/s, lanebus's fast simulator (whole env.step)", f"{med['fast']:.1f}", "—", "—", cmd),
            Row("env steps/s, highway-env's stock code, the same episodes", f"{med['stock']:.1f}", "—", "—", cmd),
            Row("fast ÷ stock", f"{ratio:.2f}× ({m.group(2)}–{m.group(3)}×)", "≥ 2×", _yes(ratio >= 2.0), cmd)]


def parse_updates(res: Result, ctx: dict) -> list[Row]:
    data = json.loads((ctx["work"] / "learner_updates.json").read_text())["updates"]
    r = data["ratios"]["lanebus"]
    med = statistics.median(r)
    return [Row("DQN updates/s ÷ stable-baselines3's, one thread",
                f"{med:.2f} ({min(r):.2f}–{max(r):.2f}); lanebus {statistics.median(data['lanebus']):,.0f}/s, "
                f"SB3 {statistics.median(data['sb3']):,.0f}/s", "≥ 1.5", _yes(med >= 1.5), ctx["shown"]["updates"])]


def parse_ingest(res: Result, ctx: dict) -> list[Row]:
    data = json.loads((ctx["work"] / "learner_ingest.json").read_text())["ingest"]
    rate, lost = data["transitions_per_s"], not data["nothing_lost"]
    return [Row("transitions/s the learner takes in while it trains (2 synthetic actors)",
                f"{rate:,.0f}; nothing lost: {'no' if lost else 'yes'}", "≥ 100,000, nothing lost",
                _yes(rate >= 100_000 and not lost), ctx["shown"]["ingest"])]


def parse_efficiency(res: Result, ctx: dict) -> list[Row]:
    table = json.loads((ctx["work"] / "efficiency" / "actor_efficiency.json").read_text())
    rows = []
    for n in ctx["efficiency_ns"]:
        t = table[f"lanebus/{n}"]
        rate = statistics.median(x["steps_per_s"] for x in t["runs"])
        bare = statistics.median(x["steps_per_s"] for x in t["bare"])
        rs = t["ratios"]
        actors, bares = f"{n} actor{'s' if n > 1 else ''}", f"{n} bare env process{'es' if n > 1 else ''}"
        rows.append(Row(f"actor efficiency, {actors} ÷ {bares}",
                        f"{t['ratio_median']:.2f} ({min(rs):.2f}–{max(rs):.2f}); {rate:.1f} against {bare:.1f} "
                        f"env steps/s; by the cores' share {t['share_median']:.2f}", "≥ 0.9",
                        _yes(t["ratio_median"] >= 0.9), ctx["shown"]["actor-efficiency"]))
    return rows


def parse_broadcast(res: Result, ctx: dict) -> list[Row]:
    import numpy as np

    data = json.loads((ctx["work"] / "broadcast" / "broadcast_latency.json").read_text())
    rows = []
    for n in ctx["broadcast_ns"]:
        d = data[str(n)]
        if not d["applied"]:
            raise StageError(f"no weight loads measured with {n} actors")
        p50, p99 = np.percentile(d["applied"], 50), np.percentile(d["applied"], 99)
        every = (f"; in every actor {np.percentile(d['every'], 50):.1f} / {np.percentile(d['every'], 99):.1f} ms"
                 if d["every"] else "")
        rows.append(Row(f"weight broadcast, publish → applied, p50 / p99, {n} actors (CartPole)",
                        f"{p50:.1f} / {p99:.1f} ms over {len(d['applied'])} loads{every}", "p50 < 10 ms",
                        _yes(p50 < 10.0), ctx["shown"]["broadcast"]))
    return rows


def parse_sb3(res: Result, ctx: dict) -> list[Row]:
    data = json.loads((ctx["work"] / "sb3" / "sb3_side_by_side.json").read_text())
    ratio, diff, se = data["ratio"], data["return_difference"], data["return_difference_se"]
    steps = data["runs"][0]["sb3"]["steps"]
    return [Row(f"wall time to SB3's final return (DQN, {steps} env steps each)",
                f"{ratio:.2f} of SB3's training time; return lanebus − SB3 {diff:+.2f} ± {se:.2f}",
                "≤ 0.5 of its time, return not below (> −2 s.e.)", _yes(ratio <= 0.5 and diff > -2 * se),
                ctx["shown"]["sb3"])]


def parse_pytest(key: str) -> Callable[[Result, dict], list[Row]]:
    def parse(res: Result, ctx: dict) -> list[Row]:
        m = None
        for m in re.finditer(r"^=+ (.*?) in ([\d.]+)s(?: \([\d:]+\))? =+\s*$", res.stdout, re.M):
            pass
        if m is None:
            raise StageError("pytest printed no closing line")
        counts = m.group(1)
        ok = res.rc == 0 and " failed" not in counts and " error" not in counts
        if res.rc not in (0, 1):
            raise StageError(f"pytest exited {res.rc}: {counts}")
        return [Row(f"`{ctx['shown'][key]}`", f"{_duration(float(m.group(2)))} of pytest "
                    f"({_duration(res.seconds)} for the command): {counts}", "every test passes", _yes(ok),
                    ctx["shown"][key])]
    return parse


# ---- the stages at each size ----------------------------------------------------------------------------------
BUDGETS = {  # flags added to each command at each size; full: every bench's documented defaults
    "default-run": {"full": [], "quick": ["--steps", "4000", "--eval.episodes", "10"],
                    "tiny": ["--steps", "400", "--eval.episodes", "2", "--eval.select-episodes", "1"]},
    "cartpole": {"full": [], "quick": ["--steps", "15000", "--eval.episodes", "10"],
                 "tiny": ["--steps", "1500", "--eval.episodes", "2", "--eval.select-episodes", "1"]},
    "env-speed": {"full": [], "quick": ["--repeats", "2", "--episodes", "2"],
                  "tiny": ["--repeats", "1", "--episodes", "1"]},
    "updates": {"full": [], "quick": ["--updates", "500", "--repeats", "2"],
                "tiny": ["--updates", "100", "--repeats", "1"]},
    "ingest": {"full": [], "quick": ["--seconds", "8"], "tiny": ["--seconds", "3"]},
    "actor-efficiency": {"full": [], "quick": ["--repeats", "1", "--seconds", "5", "--steps-per-actor", "300"],
                         "tiny": ["--actors-list", "1", "--repeats", "1", "--seconds", "2",
                                  "--steps-per-actor", "300"]},
    "broadcast": {"full": [], "quick": ["--actors-list", "2", "--steps", "5000"],
                  "tiny": ["--actors-list", "2", "--steps", "1000"]},
    "sb3": {"full": [], "quick": ["--steps", "3000", "--episodes", "10"],
            "tiny": ["--steps", "1000", "--episodes", "2"]},
}
TIMEOUTS = {"full": 3600.0, "quick": 900.0, "tiny": 300.0}
SECTIONS = {"learning": ("default-run", "cartpole", "curves", "driving"),
            "speed": ("env-speed", "updates", "ingest", "actor-efficiency", "broadcast", "sb3"),
            "suite": ("suite-quick", "suite-all")}


def _flag_list(flags: list[str], name: str, default: list[int]) -> list[int]:
    if name in flags:
        i, out = flags.index(name) + 1, []
        while i < len(flags) and not flags[i].startswith("--"):
            out.append(int(flags[i]))
            i += 1
        return out
    return default


def build_stages(size: str, work: Path, figures: Path, suite: bool, sb3: bool) -> tuple[list[Stage], dict]:
    py = sys.executable
    cli = [py, "-m", "lanebus.deploy.cli"]
    runs = work / "runs"
    b = {k: v[size] for k, v in BUDGETS.items()}
    shown = {
        "default-run": shlex.join(["lanebus", "train", *b["default-run"]]),
        "cartpole": shlex.join(["lanebus", "train", "--config", "deploy/configs/cartpole_dqn.toml", *b["cartpole"]]),
        "curves": "lanebus plot RUN_DIR -o docs/figures/results_curves.png",
        "driving": "lanebus eval RUN_DIR/checkpoint.safetensors --video driving.gif --no-table",
        "env-speed": shlex.join(["python", "bench/env_speed.py", *b["env-speed"]]),
        "updates": shlex.join(["python", "bench/learner_throughput.py", "--part", "updates", *b["updates"]]),
        "ingest": shlex.join(["python", "bench/learner_throughput.py", "--part", "ingest", *b["ingest"]]),
        "actor-efficiency": shlex.join(["python", "bench/actor_efficiency.py", *b["actor-efficiency"]]),
        "broadcast": shlex.join(["python", "bench/broadcast_latency.py", *b["broadcast"]]),
        "sb3": shlex.join(["python", "bench/sb3_side_by_side.py", *b["sb3"]]),
        "suite-quick": 'python -m pytest -m "not slow"',
        "suite-all": "python -m pytest",
    }
    ctx: dict = {"work": work, "runs": runs, "figures": figures, "shown": shown, "images": {},
                 "efficiency_ns": _flag_list(b["actor-efficiency"], "--actors-list", [1, 2]),
                 "broadcast_ns": _flag_list(b["broadcast"], "--actors-list", [2, 8])}
    t = TIMEOUTS[size]

    def need_run(ctx: dict) -> Path:
        if "default_run_dir" not in ctx:
            raise StageError("the default run gave no run folder")
        return ctx["default_run_dir"]

    default_rows = [("dqn (greedy), greedy return", "beats always-stay (rows below)"),
                    ("always-stay, expert, random on the same seeds", "— (reference)"),
                    ("dqn (greedy) − always-stay, paired seed by seed",
                     "beats by > 1 return point and > 2 paired s.e. (the learning test)"),
                    ("dqn (greedy) − expert, paired seed by seed", "≥ −1"),
                    ("dqn (greedy) crash rate", "≤ 2% (the learning test)"),
                    ("dqn (greedy) speed − always-stay's", "> +1 m/s (the learning test)"),
                    ("training time; the whole command", "—")]
    stages = [
        Stage("default-run", "learning", "the default run (lanebus train)", shown["default-run"], default_rows,
              lambda c: [*cli, "train", "--run", "report-default", "--out", str(runs), *b["default-run"]],
              parse_default_run, timeout=t * 2),
        Stage("cartpole", "learning", "CartPole DQN (lanebus train --config deploy/configs/cartpole_dqn.toml)",
              shown["cartpole"], [("CartPole-v1 DQN, greedy return", "≥ 400 (the learning test; 500 is the cap)")],
              lambda c: [*cli, "train", "--config", str(ROOT / "deploy/configs/cartpole_dqn.toml"), "--run",
                         "report-cartpole", "--out", str(runs), *b["cartpole"]], parse_cartpole, timeout=t),
        Stage("curves", "pictures", "learning curves (lanebus plot)", shown["curves"],
              [("the default run's learning curves", "—")],
              lambda c: [*cli, "plot", str(need_run(c)), "-o", str(figures / "results_curves.png"), "--quiet"],
              parse_curves, timeout=600, netns=False),
        Stage("driving", "pictures", "frames of the greedy policy driving (lanebus eval --video)", shown["driving"],
              [("frames of the default run's greedy policy driving", "—")],
              lambda c: [*cli, "eval", str(need_run(c) / "checkpoint.safetensors"), "--video",
                         str(work / "driving.gif"), "--no-table", "--out", str(runs)],
              parse_driving, timeout=600, netns=False),
        Stage("env-speed", "speed", "env steps/s (bench/env_speed.py)", shown["env-speed"],
              [("env steps/s, lanebus's fast simulator (whole env.step)", "—"),
               ("env steps/s, highway-env's stock code, the same episodes", "—"), ("fast ÷ stock", "≥ 2×")],
              lambda c: [py, "bench/env_speed.py", *b["env-speed"]], parse_env_speed, timeout=t),
        Stage("updates", "speed", "DQN updates/s beside SB3 (bench/learner_throughput.py --part updates)",
              shown["updates"], [("DQN updates/s ÷ stable-baselines3's, one thread", "≥ 1.5")],
              lambda c: [py, "bench/learner_throughput.py", "--part", "updates", "--out",
                         str(work / "learner_updates.json"), *b["updates"]], parse_updates, timeout=t,
              skip="" if sb3 else SB3_MISSING),
        Stage("ingest", "speed", "transitions/s taken in (bench/learner_throughput.py --part ingest)",
              shown["ingest"], [("transitions/s the learner takes in while it trains", "≥ 100,000, nothing lost")],
              lambda c: [py, "bench/learner_throughput.py", "--part", "ingest", "--out",
                         str(work / "learner_ingest.json"), *b["ingest"]], parse_ingest, timeout=t),
        Stage("actor-efficiency", "speed", "actor efficiency (bench/actor_efficiency.py)", shown["actor-efficiency"],
              [(f"actor efficiency, {n} actor(s) ÷ {n} bare env process(es)", "≥ 0.9")
               for n in ctx["efficiency_ns"]],
              lambda c: [py, "bench/actor_efficiency.py", "--out", str(work / "efficiency"), *b["actor-efficiency"]],
              parse_efficiency, timeout=t * 2),
        Stage("broadcast", "speed", "weight broadcast latency (bench/broadcast_latency.py)", shown["broadcast"],
              [(f"weight broadcast, publish → applied, p50 / p99, {n} actors", "p50 < 10 ms")
               for n in ctx["broadcast_ns"]],
              lambda c: [py, "bench/broadcast_latency.py", "--out", str(work / "broadcast"), *b["broadcast"]],
              parse_broadcast, timeout=t),
        Stage("sb3", "speed", "lanebus beside SB3 (bench/sb3_side_by_side.py)", shown["sb3"],
              [("wall time to SB3's final return (DQN)", "≤ 0.5 of its time, return not below")],
              lambda c: [py, "bench/sb3_side_by_side.py", "--out", str(work / "sb3"), *b["sb3"]], parse_sb3,
              timeout=t * 2, skip="" if sb3 else SB3_MISSING),
        Stage("suite-quick", "suite", "the quick tier (python -m pytest -m 'not slow')", shown["suite-quick"],
              [(f"`{shown['suite-quick']}`", "every test passes")],
              lambda c: [py, "-m", "pytest", "-m", "not slow"], parse_pytest("suite-quick"), timeout=7200,
              netns=False, skip="" if suite else NO_SUITE),
        Stage("suite-all", "suite", "the whole suite (python -m pytest)", shown["suite-all"],
              [(f"`{shown['suite-all']}`", "every test passes")],
              lambda c: [py, "-m", "pytest"], parse_pytest("suite-all"), timeout=3 * 3600, netns=False,
              skip="" if suite else NO_SUITE),
    ]
    return stages, ctx


def select(stages: list[Stage], only: list[str] | None) -> None:
    """Marks every stage outside ``only`` (stage keys or section names) as not measured."""
    if not only:
        return
    keys = {k for name in only for k in SECTIONS.get(name, (name,))}
    unknown = keys - {s.key for s in stages}
    if unknown:
        raise SystemExit(f"--only: unknown stage or section {sorted(unknown)}; sections: {sorted(SECTIONS)}, "
                         f"stages: {[s.key for s in stages]}")
    for s in stages:
        if s.key not in keys and not s.skip:
            s.skip = f"not measured in this report (`--only {' '.join(only)}`)"


def run_stage(stage: Stage, ctx: dict, env: dict, netns: list[str], progress: Callable[[str], None]) -> None:
    """Runs one stage and fills its rows: parsed figures, or its expected rows saying why there are none."""
    def placeholder(figure: str, met: str) -> None:
        stage.rows = [Row(what, figure, goal, met, stage.shown) for what, goal in stage.expected]

    if stage.skip:
        placeholder(stage.skip, "not measured")
        return
    try:
        argv = stage.argv(ctx)
        res = run_command([*(netns if stage.netns else []), *argv], ctx["work"] / "logs" / stage.key,
                          stage.timeout, env, progress)
        stage.result = res
        if res.rc != 0 and not stage.key.startswith("suite-"):
            raise StageError(_why(res, stage.timeout))
        if res.rc is None:
            raise StageError(_why(res, stage.timeout))
        stage.rows = stage.parse(res, ctx)
    except Exception as e:  # noqa: BLE001 (a stage's failure is its rows' figure; the report goes on)
        what = str(e) if isinstance(e, StageError) else f"{type(e).__name__}: {e}"
        stage.error = f"{what}; log: {ctx['work'] / 'logs' / stage.key}.err"
        placeholder(f"{FAILED}: {stage.error}", FAILED)


# ---- the page -----------------------------------------------------------------------------------------------------
def machine() -> dict:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(re.search(r"MemTotal:\s+(\d+)", Path("/proc/meminfo").read_text()).group(1))
        mem = f"{kb / 2**20:.1f} GiB memory"
    except (OSError, AttributeError):
        pass
    return {"cpu": model, "cores": os.cpu_count(), "memory": mem, "host": platform.node()}


def git_state() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return head + (" + uncommitted changes" if dirty else "")


def _table(rows: list[Row]) -> list[str]:
    out = ["| what | figure | goal | met? | command that measures it alone |", "|---|---|---|---|---|"]
    out += [f"| {_cell(r.what)} | {_cell(r.figure)} | {_cell(r.goal)} | {_cell(r.met)} | {_cell(_code(r.command))} |"
            for r in rows]
    return out


def render(stages: list[Stage], ctx: dict, head: dict, out: Path) -> str:
    by = {s.key: s for s in stages}
    m = head["machine"]
    size_note = {"full": "full size: every benchmark's documented defaults and the default run's real budget",
                 "quick": "**quick run** (`--quick`): every budget shrunk (fewer steps, repeats and evaluation "
                          "episodes), so its figures are rougher than a full run's and budget-bound goals may "
                          "not be met; `python bench/report.py` gives the full size",
                 "tiny": "**tiny run** (`--size tiny`, the report's own test): seconds-long runs, the figures "
                         "mean nothing"}[head["size"]]
    lines = [
        "# Results",
        "",
        f"- command: `{head['command']}`",
        f"- commit: {head['commit']}",
        f"- date: {head['date']} UTC; the report took {_duration(head['seconds'])}",
        f"- machine: {m['cpu']}, {m['cores']} cores, {m['memory']}; load average {head['load_before']} "
        f"(1, 5, 15 min) just before the run, {head['load_after']} at its end",
        f"- size: {size_note}",
        "",
        "This page is generated by `bench/report.py`: do not edit it by hand, rerun the command above. "
        + ("Each training run and benchmark ran in a network namespace of its own (`unshare -rn`, loopback only), "
           "so that no other run on this machine could take its ports; the commands shown run the same outside one. "
           if head["netns"] else "The commands ran on this machine's own network (no `unshare -rn` here). ")
        + "Run folders and logs: `" + str(head["work"]) + "`.",
        "",
        "## Learning",
        "",
        "The default `lanebus train` (DQN on lanebus/LaneSwitch-v0, the lane-change guard on, checkpoint selection "
        "on) and its greedy policy beside the references on the same evaluation seeds (mean ± standard error; "
        "the differences are paired, seed by seed); CartPole DQN as the fast sanity line.",
        "",
        *_table(by["default-run"].rows + by["cartpole"].rows),
        "",
    ]
    rel = os.path.relpath(ctx["figures"], out.parent)
    for key, caption in (("curves", "The default run's learning curves (`lanebus plot`): return and crash rate of "
                                    "the behaviour policy, loss, env steps/s, policy lag"),
                         ("driving", "Its greedy policy driving (`lanebus eval --video`), frames from the start "
                                     "to the end of the first evaluation seed's episode")):
        s = by[key]
        if key in ctx["images"]:
            note = f" ({ctx['driving_note']})" if key == "driving" and ctx.get("driving_note") else ""
            lines += [f"{caption}{note}:", "", f"![{s.expected[0][0]}]({rel}/{ctx['images'][key].name})", ""]
        else:
            lines += [f"{caption}: {s.rows[0].figure if s.rows else 'not drawn'} (`{s.shown}`)", ""]
    lines += ["## Speed", "", *_table([r for k in SECTIONS["speed"] for r in by[k].rows]), "",
              "## What a default run prints", ""]
    d = by["default-run"]
    if d.result is not None and d.result.stdout.strip():
        lines += [f"`{d.shown}` printed (its stdout, verbatim; the progress bar went to stderr):", "", "```text",
                  d.result.stdout.rstrip("\n"), "```", ""]
    else:
        lines += [f"Nothing: the default run {d.rows[0].figure if d.rows else 'did not run'} (`{d.shown}`).", ""]
    lines += ["## Test suite", "", *_table(by["suite-quick"].rows + by["suite-all"].rows), "",
              "## How long each stage took", "", "| stage | wall time | exit code |", "|---|---|---|"]
    for s in stages:
        took = _duration(s.result.seconds) if s.result else "—"
        rc = "—" if s.result is None else ("timeout" if s.result.rc is None else str(s.result.rc))
        lines.append(f"| {_cell(s.title)} | {took} | {rc} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="every budget shrunk: about 10 minutes on 2 cores")
    parser.add_argument("--size", choices=SIZES, default=None,
                        help="full (default), quick (= --quick) or tiny (the report's own test: seconds-long runs)")
    parser.add_argument("--suite", action="store_true",
                        help='also time `python -m pytest -m "not slow"` and `python -m pytest` (many minutes)')
    parser.add_argument("--only", nargs="+", metavar="NAME",
                        help=f"run only these sections ({', '.join(SECTIONS)}) or stages; the others' rows say "
                             "not measured")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md",
                        help="the page to write (default: docs/results.md); its pictures go to figures/ beside it")
    parser.add_argument("--work", type=Path, default=None,
                        help="folder for run folders and logs (default: runs/report/<UTC time>)")
    args = parser.parse_args(argv)
    if args.quick and args.size not in (None, "quick"):
        parser.error("--quick and --size are one choice: give one of them")
    size = "quick" if args.quick else (args.size or "full")
    start_utc = dt.datetime.now(dt.timezone.utc)
    work = (args.work or ROOT / "runs" / "report" / start_utc.strftime("%Y%m%d-%H%M%S")).resolve()
    out = args.out.resolve()
    figures = out.parent / "figures"
    work.mkdir(parents=True, exist_ok=True)
    figures.mkdir(parents=True, exist_ok=True)
    import importlib.util

    sb3 = importlib.util.find_spec("stable_baselines3") is not None
    stages, ctx = build_stages(size, work, figures, args.suite, sb3)
    select(stages, args.only)
    creds = work / "credentials"
    creds.mkdir(mode=0o700, exist_ok=True)
    env = {**os.environ, "LANEBUS_CREDENTIALS_DIR": str(creds), "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    netns = netns_prefix()

    def progress(text: str) -> None:
        print(f"report: {text}", file=sys.stderr, flush=True)

    # as typed: the interpreter's own argv (python, the script, the flags); called in-process, the flags given
    command = shlex.join(sys.orig_argv if argv is None else ["python", "bench/report.py", *argv])
    load_before = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    commit = git_state()
    progress(f"{size} size, work folder {work}; load average {load_before}"
             + ("" if netns else "; no network namespace here, the runs share this machine's ports"))
    t0 = time.monotonic()
    todo = [s for s in stages if not s.skip]
    for s in stages:
        if s.skip:
            run_stage(s, ctx, env, netns, progress)
    for i, s in enumerate(todo, 1):
        progress(f"[{i}/{len(todo)}] {s.title}: {s.shown}")
        run_stage(s, ctx, env, netns, progress)
        took = _duration(s.result.seconds) if s.result else "0 s"
        progress(f"[{i}/{len(todo)}] {'FAILED' if s.error else 'done'} in {took}"
                 + (f": {s.error}" if s.error else (f": {s.rows[-1].what}: {s.rows[-1].figure}" if s.rows else "")))
    head = {"command": command, "commit": commit, "date": start_utc.strftime("%Y-%m-%d %H:%M"),
            "machine": machine(), "load_before": load_before,
            "load_after": ", ".join(f"{x:.2f}" for x in os.getloadavg()), "size": size,
            "seconds": time.monotonic() - t0, "netns": bool(netns), "work": work}
    page = render(stages, ctx, head, out)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page)
    tmp.replace(out)
    failed = [s for s in stages if s.error]
    progress(f"wrote {out} in {_duration(head['seconds'])}"
             + (f"; {len(failed)} stage(s) failed: {', '.join(s.key for s in failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
