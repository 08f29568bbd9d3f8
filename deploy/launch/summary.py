"""A finished run's summary (summary.json, and the lines `lanebus train` prints at the end): the learner's and
recorder's own summaries, the evaluation, what each role rejected, and whether the archive holds every rollout
the learner took in."""

from __future__ import annotations

from pathlib import Path

from lanebus.actors.evaluation.table import format_eval
from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus import keys
from lanebus.common.config import RunConfig

__all__ = ["run_summary", "format_summary"]


def run_summary(cfg: RunConfig, folder: RunFolder, train_s: float, learner: dict, recorder: dict | None,
                results: list, watch, restarts: dict) -> dict:
    """summary.json's content. ``recorder``: the recorder's summary, None when it ran on another host;
    ``watch``: the launcher's ``_Watch`` (the other roles' last metrics, FINISHED messages ignored)."""
    collecting = bool(cfg.collect.policy)
    return {"run_dir": str(folder.root), "train_seconds": train_s, "learner": learner,
            "eval": [r.as_dict() for r in results], "eval_seed": cfg.eval.seed, "checkpoint": None if collecting else str(folder.checkpoint),
            "collected": {"policy": cfg.collect.policy, "epsilon": cfg.collect.epsilon,
                          "env_steps": learner.get("learner/env_steps", 0),
                          "episodes": learner.get("learner/episodes", 0),
                          "mean_return": learner.get("charts/mean_return")} if collecting else None,
            "archive": str(folder.archive) if recorder is not None else None,
            "rejected": _rejected(learner, watch.others, recorder or {}),
            "archive_check": (_archive_check(cfg.run, learner, recorder)
                              if recorder is not None else _remote_archive(watch.others)),
            "ignored_finished": watch.ignored_finished, "roles": watch.others, "restarts": restarts}


def _rejected(learner: dict, others: dict[str, dict], recorder: dict) -> dict[str, dict[str, int]]:
    """Messages each role refused, by reason: its bus/dropped/<reason> counters; the recorder's undecodable ones."""
    out = {}
    for who, values in [("learner/0", learner)] + sorted(others.items()):
        reasons = {k.split("/", 2)[2]: int(v) for k, v in values.items() if k.startswith("bus/dropped/") and v}
        if reasons:
            out[who] = reasons
    archived = {}
    for per_reason in recorder.get("rejected", {}).values():
        for reason, n in per_reason.items():
            archived[reason] = archived.get(reason, 0) + n
    if archived:
        out["recorder/0 (archived raw)"] = archived
    return out


def _archive_check(run: str, learner: dict, recorder: dict) -> dict:
    """Whether the archive holds every rollout (or fitness score) the learner took in, per actor."""
    counts, missing = recorder.get("counts", {}), {}
    for name, value in learner.items():
        if name.startswith("ingest/rollouts/"):
            key = keys.rollout(run, int(name.rsplit("/", 1)[1]))
            if counts.get(key, 0) < value:
                missing[key] = int(value - counts.get(key, 0))
    fitness = sum(v for k, v in counts.items() if k.startswith(keys.all_fitness(run)[:-1])
                  and not k.endswith(keys.REJECTED_SUFFIX))
    if fitness < learner.get("search/fitness_received", 0):
        missing["fitness"] = int(learner["search/fitness_received"] - fitness)
    return {"complete": not missing, "missing": missing, "seq_gaps": recorder.get("seq_gaps", {}),
            "messages": sum(counts.values()), "pieces": len(recorder.get("pieces", [])) or 1,
            "weights_skipped": sum(recorder.get("skipped", {}).values()),
            "rejected_skipped": sum(recorder.get("rejected_skipped", {}).values())}


def _remote_archive(others: dict[str, dict]) -> dict:
    """The archive check of a run whose recorder ran on another host: not done here; the recorder's last metrics."""
    rec = others.get("recorder/0", {})
    return {"complete": None, "remote": True, "messages": int(rec.get("recorder/messages", 0)),
            "seq_gaps_total": int(rec.get("recorder/seq_gaps", 0)), "pieces": int(rec.get("recorder/pieces", 1)),
            "weights_skipped": int(rec.get("recorder/weights_skipped", 0)), "missing": {}, "seq_gaps": {}}


def format_summary(summary: dict) -> str:
    check = summary.get("archive_check", {})
    held = ("it holds every rollout the learner received" if check.get("complete")
            else f"it is MISSING messages the learner received: {check.get('missing')}")
    c = summary.get("collected")
    lines = ([f"collected {c['env_steps']:.0f} env steps ({c['episodes']:.0f} episodes) of {c['policy']!r} in "
              f"{summary['train_seconds']:.0f} s"] if c else
             [format_eval(summary["eval"], summary.get("eval_seed")),
              f"trained in {summary['train_seconds']:.0f} s; checkpoint: {summary['checkpoint']}"])
    if check.get("remote"):
        lines.append(f"archive: written by the recorder on another host ({check['messages']} messages and "
                     f"{check['seq_gaps_total']} sequence gaps by its last metrics); not checked here against "
                     "the learner's counts: compare with its recorder_summary.json there")
    else:
        lines.append(f"archive: {summary['archive']}  ({check.get('messages', 0)} messages; {held}; "
                     f"lanebus inspect {summary['archive']})")
    if check.get("pieces", 1) > 1 and not check.get("remote"):  # split or restarted: archive_index.py reads it whole
        lines.append(f"archive in {check['pieces']} pieces, listed in "
                     f"{RunFolder(Path(summary['archive']).parent).archive_index}")
    if check.get("weights_skipped"):
        lines.append(f"{check['weights_skipped']} weights broadcasts not archived (--record.weights-every)")
    if check.get("rejected_skipped"):
        lines.append(f"{check['rejected_skipped']} refused payloads counted but not archived (--record.rejected-per-min, "
                     "--record.rejected-mb-per-min)")
    if summary.get("rejected"):
        lines.append("rejected messages (counted, never used): " + "; ".join(
            f"{who}: " + ", ".join(f"{k} {v}" for k, v in reasons.items())
            for who, reasons in summary["rejected"].items()))
    return "\n".join(lines)
