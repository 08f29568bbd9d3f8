"""Results over training seeds: one `lanebus train` run per seed, then every policy's mean over the seeds with
95% bootstrap intervals, its IQM, and the trained policy against the best rule, seed by seed.

The runs go one after the other (each uses every core), named NAME-s<seed> in --out; everything after ``--`` is
passed to each `lanebus train` (``--seed``, ``--run``, ``--out``, ``--resume`` and ``--quiet`` are this
script's). A state file, ``--out``/learning-state.json, records each seed's run folder and whether it finished:
the same command again skips the finished seeds and continues an unfinished one with `lanebus train --resume`.
With ``--budget-s`` the run under way when the budget is spent is stopped as Ctrl-C stops it (SIGINT to its
launcher: every role stopped, the archive finished, the resume state written) and continued next time.

When every seed has finished (or with ``--report-only``, on those that have) it prints and writes
``--out``/learning.md and learning.json: per policy the mean over seeds of each run's mean return with a 95%
percentile-bootstrap interval over the seeds, the IQM of every run x episode return with its 95% stratified
bootstrap interval (Agarwal et al. 2021; actors/evaluation/intervals.py), the crash rate and, where the
references include the planner, the share of the room between the best constant policy and the planner; then
for each seed the trained policy minus the best rule (the expert and the rules of actors/evaluation/rules.py),
paired over the evaluation seeds, and how many seeds beat it by more than 2 paired standard errors.

    python bench/learning.py --seeds 0-4 -- --algo ppo --steps 50000
    python bench/learning.py --seeds 0,2,5 --budget-s 3600 --name ppo-guarded -- --config deploy/configs/lane_switch_ppo_guarded.toml
    python bench/learning.py --report-only --out runs/learning

Exit codes: 0 every seed finished and the report written (--report-only: written); 3 the budget was spent
before every seed finished (the state is saved: run the same command again to continue); 130 Ctrl-C or
SIGTERM (the run under way stopped the same way, the state saved); 1 a training run failed, or nothing to
report; 2 a bad option, the train arguments after ``--`` included (also when they differ from those the state
file was written with).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

from lanebus.actors.evaluation.evaluate import PLANNER, EvalResult, compare
from lanebus.actors.evaluation.intervals import bootstrap_mean, iqm, stratified_bootstrap
from lanebus.actors.evaluation.table import best_rule, share

STATE = "learning-state.json"
EXIT_UNFINISHED = 3  # the budget was spent first; the same command continues
OWN_FLAGS = ("--seed", "--run", "--out", "--resume", "--quiet")  # set by this script for each run
STOP_WAIT_S = 120.0  # a launcher takes seconds to stop (at most about 25 s); after this it is killed


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0, 1, 2, 3, 4]; '0,2,5' -> [0, 2, 5]; '0-2,7' -> [0, 1, 2, 7]."""
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",") if p.strip()):
            lo, _, hi = part.partition("-")
            seeds += range(int(lo), int(hi or lo) + 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give seeds as ranges and commas, e.g. 0-4 or 0,2,5") from None
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give one or more distinct seeds >= 0, e.g. 0-4 or 0,2,5")
    return seeds


def parse_args(argv: list[str]) -> tuple[argparse.ArgumentParser, argparse.Namespace, list[str] | None]:
    """The options, and the `lanebus train` flags after ``--`` (None: no ``--``)."""
    flags = argv[argv.index("--") + 1:] if "--" in argv else None
    ap = argparse.ArgumentParser(prog="bench/learning.py", usage="%(prog)s [options] [-- lanebus train flags ...]",
                                 description=__doc__.split("\n\n")[0], epilog=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=parse_seeds, default=None, metavar="0-4",
                    help="training seeds, ranges and commas (0-4, 0,2,5); one run each, in this order (default: "
                         "0-4; with --report-only: every finished seed of the state file)")
    ap.add_argument("--out", type=Path, default=Path("runs/learning"),
                    help="folder of the runs, the state file, learning.json and learning.md (default: runs/learning)")
    ap.add_argument("--budget-s", type=float, default=0.0, metavar="S",
                    help="wall-clock budget of this invocation in seconds: the run under way then is stopped so "
                         "that it can be resumed, and the script exits with code 3 (default: 0, none)")
    ap.add_argument("--name", default=None,
                    help="the group's name; runs are named NAME-s<seed> (default: the state file's, else learning)")
    ap.add_argument("--report-only", action="store_true",
                    help="train nothing: report on the seeds that have finished")
    args = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if args.budget_s < 0:
        ap.error(f"--budget-s must be at least 0, got {args.budget_s:g}")
    if args.name is not None and (not args.name or any(c in args.name for c in "/*?[] ")):
        ap.error(f"--name {args.name!r}: give a plain name (no /, spaces or glob characters)")
    own = [f for f in flags or [] if f.split("=")[0] in OWN_FLAGS]
    if own:
        ap.error(f"the train arguments after -- may not hold {', '.join(own)}: this script sets "
                 f"{', '.join(OWN_FLAGS)} for each run")
    return ap, args, flags


def load_state(ap: argparse.ArgumentParser, args: argparse.Namespace, flags: list[str] | None) -> dict:
    """The state file's record (a new one if there is none); an argparse error if it was written with other
    train arguments or another --name."""
    path = args.out / STATE
    if not path.is_file():
        if args.report_only:
            raise SystemExit(f"bench/learning.py: --report-only: no {path}; nothing has run in --out {args.out}")
        return {"name": args.name or "learning", "train_args": flags or [], "seeds": {}}
    state = json.loads(path.read_text())
    if (flags is not None or not args.report_only) and (flags or []) != state["train_args"]:
        ap.error(f"the train arguments after -- ({shlex.join(flags or []) or 'none'}) differ from those {path} was "
                 f"written with ({shlex.join(state['train_args']) or 'none'}): give those, or another --out")
    if args.name is not None and args.name != state["name"]:
        ap.error(f"--name {args.name}: {path} holds the group {state['name']!r}; give that, or another --out")
    return state


def save_state(out: Path, state: dict) -> None:
    """Written whole, then renamed into place: a stop at any moment leaves the old state or the new."""
    tmp = out / (STATE + ".tmp")
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, out / STATE)


def check_train_args(flags: list[str]) -> None:
    """The flags as `lanebus train` would take them: a bad one is its error (exit code 2) before anything runs."""
    from lanebus.deploy.cli.commands import build_parser, resolve_config

    try:
        resolve_config(build_parser().parse_args(["train", *flags]))
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"bench/learning.py: the train arguments after --: {exc}") from None


def _finished_summary(run_dir: str | None, since: float = 0.0) -> dict | None:
    """The run folder's summary.json (written after ``since``) if it holds the trained policy's evaluation."""
    path = Path(run_dir) / "summary.json" if run_dir else None
    if path is None or not path.is_file() or path.stat().st_mtime < since:
        return None
    summary = json.loads(path.read_text())
    return summary if any(r["policy"].endswith("(greedy)") for r in summary.get("eval", [])) else None


def _new_run_dir(out: Path, run: str, before: set[Path]) -> str | None:
    """The run folder `lanebus train --run RUN --out OUT` made after ``before`` was listed."""
    made = sorted(p for p in out.glob(f"{run}-[0-9]*") if p.is_dir() and p not in before)
    return str(made[-1]) if made else None


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT to the launcher (docs/runs.md: every role stopped, the archive finished), then its end."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=STOP_WAIT_S)
    except subprocess.TimeoutExpired:  # its roles get SIGTERM as it dies (PR_SET_PDEATHSIG); --resume still works
        proc.kill()
        proc.wait()


def _launch(args: argparse.Namespace, flags: list[str], seed: int, resume: str | None) -> subprocess.Popen:
    """`lanebus train` for ``seed`` (or ``--resume`` of its folder) in a session of its own, its output appended
    to --out/NAME-s<seed>.log."""
    cmd = [sys.executable, "-m", "lanebus.deploy.cli", "train", *flags, "--seed", str(seed), "--run",
           f"{args.name}-s{seed}", "--out", str(args.out), "--quiet", *(["--resume", resume] if resume else [])]
    with open(args.out / f"{args.name}-s{seed}.log", "a") as log:
        log.write(f"\n$ {shlex.join(cmd)}\n")
        log.flush()
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def train_seed(args: argparse.Namespace, flags: list[str], state: dict, seed: int, deadline: float | None) -> str:
    """One seed's run, started or resumed, to its end or until ``deadline``: 'finished' or 'stopped'
    (KeyboardInterrupt after the run was stopped); SystemExit(1) if it failed."""
    entry = state["seeds"].setdefault(str(seed), {"run_dir": None, "finished": False})
    run = f"{args.name}-s{seed}"
    resume = entry["run_dir"] if entry["run_dir"] and (Path(entry["run_dir"]) / "resume.safetensors").is_file() \
        else None
    if entry["run_dir"] and not resume:
        print(f"seed {seed}: {entry['run_dir']} was stopped before its resume state was written; starting afresh")
        entry.setdefault("abandoned", []).append(entry["run_dir"])
        entry["run_dir"] = None
    print(f"seed {seed}: " + (f"resuming {resume}" if resume else f"training {run} in {args.out}"))
    before, start = set(args.out.glob(f"{run}-[0-9]*")), time.time()
    proc, stopped = _launch(args, flags, seed, resume), False
    try:
        while proc.poll() is None:
            if entry["run_dir"] is None and (found := _new_run_dir(args.out, run, before)):
                entry["run_dir"] = found
                save_state(args.out, state)
            if deadline is not None and time.monotonic() >= deadline and not stopped:
                print(f"seed {seed}: the budget of {args.budget_s:g} s is spent; stopping the run")
                proc.send_signal(signal.SIGINT)
                stopped = True
            time.sleep(0.25)
    except KeyboardInterrupt:
        _stop(proc)
        _record_end(args, state, entry, run, before, start)
        raise
    _record_end(args, state, entry, run, before, start)
    if entry["finished"]:
        return "finished"
    if stopped:  # by the budget: its exit code is 130 (or that of a start it cut short)
        return "stopped"
    tail = (args.out / f"{run}.log").read_text()[-3000:]
    raise SystemExit(f"bench/learning.py: seed {seed}: `lanebus train` exited with code {proc.returncode} "
                     f"without an evaluation; its output ({args.out / (run + '.log')}) ends:\n{tail}")


def _record_end(args, state: dict, entry: dict, run: str, before: set[Path], start: float) -> None:
    """The run folder and whether its run finished and evaluated, into the state file."""
    entry["run_dir"] = entry["run_dir"] or _new_run_dir(args.out, run, before)
    entry["finished"] = _finished_summary(entry["run_dir"], since=start) is not None
    save_state(args.out, state)


def _result_line(seed: int, summary: dict) -> str:
    r = next(r for r in summary["eval"] if r["policy"].endswith("(greedy)"))
    return (f"seed {seed}: {r['policy']} {r['mean_return']:.2f} ± {r['stderr_return']:.2f} (s.e., {r['episodes']} "
            f"episodes), crash rate {r['crash_rate']:.2f}, trained in {summary['train_seconds']:.0f} s; "
            f"{summary['run_dir']}")


def train_all(args: argparse.Namespace, flags: list[str], state: dict, argv: list[str]) -> int:
    """Every seed in turn, the finished skipped: 0 when all have finished, EXIT_UNFINISHED when the budget ran
    out first."""
    deadline = time.monotonic() + args.budget_s if args.budget_s else None
    for k, seed in enumerate(args.seeds):
        entry = state["seeds"].get(str(seed), {})
        if entry.get("run_dir") and not entry.get("finished") and _finished_summary(entry["run_dir"]):
            entry["finished"] = True  # it finished, and this script was stopped before it saw that
            save_state(args.out, state)
        if entry.get("finished"):
            print(f"seed {seed}: finished before ({entry['run_dir']}); skipped")
            continue
        if deadline is not None and time.monotonic() >= deadline:
            break
        print(f"seed {seed} ({k + 1} of {len(args.seeds)})")
        if train_seed(args, flags, state, seed, deadline) == "stopped":
            break
        print(_result_line(seed, _finished_summary(state["seeds"][str(seed)]["run_dir"])))
    left = [s for s in args.seeds if not state["seeds"].get(str(s), {}).get("finished")]
    if left:
        print(f"\nthe budget of {args.budget_s:g} s is spent; unfinished: seeds {', '.join(map(str, left))} "
              f"(state in {args.out / STATE}). Continue with the same command (any --budget-s):\n"
              f"  python bench/learning.py {shlex.join(argv)}")
        return EXIT_UNFINISHED
    return 0


def _eval_result(row: dict) -> EvalResult:
    names = {f.name for f in dataclasses.fields(EvalResult)}
    return EvalResult(**{k: (tuple(v) if k == "returns" else v) for k, v in row.items() if k in names})


def _trained_row(runs: list[tuple[int, dict]]) -> dict:
    """The trained policy's name, mean over seeds with its interval, IQM with its interval, crash rate."""
    rows = [next(r for r in s["eval"] if r["policy"].endswith("(greedy)")) for _, s in runs]
    if len({r["policy"] for r in rows}) > 1 or len({len(r["returns"]) for r in rows}) > 1:
        raise SystemExit("bench/learning.py: the runs' trained policies differ in name or episodes; they were not "
                         "trained with the same arguments")
    mean = bootstrap_mean([r["mean_return"] for r in rows])
    iq = stratified_bootstrap([r["returns"] for r in rows], iqm)
    return {"policy": rows[0]["policy"], "reference": False, "runs": len(rows), "mean_return": mean.estimate,
            "ci": [mean.low, mean.high], "iqm": iq.estimate, "iqm_ci": [iq.low, iq.high],
            "crash_rate": sum(r["crash_rate"] for r in rows) / len(rows),
            "per_seed_means": [r["mean_return"] for r in rows], "episodes": rows[0]["episodes"]}


def _against_best_rule(runs: list[tuple[int, dict]], trained: str) -> dict | None:
    """Per seed the trained policy minus the best rule of that run, paired over the evaluation seeds (compare)."""
    rule = best_rule(runs[0][1]["eval"])
    if rule is None:
        return None
    best = rule["policy"]
    per_seed = []
    for seed, summary in runs:
        by_name = {r["policy"]: r for r in summary["eval"]}
        diff, se, verdict = compare(_eval_result(by_name[trained]), _eval_result(by_name[best]))
        per_seed.append({"seed": seed, "run_dir": summary["run_dir"], "mean_return": by_name[trained]["mean_return"],
                         "difference": diff, "stderr": se, "verdict": verdict})
    mean = bootstrap_mean([p["difference"] for p in per_seed])
    return {"best_rule": best, "best_rule_return": rule["mean_return"], "per_seed": per_seed,
            "beats": sum(p["verdict"] == "beats" for p in per_seed), "mean_difference": mean.estimate,
            "ci": [mean.low, mean.high]}


def report(state: dict, runs: list[tuple[int, dict]]) -> dict:
    """learning.json's content: the rows (the trained policy, then the references once), the notes, the paired
    comparison with the best rule."""
    trained = _trained_row(runs)
    first = runs[0][1]["eval"]
    rows = [trained] + [{"policy": r["policy"], "reference": True, "runs": 1, "mean_return": r["mean_return"],
                         "ci": None, "iqm": iqm(r["returns"]), "iqm_ci": None, "crash_rate": r["crash_rate"]}
                        for r in first if r["policy"] != trained["policy"]]
    notes = [f"the references play the same evaluation seeds in every run of one task, so they appear once, from "
             f"the run of seed {runs[0][0]}, without intervals over training seeds"]
    for seed, summary in runs[1:]:
        other = {r["policy"]: r["returns"] for r in summary["eval"]}
        if any(other.get(r["policy"]) != r["returns"] for r in first if r["policy"] != trained["policy"]):
            notes.append(f"the references of seed {seed}'s run differ from those of seed {runs[0][0]}'s")
    if any(r["policy"] == PLANNER for r in rows):
        for r in rows:
            r["share"] = share(r, rows)
    return {"name": state["name"], "train_args": state["train_args"], "seeds": [s for s, _ in runs],
            "episodes": trained.pop("episodes"), "policies": rows, "notes": notes,
            "against_best_rule": _against_best_rule(runs, trained["policy"])}


def _ci(ci: list[float] | None) -> str:
    return "—" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]"


def markdown(rep: dict) -> str:
    """learning.md: the table, its notes, and the trained policy against the best rule seed by seed."""
    share = any("share" in r for r in rep["policies"])
    lines = [f"# {rep['name']}: training seeds {', '.join(map(str, rep['seeds']))}", "",
             f"`lanebus train {shlex.join(rep['train_args'])}`; every run's policies play the same "
             f"{rep['episodes']} evaluation seeds.", "",
             "| policy | runs | mean return | 95% CI over seeds | IQM | IQM 95% CI | crash rate |"
             + (" share |" if share else ""), "|---" * (8 if share else 7) + "|"]
    for r in rep["policies"]:
        s = r.get("share")
        lines.append(f"| {r['policy']} | {r['runs'] if not r['reference'] else 'ref.'} | {r['mean_return']:.2f} | "
                     f"{_ci(r['ci'])} | {r['iqm']:.2f} | {_ci(r['iqm_ci'])} | {r['crash_rate']:.2f} |"
                     + ((" — |" if s is None else f" {s:.2f} |") if share else ""))
    lines += ["", "Mean return: the mean over training seeds of each run's mean return, with a 95% percentile "
              "bootstrap over the seeds. IQM: the interquartile mean of every run x episode return, with a 95% "
              "stratified bootstrap (the runs resampled within each evaluation seed)."
              + (" Share: (policy - best constant) / (planner - best constant)." if share else "")]
    lines += [line for n in rep["notes"] for line in ("", f"Note: {n}.")]
    best = rep["against_best_rule"]
    if best is None:
        return "\n".join(lines + ["", "No rule among the references (expert, farthest-gap, guard-decides): no "
                                      "paired comparison."]) + "\n"
    trained = rep["policies"][0]["policy"]
    lines += ["", f"## {trained} against the best rule, {best['best_rule']} ({best['best_rule_return']:.2f})", "",
              f"| seed | mean return | − {best['best_rule']} ± paired s.e. | verdict | run |", "|---|---|---|---|---|"]
    lines += [f"| {p['seed']} | {p['mean_return']:.2f} | {p['difference']:+.2f} ± {p['stderr']:.2f} | "
              f"{p['verdict']} | {p['run_dir']} |" for p in best["per_seed"]]
    lines += ["", f"{best['beats']} of {len(best['per_seed'])} seeds beat {best['best_rule']} by more than 2 paired "
                  f"standard errors; the mean difference over seeds is {best['mean_difference']:+.2f} "
                  f"{_ci(best['ci'])} (95% percentile bootstrap over seeds)."]
    return "\n".join(lines) + "\n"


def write_report(out: Path, state: dict, seeds: list[int]) -> int:
    """learning.json and learning.md over the finished ``seeds``, and the table printed: 0; 1 if none."""
    runs = [(s, _finished_summary(state["seeds"][str(s)]["run_dir"])) for s in seeds
            if state["seeds"].get(str(s), {}).get("finished")]
    runs = [(s, summary) for s, summary in runs if summary is not None]
    if not runs:
        print(f"bench/learning.py: no finished seed to report on in {out}", file=sys.stderr)
        return 1
    rep = report(state, runs)
    text = markdown(rep)
    (out / "learning.json").write_text(json.dumps(rep, indent=1))
    (out / "learning.md").write_text(text)
    print("\n" + text + f"\n(written to {out / 'learning.md'} and {out / 'learning.json'})")
    return 0


def _sigterm_as_interrupt(signum, frame) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    sys.stdout.reconfigure(line_buffering=True)  # progress lines as they come, also into a pipe
    ap, args, flags = parse_args(argv)
    state = load_state(ap, args, flags)
    args.name = state["name"]
    if args.report_only:
        done = sorted(int(s) for s, e in state["seeds"].items() if e.get("finished"))
        return write_report(args.out, state, args.seeds or done)
    args.seeds = args.seeds or parse_seeds("0-4")
    check_train_args(state["train_args"])
    args.out.mkdir(parents=True, exist_ok=True)
    save_state(args.out, state)
    signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    try:
        code = train_all(args, state["train_args"], state, argv)
    except KeyboardInterrupt:
        print(f"\nbench/learning.py: interrupted; the run under way was stopped, the state is in {args.out / STATE}; "
              "the same command continues", file=sys.stderr)
        return 130
    return code or write_report(args.out, state, args.seeds)


if __name__ == "__main__":
    sys.exit(main())
