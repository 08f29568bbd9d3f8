"""bench/report.py's parsers: each stage's figures read out of its tool's own output (a run folder's
summary.json and config.json, a bench's JSON or printed summary, pytest's closing line, the pictures the tools
wrote), turned into the page's rows; a figure that is not there raises StageError saying why."""

from __future__ import annotations

import json
import re
import statistics
from collections.abc import Callable
from pathlib import Path

from report_core import Result, Row, StageError, duration, yes


# ---- the learning runs ------------------------------------------------------------------------------------------
def _run_dir(out: Path, run: str) -> Path:
    found = sorted(out.glob(f"{run}-*/summary.json"))
    if not found:
        raise StageError(f"no {run}-*/summary.json under {out}")
    return found[-1].parent


def _fmt_ret(r: dict) -> str:
    return f"{r['mean_return']:.2f} ± {r['stderr_return']:.2f}"


def parse_references(res: Result, ctx: dict) -> list[Row]:
    m = re.search(r"^(.+): (current|stale) \((\w+)\)$", res.stdout, re.M)
    if not m:
        raise StageError("bench/references.py printed no key")
    played = "played again, " if "\nwrote " in res.stdout else ""
    return [Row(f"the default task's references shipped with lanebus ({m.group(1)})",
                f"{played}key {m.group(3)}", "current for today's code", yes(m.group(2) == "current" or bool(played)),
                ctx["shown"]["references"])]


def parse_default_run(res: Result, ctx: dict) -> list[Row]:
    from lanebus.actors.evaluation.evaluate import EvalResult, compare
    from lanebus.actors.evaluation.table import best_rule, share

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
    for name in ("always-stay", "expert", "farthest-gap", "guard-decides", "planner", "random"):
        if name in by:
            r = by[name]
            rows.append(Row(f"{name}, same seeds", f"{_fmt_ret(r)}; crashed in {round(r['crash_rate'] * n)} of {n}; "
                            f"{r['mean_speed']:.2f} m/s", "— (reference)", "—", cmd))
    part, rule = share(greedy, summary["eval"]), best_rule(summary["eval"])
    if part is not None and rule is not None:
        rows.append(Row(f"share of the way from the best constant policy to the planner: {greedy_name}",
                        f"{part:.0%} (the best rule's, {rule['policy']}: {share(rule, summary['eval']):.0%})",
                        "above the best rule's", yes(greedy["mean_return"] > rule["mean_return"]), cmd))
    a, b = EvalResult(**greedy), EvalResult(**stay)
    diff, se, verdict = compare(a, b)
    rows.append(Row(f"{greedy_name} − always-stay, paired seed by seed", f"{diff:+.2f} ± {se:.2f} ({verdict})",
                    "beats by > 1 return point and > 2 paired s.e. (the learning test)",
                    yes(verdict == "beats" and diff > 1.0), cmd))
    if "expert" in by:
        diff, se, verdict = compare(a, EvalResult(**by["expert"]))
        rows.append(Row(f"{greedy_name} − expert, paired seed by seed", f"{diff:+.2f} ± {se:.2f} ({verdict})",
                        "≥ −1 (within a return point of the expert)",
                        yes(diff >= -1.0), cmd))
    best = best_rule(summary["eval"])
    if best:
        diff, se, verdict = compare(a, EvalResult(**best))
        rows.append(Row(f"{greedy_name} − the best rule ({best['policy']}), paired seed by seed",
                        f"{diff:+.2f} ± {se:.2f} ({verdict})",
                        "beats by > 2 paired s.e. (the bar a learned policy must clear)",
                        yes(verdict == "beats"), cmd))
    crashes = round(greedy["crash_rate"] * n)
    rows.append(Row(f"{greedy_name} crash rate", f"{greedy['crash_rate']:.2%} ({crashes} of {n})",
                    "≤ 2% (the learning test)", yes(greedy["crash_rate"] <= 0.02), cmd))
    dv = greedy["mean_speed"] - stay["mean_speed"]
    rows.append(Row(f"{greedy_name} speed − always-stay's", f"{dv:+.2f} m/s", "> +1 m/s (the learning test)",
                    yes(dv > 1.0), cmd))
    rows.append(Row("training time; the whole command",
                    f"{summary['train_seconds']:.0f} s for {steps} env steps "
                    f"({summary['learner'].get('learner/steps_per_s', 0):.0f} env steps/s); {duration(res.seconds)} "
                    "with the evaluation", "—", "—", cmd))
    return rows


def parse_task_room(res: Result, ctx: dict) -> list[Row]:
    path = ctx["work"] / "task_room.json"
    if not path.is_file():
        raise StageError("bench/task_room.py wrote no JSON")
    found = json.loads(path.read_text())
    first, n = found["seeds"]
    rows = []
    for task in found["tasks"]:
        res_, best, rm = task["results"], task["best_rule"], task["room"]
        crashes = ", ".join(f"{name} {res_[name]['crash_rate']:.0%}" for name in (best, "planner"))
        default = task["task"] == "default"
        rows.append(Row(f"room on task {task['task']} (`{' '.join(task['flags']) or 'no flag'}`): planner − the best "
                        f"rule, paired, {n} development seeds {first}–{first + n - 1}",
                        f"{rm['difference']:+.2f} ± {rm['stderr']:.2f} (planner {res_['planner']['mean_return']:.2f}, "
                        f"{best} {res_[best]['mean_return']:.2f}; crashes: {crashes})",
                        "≥ +1.5 (a default task with room to learn)" if default else "—",
                        yes(rm["difference"] >= 1.5) if default else "—", ctx["shown"]["task-room"]))
    return rows


def parse_seeds(res: Result, ctx: dict) -> list[Row]:
    path = ctx["work"] / "learning" / "learning.json"
    if not path.is_file():
        raise StageError(f"bench/learning.py wrote no {path}")
    rep, cmd = json.loads(path.read_text()), ctx["shown"]["seeds"]
    trained = rep["policies"][0]
    seeds = f"{len(rep['seeds'])} training seeds {rep['seeds'][0]}–{rep['seeds'][-1]}"
    share = f"; share {trained['share']:.0%}" if trained.get("share") is not None else ""
    rows = [Row(f"{trained['policy']} over {seeds}: mean of the runs' mean returns, 95% bootstrap CI "
                f"({rep['episodes']} test seeds each)",
                f"{trained['mean_return']:.2f} [{trained['ci'][0]:.2f}, {trained['ci'][1]:.2f}]; IQM "
                f"{trained['iqm']:.2f} [{trained['iqm_ci'][0]:.2f}, {trained['iqm_ci'][1]:.2f}]; crash rate "
                f"{trained['crash_rate']:.1%}{share}", "—", "—", cmd)]
    against = rep.get("against_best_rule")
    if against:
        n = len(against["per_seed"])
        rows.append(Row(f"seeds whose {trained['policy']} beats the best rule ({against['best_rule']}, "
                        f"{against['best_rule_return']:.2f}) by > 2 paired s.e.",
                        f"{against['beats']} of {n}; mean difference {against['mean_difference']:+.2f} "
                        f"[{against['ci'][0]:+.2f}, {against['ci'][1]:+.2f}]",
                        "at least 4 of 5", yes(against["beats"] >= 0.8 * n), cmd))
    return rows


def _picture(key: str, tool: str) -> Callable[[Result, dict], list[Row]]:
    """The parser of a stage whose figure is the picture figures/results_<key>.png that ``tool`` wrote."""
    def parse(res: Result, ctx: dict) -> list[Row]:
        path = ctx["figures"] / f"results_{key}.png"
        if not path.is_file() or path.stat().st_size == 0:
            raise StageError(f"{tool} wrote no {path}")
        ctx["images"][key] = path
        return []
    return parse


parse_band = _picture("band", "lanebus plot --band")


def parse_cartpole(res: Result, ctx: dict) -> list[Row]:
    run_dir = _run_dir(ctx["runs"], "report-cartpole")
    summary = json.loads((run_dir / "summary.json").read_text())
    greedy = next(r for r in summary["eval"] if r["policy"].endswith("(greedy)"))
    steps = int(summary["learner"]["learner/env_steps"])
    return [Row(f"CartPole-v1 DQN, greedy return on {greedy['episodes']} seeds", f"{_fmt_ret(greedy)} "
                f"({steps} env steps, {summary['train_seconds']:.0f} s of training)",
                "≥ 400 (the learning test; 500 is the cap)", yes(greedy["mean_return"] >= 400),
                ctx["shown"]["cartpole"])]


parse_curves = _picture("curves", "lanebus plot")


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


# ---- the speed benches and the suite --------------------------------------------------------------------------
def parse_env_speed(res: Result, ctx: dict) -> list[Row]:
    med = {s: float(v) for s, v in re.findall(r"^(stock|fast)\s*: median\s+([\d.]+) steps/s", res.stdout, re.M)}
    m = re.search(r"ratio fast/stock: median ([\d.]+)x, min ([\d.]+)x, max ([\d.]+)x", res.stdout)
    if len(med) != 2 or not m:
        raise StageError("bench/env_speed.py printed no medians")
    ratio = float(m.group(1))
    cmd = ctx["shown"]["env-speed"]
    return [Row("env steps/s, lanebus's fast simulator (whole env.step)", f"{med['fast']:.1f}", "—", "—", cmd),
            Row("env steps/s, highway-env's stock code, the same episodes", f"{med['stock']:.1f}", "—", "—", cmd),
            Row("fast ÷ stock", f"{ratio:.2f}× ({m.group(2)}–{m.group(3)}×)", "≥ 2×", yes(ratio >= 2.0), cmd)]


def parse_updates(res: Result, ctx: dict) -> list[Row]:
    data = json.loads((ctx["work"] / "learner_updates.json").read_text())["updates"]
    r = data["ratios"]["lanebus"]
    med = statistics.median(r)
    return [Row("DQN updates/s ÷ stable-baselines3's, one thread",
                f"{med:.2f} ({min(r):.2f}–{max(r):.2f}); lanebus {statistics.median(data['lanebus']):,.0f}/s, "
                f"SB3 {statistics.median(data['sb3']):,.0f}/s", "≥ 1.5", yes(med >= 1.5), ctx["shown"]["updates"])]


def parse_ingest(res: Result, ctx: dict) -> list[Row]:
    data = json.loads((ctx["work"] / "learner_ingest.json").read_text())["ingest"]
    rate, lost = data["transitions_per_s"], not data["nothing_lost"]
    return [Row("transitions/s the learner takes in while it trains (2 synthetic actors)",
                f"{rate:,.0f}; nothing lost: {'no' if lost else 'yes'}", "≥ 100,000, nothing lost",
                yes(rate >= 100_000 and not lost), ctx["shown"]["ingest"])]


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
                        yes(t["ratio_median"] >= 0.9), ctx["shown"]["actor-efficiency"]))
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
                        yes(p50 < 10.0), ctx["shown"]["broadcast"]))
    return rows


def parse_sb3(res: Result, ctx: dict) -> list[Row]:
    data = json.loads((ctx["work"] / "sb3" / "sb3_side_by_side.json").read_text())
    ratio, diff, se = data["ratio"], data["return_difference"], data["return_difference_se"]
    steps = data["runs"][0]["sb3"]["steps"]
    return [Row(f"wall time to SB3's final return (DQN, {steps} env steps each)",
                f"{ratio:.2f} of SB3's training time; return lanebus − SB3 {diff:+.2f} ± {se:.2f}",
                "≤ 0.5 of its time, return not below (> −2 s.e.)", yes(ratio <= 0.5 and diff > -2 * se),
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
        return [Row(f"`{ctx['shown'][key]}`", f"{duration(float(m.group(2)))} of pytest "
                    f"({duration(res.seconds)} for the command): {counts}", "every test passes", yes(ok),
                    ctx["shown"][key])]
    return parse
