"""bench/report.py's stages at each size: the flags each command gets at each size (BUDGETS), the timeouts,
the sections, the commands shown on the page, every stage (its command, the rows it gives, its parser) in the
order they run, and ``--only``'s choice among them."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from report_core import NO_SUITE, ROOT, SB3_MISSING, Stage, StageError
from report_parse import (
    parse_band,
    parse_broadcast,
    parse_cartpole,
    parse_curves,
    parse_default_run,
    parse_driving,
    parse_efficiency,
    parse_env_speed,
    parse_ingest,
    parse_pytest,
    parse_references,
    parse_sb3,
    parse_seeds,
    parse_task_room,
    parse_updates,
)

BUDGETS = {  # flags added to each command at each size; full: every bench's documented defaults
    "references": {"full": [], "quick": ["--check"], "tiny": ["--check"]},
    "task-room": {"full": [], "quick": ["--only", "default", "guard-off", "cost-0.1", "--seeds", "4"],
                  "tiny": ["--only", "default", "--seeds", "1", "--horizon", "1"]},
    "seeds": {"full": ["--seeds", "0-4"], "quick": ["--seeds", "0-2", "--", "--steps", "4000", "--eval.episodes", "10"],
              "tiny": ["--seeds", "0-1", "--", "--steps", "300", "--eval.episodes", "2", "--eval.select-every", "0"]},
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
SECTIONS = {"learning": ("references", "task-room", "default-run", "seeds", "cartpole", "curves", "band", "driving"),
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


def _shown(b: dict) -> dict:
    """The command that measures each stage alone, as the page shows it."""
    return {
        "references": shlex.join(["python", "bench/references.py", *b["references"]]),
        "task-room": shlex.join(["python", "bench/task_room.py", *b["task-room"]]),
        "default-run": shlex.join(["lanebus", "train", *b["default-run"]]),
        "cartpole": shlex.join(["lanebus", "train", "--config", "deploy/configs/cartpole_dqn.toml", *b["cartpole"]]),
        "seeds": shlex.join(["python", "bench/learning.py", "--name", "default", *b["seeds"]]),
        "curves": "lanebus plot RUN_DIR -o docs/figures/results_curves.png",
        "band": "lanebus plot --band --x steps LEARNING_DIR/default-s*/ -o docs/figures/results_band.png",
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


def _need_run(ctx: dict) -> Path:
    if "default_run_dir" not in ctx:
        raise StageError("the default run gave no run folder")
    return ctx["default_run_dir"]


DEFAULT_ROWS = [("dqn (greedy), greedy return", "beats always-stay (rows below)"),
                ("always-stay, expert, farthest-gap, guard-decides, planner, random on the same seeds", "— (reference)"),
                ("dqn (greedy) − always-stay, paired seed by seed",
                 "beats by > 1 return point and > 2 paired s.e. (the learning test)"),
                ("dqn (greedy) − expert, paired seed by seed", "≥ −1"),
                ("dqn (greedy) − the best rule, paired seed by seed",
                 "beats by > 2 paired s.e. (the bar a learned policy must clear)"),
                ("dqn (greedy) crash rate", "≤ 2% (the learning test)"),
                ("dqn (greedy) speed − always-stay's", "> +1 m/s (the learning test)"),
                ("training time; the whole command", "—")]


SEEDS_ROWS = [("dqn (greedy) over training seeds: mean of the runs' mean returns, 95% bootstrap CI", "—"),
              ("seeds whose dqn (greedy) beats the best rule by > 2 paired s.e.", "at least 4 of 5")]


def _learning_stages(b: dict, shown: dict, work: Path, figures: Path, t: float) -> list[Stage]:
    """The shipped references, the default run, CartPole, and the default run's two pictures."""
    py = sys.executable
    cli = [py, "-m", "lanebus.deploy.cli"]
    runs = work / "runs"
    return [
        Stage("references", "learning", "the default task's shipped references (bench/references.py)",
              shown["references"], [("the default task's references shipped with lanebus", "current")],
              lambda c: [py, "bench/references.py", *b["references"]], parse_references, timeout=t),
        Stage("task-room", "learning", "the room each candidate task leaves (bench/task_room.py)", shown["task-room"],
              [("room on the default task: planner − the best rule", "≥ +1.5 (a default task with room to learn)")],
              lambda c: [py, "bench/task_room.py", "--out", str(work / "task_room.json"), *b["task-room"]],
              parse_task_room, timeout=t * 3),
        Stage("default-run", "learning", "the default run (lanebus train)", shown["default-run"], DEFAULT_ROWS,
              lambda c: [*cli, "train", "--run", "report-default", "--out", str(runs), *b["default-run"]],
              parse_default_run, timeout=t * 2),
        Stage("seeds", "learning", "the default run over training seeds (bench/learning.py)", shown["seeds"],
              SEEDS_ROWS, lambda c: [py, "bench/learning.py", "--name", "default", "--out", str(work / "learning"),
                                     *b["seeds"]], parse_seeds, timeout=t * 5),
        Stage("cartpole", "learning", "CartPole DQN (lanebus train --config deploy/configs/cartpole_dqn.toml)",
              shown["cartpole"], [("CartPole-v1 DQN, greedy return", "≥ 400 (the learning test; 500 is the cap)")],
              lambda c: [*cli, "train", "--config", str(ROOT / "deploy/configs/cartpole_dqn.toml"), "--run",
                         "report-cartpole", "--out", str(runs), *b["cartpole"]], parse_cartpole, timeout=t),
        Stage("curves", "pictures", "learning curves (lanebus plot)", shown["curves"],
              [("the default run's learning curves", "—")],
              lambda c: [*cli, "plot", str(_need_run(c)), "-o", str(figures / "results_curves.png"), "--quiet"],
              parse_curves, timeout=600, netns=False),
        Stage("band", "pictures", "return over training seeds (lanebus plot --band)", shown["band"],
              [("the default run's return over training seeds, in its band", "—")],
              lambda c: [*cli, "plot", "--band", "--x", "steps", "--metric", "charts/mean_return",
                         *map(str, sorted((work / "learning").glob("default-s*"))), "-o",
                         str(figures / "results_band.png"), "--quiet"], parse_band, timeout=600, netns=False),
        Stage("driving", "pictures", "frames of the greedy policy driving (lanebus eval --video)", shown["driving"],
              [("frames of the default run's greedy policy driving", "—")],
              lambda c: [*cli, "eval", str(_need_run(c) / "checkpoint.safetensors"), "--video",
                         str(work / "driving.gif"), "--no-table", "--out", str(runs)],
              parse_driving, timeout=600, netns=False),
    ]


def _speed_stages(b: dict, shown: dict, work: Path, ctx: dict, t: float, sb3: bool) -> list[Stage]:
    """The benchmarks, each a bench/*.py of its own."""
    py = sys.executable
    return [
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
    ]


def _suite_stages(shown: dict, suite: bool) -> list[Stage]:
    """The test suite's two timings, measured only with --suite."""
    py = sys.executable
    return [
        Stage("suite-quick", "suite", "the quick tier (python -m pytest -m 'not slow')", shown["suite-quick"],
              [(f"`{shown['suite-quick']}`", "every test passes")],
              lambda c: [py, "-m", "pytest", "-m", "not slow"], parse_pytest("suite-quick"), timeout=7200,
              netns=False, skip="" if suite else NO_SUITE),
        Stage("suite-all", "suite", "the whole suite (python -m pytest)", shown["suite-all"],
              [(f"`{shown['suite-all']}`", "every test passes")],
              lambda c: [py, "-m", "pytest"], parse_pytest("suite-all"), timeout=3 * 3600, netns=False,
              skip="" if suite else NO_SUITE),
    ]


def build_stages(size: str, work: Path, figures: Path, suite: bool, sb3: bool) -> tuple[list[Stage], dict]:
    """Every stage at ``size``, in the order they run, and the context their commands and parsers share."""
    b = {k: v[size] for k, v in BUDGETS.items()}
    shown = _shown(b)
    ctx: dict = {"work": work, "runs": work / "runs", "figures": figures, "shown": shown, "images": {},
                 "efficiency_ns": _flag_list(b["actor-efficiency"], "--actors-list", [1, 2]),
                 "broadcast_ns": _flag_list(b["broadcast"], "--actors-list", [2, 8])}
    t = TIMEOUTS[size]
    stages = [*_learning_stages(b, shown, work, figures, t), *_speed_stages(b, shown, work, ctx, t, sb3),
              *_suite_stages(shown, suite)]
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
