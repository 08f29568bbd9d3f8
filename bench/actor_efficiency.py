"""Actor efficiency: env steps/s of `lanebus train` with N actors over N bare env processes on the same cores.

For each N (``--actors-list``, default 1 and 2) and each repeat, alternated in one run:

- **bare**: N processes each make the lane-switch env (the run's default), wait until all are ready,
  then step it for ``--seconds`` with a fixed mostly-stay policy (stay with probability 0.9, else a
  uniform action; resets included in the time); the figure is the sum of their steps/s.
- **lanebus** (one line per ``--variant``): ``lanebus train --actors N --steps N*--steps-per-actor
  --quiet --eval.episodes 1 --eval.select-every 0`` plus the variant's flags. Its figure is the
  learner's ``learner/env_steps`` over log time in the run's archive, from the first learner metrics
  message at or past 10% of the budget to the last one before the budget: the steady state, with the
  start-up (imports, actors joining, learning_starts) and the end (FINISHED, STOP, the evaluation) left
  out. Beside it: ``learner/steps_per_s`` from ``learner_summary.json`` (what the progress bar shows:
  env steps from the first piece the learner took in to the latest), and "whole life", the final env
  steps over the learner's first to last metrics message (start-up and the wait for STOP included; what
  ``learner/steps_per_s`` meant before it counted from the first piece).

While a lanebus run trains, /proc is sampled every 0.25 s for the CPU time (user + system) of each
role process, so the table also says what share of the cores the learner, the recorder, the launcher
and the actors took in the same window, and how long the actors waited on credit
(``actor/credit_wait_s``). For the actors the main thread (the env loop) is also sampled on its own
(``/proc/<pid>/task/<pid>/stat``; ``time.thread_time()`` in a bare process), so the table says what
share of an actor's CPU its Zenoh threads took.

Ratio = lanebus ÷ bare for the same N (goal ≥ 0.9); scaling = lanebus steps/s against N. Medians over
``--repeats``, with the spread (min–max).

    python bench/actor_efficiency.py                               # N = 1, 2; 3 repeats; about 15 minutes
    python bench/actor_efficiency.py --repeats 1 --seconds 5 --steps-per-actor 300   # a quick look
    python bench/actor_efficiency.py --variant default= --variant selection="--eval.select-every 1000"
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

WINDOW_FROM = 0.10  # the steady window starts at this fraction of the budget
# an actor's cumulative timers (actors/rollout/loop.py): waiting on credit, env step and reset, policy, pieces out
ACTOR_TIMES = ("actor/credit_wait_s", "actor/env_s", "actor/policy_s", "actor/send_s")

# one bare env process: make the env, say "ready", wait for "go", step for the given seconds, print JSON
_BARE = r"""
import json, sys, time
import numpy as np
from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import make_env, stay_action
from lanebus.common.threads import set_single_thread
set_single_thread()
seconds, seed, env_id = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
env = make_env(EnvConfig(id=env_id), seed=seed)
stay, n = stay_action(env), env.action_space.n
rng = np.random.default_rng(seed)
print("ready", flush=True)
sys.stdin.readline()
steps, start, cpu, main = 0, time.monotonic(), time.process_time(), time.thread_time()
while time.monotonic() - start < seconds:
    action = stay if rng.random() < 0.9 else int(rng.integers(n))
    _, _, terminated, truncated, _ = env.step(action)
    steps += 1
    if terminated or truncated:
        env.reset()
print(json.dumps({"steps": steps, "seconds": time.monotonic() - start, "cpu_s": time.process_time() - cpu,
                  "main_thread_cpu_s": time.thread_time() - main}), flush=True)
"""


def run_bare(n: int, seconds: float, env_id: str, seed: int) -> dict:
    """N bare env processes stepping at once; their summed steps/s."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    procs = [subprocess.Popen([sys.executable, "-c", _BARE, str(seconds), str(seed + i), env_id], env=env,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) for i in range(n)]
    for p in procs:
        if p.stdout.readline().strip() != "ready":
            raise SystemExit(f"a bare env process failed to start (exit {p.wait()})")
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    results = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    return {"steps_per_s": sum(r["steps"] / r["seconds"] for r in results), "per_process": results,
            "cores": {"actor": sum(r["cpu_s"] / r["seconds"] for r in results),
                      "actor main thread": sum(r["main_thread_cpu_s"] / r["seconds"] for r in results)},
            "steps_per_cpu_s": sum(r["steps"] for r in results) / sum(r["cpu_s"] for r in results)}


class CpuSampler:
    """CPU seconds (user + system) of every process below ``root`` over time, by role, from /proc.

    For the actors also their main threads alone (``/proc/<pid>/task/<pid>/stat``: the env loop), so the
    rest of an actor's CPU is its Zenoh threads and the interpreter's own."""

    def __init__(self, root: int, period: float = 0.25):
        self.root, self.period = root, period
        self.samples: list[tuple[float, dict[str, float]]] = []  # (unix time, role -> cumulative CPU s)
        # pid -> (role, CPU s at its last sample); -pid -> an actor's main thread alone
        self._last: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._tick = os.sysconf("SC_CLK_TCK")
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.thread.join()

    @staticmethod
    def _role(cmdline: list[str]) -> str:
        for i, word in enumerate(cmdline):
            if word in ("learner", "record", "actor") and i > 0 and cmdline[i - 1] == "lanebus.deploy.cli":
                return {"record": "recorder"}.get(word, word)
            if word == "train" and i > 0 and cmdline[i - 1] == "lanebus.deploy.cli":
                return "launcher"
        return "other"  # the evaluation's workers, ...

    def _children(self) -> dict[int, list[int]]:
        kids: dict[int, list[int]] = {}
        for pid in os.listdir("/proc"):
            if pid.isdigit():
                try:
                    with open(f"/proc/{pid}/stat") as f:
                        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                except OSError:
                    continue
                kids.setdefault(ppid, []).append(int(pid))
        return kids

    def _cpu_s(self, stat_path: str) -> float:
        """User + system CPU seconds from a /proc stat file (a process's or one thread's)."""
        with open(stat_path) as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / self._tick

    def _sample(self) -> None:
        kids, todo, seen = self._children(), [self.root], []
        while todo:
            pid = todo.pop()
            seen.append(pid)
            todo.extend(kids.get(pid, []))
        for pid in seen:
            try:
                cpu = self._cpu_s(f"/proc/{pid}/stat")
                with open(f"/proc/{pid}/cmdline") as f:
                    cmd = f.read().split("\0")
            except OSError:
                continue
            role = self._last.get(pid, (self._role(cmd), 0.0))[0]
            self._last[pid] = (role, cpu)
            if role == "actor":  # its main thread (the env loop) apart from Zenoh's threads
                try:
                    self._last[-pid] = ("actor main thread", self._cpu_s(f"/proc/{pid}/task/{pid}/stat"))
                except OSError:
                    pass
        totals: dict[str, float] = {}
        for role, cpu in self._last.values():  # a process that ended keeps its last count
            totals[role] = totals.get(role, 0.0) + cpu
        self.samples.append((time.time(), totals))

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self._sample()

    def between(self, t0: float, t1: float) -> dict[str, float]:
        """CPU seconds each role used between unix times t0 and t1 (the nearest samples)."""
        def at(t):
            return min(self.samples, key=lambda s: abs(s[0] - t))[1] if self.samples else {}
        a, b = at(t0), at(t1)
        return {role: b.get(role, 0.0) - a.get(role, 0.0) for role in b}


def steady_rate(run_dir: Path, budget: int) -> dict:
    """env steps/s over the learner's metrics from 10% of the budget to the last message before it."""
    from lanebus.deploy.observe.plot import load_run

    curves = load_run(run_dir)
    points = [(t / 1e9, v["learner/env_steps"]) for t, v in curves.learner if "learner/env_steps" in v]
    inside = [(t, s) for t, s in points if WINDOW_FROM * budget <= s < budget]
    if len(inside) < 2:
        raise SystemExit(f"{run_dir}: too few learner metrics inside the window; raise --steps-per-actor")
    (t0, s0), (t1, s1) = inside[0], inside[-1]
    spent = {name: [] for name in ACTOR_TIMES}  # per actor, seconds inside the window
    for who, msgs in curves.by_publisher.items():
        if who.startswith("actor/"):
            for name in ACTOR_TIMES:
                w = [(t / 1e9, v[name]) for t, v in msgs if name in v]
                before = [x for tt, x in w if tt <= t0]
                upto = [x for tt, x in w if tt <= t1]
                if upto:
                    spent[name].append(upto[-1] - (before[-1] if before else 0.0))
    span = t1 - t0
    life = points[-1][0] - points[0][0]  # the learner's first to last metrics: start-up and end included
    return {"steps_per_s": (s1 - s0) / span, "t0": t0, "t1": t1, "steps": s1 - s0,
            "whole_life_steps_per_s": points[-1][1] / life if life > 0 else 0.0,
            "actor_time": {name: statistics.mean(xs) / span if xs else 0.0 for name, xs in spent.items()}}


def run_lanebus(n: int, steps: int, out: Path, label: str, flags: list[str], seed: int) -> dict:
    run = f"eff-{label}-{n}"
    cmd = [sys.executable, "-m", "lanebus.deploy.cli", "train", "--actors", str(n), "--steps", str(steps), "--quiet",
           "--eval.episodes", "1", "--eval.select-every", "0", "--seed", str(seed), "--run", run,
           "--out", str(out), *flags]
    before = set(out.glob(f"{run}-*"))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    with CpuSampler(proc.pid) as cpu:
        _, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"lanebus train failed ({' '.join(cmd)}):\n{err[-3000:]}")
    run_dir = max(set(out.glob(f"{run}-*")) - before)
    window = steady_rate(run_dir, steps)
    used = cpu.between(window["t0"], window["t1"])
    span = window["t1"] - window["t0"]
    learner = json.loads((run_dir / "learner_summary.json").read_text())
    return {**window, "run_dir": str(run_dir), "summary_steps_per_s": learner["learner/steps_per_s"],
            "updates": learner["learner/updates"], "cores": {r: c / span for r, c in used.items()}}


def _main_share(res: dict) -> float:
    """The share of the actors' CPU time their main threads took (the rest: Zenoh's and other threads)."""
    return res["cores"].get("actor main thread", 0.0) / max(res["cores"].get("actor", 0.0), 1e-9)


def _median(xs: list[float]) -> str:
    return f"{statistics.median(xs):.1f} ({min(xs):.1f}–{max(xs):.1f})"


def _parse_args() -> tuple[argparse.Namespace, list[tuple[str, list[str]]]]:
    """The command line, and the lanebus lines to measure: (label, extra `lanebus train` flags)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--actors-list", type=int, nargs="+", default=[1, 2],
                        help="the numbers of actors N to measure (default: 1 2)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of every measurement (default: 3)")
    parser.add_argument("--seconds", type=float, default=20.0,
                        help="how long each bare env process steps (default: 20)")
    parser.add_argument("--steps-per-actor", type=int, default=1200,
                        help="lanebus train --steps is N times this (default: 1200)")
    parser.add_argument("--variant", action="append", default=None, metavar="LABEL=FLAGS",
                        help="a lanebus line: its label and extra `lanebus train` flags, repeatable "
                             "(default: one line, 'lanebus=' with no extra flags)")
    parser.add_argument("--env", default="lanebus/LaneSwitch-v0", help="the bare processes' env (default: the "
                        "lane-switch task, which is also lanebus train's default)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the runs and the bare envs (default: 0)")
    parser.add_argument("--out", type=Path, default=Path("/tmp/lanebus-bench/efficiency"),
                        help="folder for the lanebus run folders (default: /tmp/lanebus-bench/efficiency)")
    args = parser.parse_args()
    if args.repeats < 1 or args.seconds <= 0 or args.steps_per_actor < 100 or min(args.actors_list) < 1:
        parser.error("--repeats must be >= 1, --seconds > 0, --steps-per-actor >= 100, every --actors-list N >= 1")
    variants = []
    for v in args.variant or ["lanebus="]:
        label, sep, flags = v.partition("=")
        if not sep or not label.replace("-", "").isalnum():
            parser.error(f"--variant {v!r} must be LABEL=FLAGS with a label of letters, digits and '-'")
        variants.append((label, shlex.split(flags)))
    return args, variants


def _measure(args: argparse.Namespace, variants: list[tuple[str, list[str]]]) -> dict[tuple[str, int], list[dict]]:
    """Every repeat of every N, bare and each variant alternated: (label, N) -> the results in repeat order."""
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[tuple[str, int], list[dict]] = {}
    jobs = [(r, n, what) for r in range(args.repeats) for n in args.actors_list
            for what in [("bare", None)] + variants]
    for r, n, (label, flags) in tqdm(jobs, desc="measure", unit="run", dynamic_ncols=True):
        if flags is None:
            res = run_bare(n, args.seconds, args.env, args.seed + 100 * r)
        else:
            res = run_lanebus(n, n * args.steps_per_actor, args.out, label, flags, args.seed + r)
        results.setdefault((label, n), []).append(res)
        tqdm.write(f"repeat {r} N={n} {label}: {res['steps_per_s']:.1f} env steps/s", file=sys.stderr)
    return results


def _bare_row(n: int, bares: list[dict]) -> str:
    bare = [x["steps_per_s"] for x in bares]
    return (f"| {n} | {n} bare env process{'es' if n > 1 else ''} | {_median(bare)} | 1 | 1 | | | "
            f"{statistics.median(x['cores']['actor'] for x in bares):.2f} | "
            f"{statistics.median(x['steps_per_cpu_s'] for x in bares):.1f} | "
            f"{statistics.median(_main_share(x) for x in bares):.3f} | | |")


def _variant_row(n: int, label: str, rs: list[dict], bares: list[dict]) -> tuple[str, dict]:
    """One lanebus line's table row, and its entry in actor_efficiency.json."""
    bare = [x["steps_per_s"] for x in bares]
    rate = [x["steps_per_s"] for x in rs]
    ratios = [x["steps_per_s"] / b for x, b in zip(rs, bare)]  # each against its own repeat's bare
    # the actors' CPU against the bare processes': the ratio at equal speed per CPU-second, which the
    # machine's speed from one minute to the next moves least
    shares = [x["cores"].get("actor", 0.0) / max(b["cores"]["actor"], 1e-9) for x, b in zip(rs, bares)]
    cores = {k: statistics.median(x["cores"].get(k, 0.0) for x in rs)
             for k in ("actor", "learner", "recorder", "launcher")}
    per_cpu = statistics.median(x["steps_per_s"] / max(x["cores"].get("actor", 0.0), 1e-9) for x in rs)
    times = ", ".join(f"{statistics.median(x['actor_time'][k] for x in rs):.2f}" for k in
                      ("actor/env_s", "actor/policy_s", "actor/send_s", "actor/credit_wait_s"))
    row = (f"| {n} | {label} | {_median(rate)} | {statistics.median(ratios):.2f} "
           f"({min(ratios):.2f}–{max(ratios):.2f}) | {statistics.median(shares):.2f} "
           f"({min(shares):.2f}–{max(shares):.2f}) | {_median([x['summary_steps_per_s'] for x in rs])} | "
           f"{_median([x['whole_life_steps_per_s'] for x in rs])} | "
           f"{cores['actor']:.2f} | {per_cpu:.1f} | {statistics.median(_main_share(x) for x in rs):.3f} | "
           f"{times} | "
           + ", ".join(f"{cores[k]:.2f}" for k in ("learner", "recorder", "launcher")) + " |")
    entry = {"ratio_median": statistics.median(ratios), "ratios": ratios,
             "share_median": statistics.median(shares), "shares": shares, "runs": rs, "bare": bares}
    return row, entry


def _print_table(args: argparse.Namespace, variants: list[tuple[str, list[str]]],
                 results: dict[tuple[str, int], list[dict]]) -> dict:
    """The Markdown table, a row per N and system; returns what actor_efficiency.json holds."""
    print(f"\nenv steps/s, median (min–max) of {args.repeats} repeats; {os.cpu_count()} cores; "
          f"load average at the end {os.getloadavg()[0]:.2f}\n")
    print("| N | system | env steps/s | ÷ bare | ÷ bare, cores' share | learner/steps_per_s | whole life | cores: actors | "
          "steps per actor CPU-s | actor CPU in the main thread | actor time: env, policy, send, credit wait | "
          "cores: learner, recorder, launcher |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    table = {}
    for n in args.actors_list:
        bares = results[("bare", n)]
        print(_bare_row(n, bares))
        for label, _ in variants:
            row, table[f"{label}/{n}"] = _variant_row(n, label, results[(label, n)], bares)
            print(row)
    return table


def _print_notes(args: argparse.Namespace, variants: list[tuple[str, list[str]]],
                 results: dict[tuple[str, int], list[dict]]) -> None:
    """What the columns mean, and the scaling of each lanebus line against N."""
    print("\n÷ bare, cores' share: the actors' cores over the bare processes' cores in the same repeat (the "
          "ratio if the actors stepped as fast per CPU-second as the bare processes); "
          "steps per actor CPU-s: env steps/s over the CPU the actor processes used (threads included); "
          "actor CPU in the main thread: the share of that CPU the main threads (the env loop) took, the rest "
          "being Zenoh's threads and the interpreter's; "
          "actor time: the fraction of each actor's wall time (mean over actors) in env.step and reset, "
          "the policy, building and sending pieces, and waiting on credit; cores: CPU seconds per second of the "
          "steady window (all actors together).")
    print("\nscaling, lanebus env steps/s against N (median):")
    for label, _ in variants:
        print(f"  {label}: " + ", ".join(f"N={n}: {statistics.median(x['steps_per_s'] for x in results[(label, n)]):.1f}"
                                        for n in args.actors_list))


def main() -> int:
    args, variants = _parse_args()
    results = _measure(args, variants)
    table = _print_table(args, variants, results)
    _print_notes(args, variants, results)
    (args.out / "actor_efficiency.json").write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
