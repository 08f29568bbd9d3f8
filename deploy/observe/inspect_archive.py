"""``lanebus inspect``: what an MCAP archive holds, readable at a glance.

Per channel its schema, messages, rate (messages/s over the archive's span) and size; per producer of
sequence-numbered messages (a rollout key's actor process, told apart by ``actor_epoch``, or a fitness
key) the numbers missing between its first and last and those repeated; the policy versions in weights,
rollout, generation and fitness messages; the run config the recorder stored as ``config`` metadata;
whether the writer finished the file. An unfinished file is read to its last complete record; a truncated
or corrupt one is an ArchiveError, one line (``lanebus recover`` keeps what comes before the damage).

    print(inspect_archive("runs/local-.../archive.mcap"))
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from lanebus.common.archive.mcap_file import check_archive, finished_cleanly, read_messages, read_metadata, summarize
from lanebus.common.bus import keys, wire
from lanebus.common.bus.validation import MAX_SEQ_JUMP

__all__ = ["inspect_archive"]

# the field of each message type that holds a policy version (a search generation is one too)
VERSION_FIELD = {"Weights": "version", "Rollout": "policy_version", "Generation": "generation",
                 "Fitness": "generation"}
SEQUENCED = ("Rollout", "Fitness")


@dataclass
class Sequence:
    """One producer's sequence numbers. ``missing``: numbers between the first and the last never seen;
    ``repeated``: one at or below a number already seen; ``far``: a jump of more than MAX_SEQ_JUMP (forged
    or garbage, as the recorder and the learner judge it), counted apart and not followed."""

    messages: int = 0
    first: int = -1
    last: int = -1
    missing: int = 0
    repeated: int = 0
    far: int = 0

    def add(self, seq: int) -> None:
        self.messages += 1
        if self.first < 0:
            self.first = self.last = seq
        elif seq <= self.last:
            self.repeated += 1
        elif seq - self.last > MAX_SEQ_JUMP:
            self.far += 1
        else:
            self.missing += seq - self.last - 1
            self.last = seq


def _decoded(path: str | Path) -> tuple[dict[tuple[str, int], Sequence], dict[str, set[int]]]:
    """Sequences per (channel, actor_epoch) and the policy versions seen per family."""
    sequences: dict[tuple[str, int], Sequence] = {}
    versions: dict[str, set[int]] = {}
    for m in read_messages(path, strict=True):
        if m.type_name not in VERSION_FIELD:
            continue
        try:
            msg = wire.decode(m.type_name, m.data)
        except wire.WireError:
            continue
        versions.setdefault(keys.family(m.topic), set()).add(int(getattr(msg, VERSION_FIELD[m.type_name])))
        if m.type_name in SEQUENCED:
            producer = (m.topic, int(msg.actor_epoch) if m.type_name == "Rollout" else 0)
            sequences.setdefault(producer, Sequence()).add(int(msg.seq))
    return sequences, versions


def _labels(sequences: dict[tuple[str, int], Sequence]) -> dict[tuple[str, int], str]:
    """The channel, and the process's start time where one channel had several processes (restarts)."""
    epochs: dict[str, int] = {}
    for topic, _ in sequences:
        epochs[topic] = epochs.get(topic, 0) + 1
    return {(topic, epoch): topic if epochs[topic] == 1 else
            f"{topic} @{time.strftime('%H:%M:%S', time.localtime(epoch / 1e9))}.{epoch // 1_000_000 % 1000:03d}"
            for topic, epoch in sequences}


def _config(metadata: dict[str, dict[str, str]]) -> dict | None:
    try:
        return json.loads(metadata["config"]["json"])
    except (KeyError, TypeError, ValueError):
        return None


def _run_line(config: dict | None) -> str:
    if not isinstance(config, dict):
        return "-"
    env = config.get("env")
    env_id = env.get("id") if isinstance(env, dict) else env
    return (f"{config.get('run', '-')}: algo {config.get('algo', '-')}, env {env_id or '-'}, steps "
            f"{config.get('steps', '-')}, actors {config.get('actors', '-')}, seed {config.get('seed', '-')}")


def inspect_archive(path: str | Path, as_json: bool = False) -> str:
    if not Path(path).is_file():
        raise FileNotFoundError(f"archive {str(path)!r} does not exist")
    check_archive(path)  # ArchiveError, one line, for a truncated or corrupt file
    finished = finished_cleanly(path)
    s = summarize(path, strict=True)
    metadata = read_metadata(path)
    config = _config(metadata)
    sequences, versions = _decoded(path)
    labels = _labels(sequences)
    for ch in s.channels.values():
        ch["rate_per_s"] = ch["messages"] / s.duration_s if s.duration_s > 0 else None
    version_ranges = {f: {"min": min(v), "max": max(v), "distinct": len(v)} for f, v in sorted(versions.items())}
    if as_json:
        return json.dumps({"path": s.path, "finished": finished, "messages": s.messages, "bytes": s.bytes,
                           "start_ns": s.start_ns, "end_ns": s.end_ns, "duration_s": s.duration_s,
                           "channels": s.channels, "config": config, "versions": version_ranges,
                           "sequences": {labels[p]: {"channel": p[0], "actor_epoch": p[1], **asdict(q)}
                                         for p, q in sorted(sequences.items())},
                           "metadata": metadata}, indent=2)
    when = "-" if s.start_ns is None else time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(s.start_ns / 1e9))
    shown_versions = ", ".join(f"{f} {r['min']}..{r['max']} ({r['distinct']} distinct)"
                               for f, r in version_ranges.items())
    lines = [f"archive:   {s.path}",
             "finished:  " + ("yes" if finished else f"NO: the writer never finished it; every complete chunk is read "
                                                      f"below, and `lanebus recover {s.path}` writes a finished copy"),
             f"messages:  {s.messages} ({s.bytes / 1e6:.2f} MB of payload)",
             f"time span: {s.duration_s:.1f} s from {when}", f"run:       {_run_line(config)}",
             f"versions:  {shown_versions or '-'}", f"metadata:  {', '.join(s.metadata) or '-'}",
             "", f"{'channel':<44} {'schema':<18} {'messages':>9} {'msg/s':>8} {'MB':>8}"]
    for topic in sorted(s.channels):
        ch = s.channels[topic]
        rate = "-" if ch["rate_per_s"] is None else f"{ch['rate_per_s']:.2f}"
        lines.append(f"{topic:<44} {ch['schema']:<18} {ch['messages']:>9} {rate:>8} {ch['bytes'] / 1e6:>8.2f}")
    if sequences:
        lines += ["", ("sequence numbers per producer (missing: never seen between its first and last; @: the start "
                       "of each actor process where a key had several)"),
                  f"{'producer':<57} {'first':>7} {'last':>7} {'missing':>8} {'repeated':>8}"]
        for p, q in sorted(sequences.items()):
            lines.append(f"{labels[p]:<57} {q.first:>7} {q.last:>7} {q.missing:>8} {q.repeated:>8}"
                         + (f"  ({q.far} far ahead, > {MAX_SEQ_JUMP}: not followed)" if q.far else ""))
    return "\n".join(lines)
