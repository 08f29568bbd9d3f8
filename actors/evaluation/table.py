"""The evaluation table: every policy's row, the best constant policy and the best rule marked, each policy's
share of the way from the best constant policy to the planner, and the trained policy set against them.

    print(format_eval(summary["eval"], first_seed=10_000))
"""

from __future__ import annotations

from lanebus.actors.evaluation.evaluate import PLANNER, EvalResult, compare, paired
from lanebus.actors.evaluation.rules import RULES
from lanebus.common.config.seeds import describe_seeds

__all__ = ["best_constant", "best_rule", "share", "format_eval"]


def best_constant(results: list[dict]) -> dict | None:
    """The constant policy (always-...) with the highest mean return, or None."""
    constants = [r for r in results if r["policy"].startswith("always-")]
    return max(constants, key=lambda r: r["mean_return"]) if constants else None


def best_rule(results: list[dict]) -> dict | None:
    """The best of the expert and the hand-written rules by mean return, or None."""
    rules = [r for r in results if r["policy"] in ("expert", *RULES)]
    return max(rules, key=lambda r: r["mean_return"]) if rules else None


def share(result: dict, results: list[dict]) -> float | None:
    """``result``'s share of the way from the best constant policy (0) to the planner (1), or None without
    both (or with no way between them)."""
    floor = best_constant(results)
    ceiling = next((r for r in results if r["policy"] == PLANNER), None)
    if floor is None or ceiling is None or ceiling["mean_return"] <= floor["mean_return"]:
        return None
    return (result["mean_return"] - floor["mean_return"]) / (ceiling["mean_return"] - floor["mean_return"])


def format_eval(results: list[dict], first_seed: int | None = None) -> str:
    """The table; ``first_seed``: the first of the seeds played, which the header names with its set."""
    constant, rule = best_constant(results), best_rule(results)
    marks = {**({constant["policy"]: " *"} if constant else {}), **({rule["policy"]: " ^"} if rule else {})}
    n = results[0]["episodes"]
    where = f", {describe_seeds(first_seed, n)}" if first_seed is not None else ""
    shares = {r["policy"]: share(r, results) for r in results}
    with_share = any(v is not None for v in shares.values())
    rows = [f"evaluation over {n} fixed seeds{where} (mean ± std, ± standard error):",
            f"{'policy':<18} {'mean return':>11} {'± std':>7} {'± s.e.':>7} {'crash rate':>10} "
            f"{'speed m/s':>9} {'lane chg':>8} {'length':>7}" + (f" {'share':>6}" if with_share else "")]
    for r in results:
        speed = "-" if r["mean_speed"] != r["mean_speed"] else f"{r['mean_speed']:.2f}"
        part = shares[r["policy"]]
        rows.append(f"{r['policy'] + marks.get(r['policy'], ''):<18} {r['mean_return']:>11.2f} {r['std_return']:>7.2f} "
                    f"{r['stderr_return']:>7.2f} {r['crash_rate']:>10.2f} {speed:>9} {r['lane_changes']:>8.1f} "
                    f"{r['mean_length']:>7.1f}" + (f" {part:>6.0%}" if part is not None else ""))
    if constant:
        rows.append("* the best constant policy" + ("; ^ the best rule" if rule else "")
                    + ("; share: of the way from the best constant policy (0%) to the planner (100%)"
                       if with_share else ""))
    by_name = {r["policy"]: r for r in results}
    for t in (r for r in results if r["policy"].endswith("(greedy)")):
        for ref in ("always-stay", constant and constant["policy"], "expert", rule and rule["policy"], PLANNER):
            if ref in by_name:
                a, b = EvalResult(**t), EvalResult(**by_name[ref])
                diff, se, verdict = compare(a, b)
                how = "paired s.e., seed by seed" if paired(a, b) else "s.e."
                rows.append(f"{t['policy']} vs {ref}: {diff:+.2f} ± {se:.2f} ({how}) -> {verdict}")
    return "\n".join(dict.fromkeys(rows))  # a reference named twice prints once
