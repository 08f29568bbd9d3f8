"""The recorder role: every message on ``lanebus/<run>/**`` into the run's MCAP archive.

The bytes are stored as they crossed the bus, on a channel named by their key,
with the protobuf schema of their type registered, so every message under a
schema decodes: a payload that does not decode as its key's type (or a Rollout
whose arrays do not hold together) goes, bytes unchanged, to the schema-less
channel of its family (``lanebus/<run>/rollout#rejected``; so is a rollout or
fitness key of an actor id the run does not accept) instead, and is counted: at most
``--record.rejected-per-min`` payloads and ``--record.rejected-mb-per-min`` MB per rejected channel and
minute are stored, the rest only counted (``rejected_skipped``; deploy/archive/recorder_limits.py). No
well-formed message is dropped (``--record.weights-every k`` keeps every k-th weights broadcast of a piece,
its first and last, and counts the others). The run's resolved config is every piece's ``config`` metadata; when it
finishes a piece the recorder adds ``counts`` (messages per channel), ``rejected`` (per rejected
channel and reason), ``rejected_skipped``, ``seq_gaps`` (per rollout and fitness key), ``skipped`` (weights
broadcasts not archived) and ``seq_next`` (where each key's sequence stands); at the end it writes the
whole archive's totals into ``recorder_summary.json``. It stops on STOP (which it archives too) or when
the launcher leaves, then finishes the open piece; and, its archive finished, with an error naming the free
space, once the archive's filesystem has less than ``--record.min-free-mb`` free (checked every second).

The archive is written in pieces (``common/archive/pieces.py``): ``archive.mcap``, then, after a split
(``--record.split-mb``, ``--record.split-s``) or a restart, ``archive_0001.mcap``, ... with
``archive-index.json`` listing them. A recorder started again on the same path (its predecessor
crashed) leaves every earlier piece as it is, takes the counts and sequence numbers of the archive so
far from their metadata (or, for a piece left unfinished, from its messages) and writes the next piece.

    summary = run_recorder(cfg, "runs/local/archive.mcap")
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

from lanebus.common.archive.mcap_file import ArchiveError, ArchiveWriter, read_messages, read_metadata
from lanebus.common.archive.pieces import ArchivePiece, PieceLog
from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus import keys, wire
from lanebus.common.bus.role import Role
from lanebus.common.bus.validation import MAX_SEQ_JUMP, accepted_actor_ids
from lanebus.common.config import RunConfig
from lanebus.common.config.options import dumps_json
from lanebus.deploy.archive.recorder_limits import DiskGuard, RejectedBudget

__all__ = ["Recorder", "run_recorder"]

log = logging.getLogger("lanebus.recorder")

UNKNOWN_REASON = "unknown_reason"  # a rejected payload in a piece whose recorder died before writing why


@contextmanager
def _interrupts_held():
    """SIGTERM and SIGINT wait until the block is done, then go through: a KeyboardInterrupt raised in the
    middle of finishing the archive would leave a torn file. Blocking the signals (pthread_sigmask) is not
    enough: the kernel delivers them to another thread (Zenoh's), and Python still runs the handler in the
    main thread. Handlers can only be set from the main thread; elsewhere (a recorder on a thread of a test
    or a tool) no signal reaches this code anyway."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    wanted = (signal.SIGTERM, signal.SIGINT)
    previous = {s: signal.signal(s, lambda signum, _frame: held.append(signum)) for s in wanted}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for s in dict.fromkeys(held):
            if callable(previous[s]):
                previous[s](s, None)  # raises the KeyboardInterrupt it would have raised


class Recorder(Role):
    role = "recorder"
    metrics_period = 2.0

    def __init__(self, cfg: RunConfig, path: str | Path, compression: str = "zstd", grace_s: float = 0.5,
                 ready: threading.Event | None = None):
        super().__init__(cfg, 0)
        self.path, self.compression, self.grace_s, self.ready = Path(path), compression, grace_s, ready
        self.archive: ArchiveWriter | None = None  # the open piece
        self.pieces: PieceLog | None = None
        self.piece = -1
        self.final_summary: dict = {}
        self._lock = threading.Lock()  # one message at a time: its checks, the counters, the piece it goes into
        self._closed = False
        self.counts: Counter[str] = Counter()  # what the whole archive holds per channel, earlier pieces included
        self.rejected: Counter[tuple[str, str]] = Counter()  # (archive channel, reason)
        self.next_seq: dict[str, int] = {}
        self.seq_gaps: Counter[str] = Counter()
        self.skipped: Counter[str] = Counter()  # weights broadcasts not archived (--record.weights-every)
        self.rejected_skipped: Counter[str] = Counter()  # refused payloads over the budget: counted, not archived
        rc = cfg.record
        self.budget = RejectedBudget(rc.rejected_per_min, rc.rejected_mb_per_min)
        self.disk = DiskGuard(self.path, rc.min_free_mb)
        self.disk_low = ""  # why the recorder stopped for want of disk space
        self.disk_skipped = 0  # messages that came after that, not archived
        self._held: tuple[str, bytes, int] | None = None  # the newest weights broadcast, not archived (yet)
        self._piece_weights = 0  # weights broadcasts received since the piece opened
        self._opened_at = 0.0
        self._at_open: tuple[Counter, ...] = (Counter(), Counter(), Counter(), Counter())
        split_bytes = int(cfg.record.split_mb * 1e6)  # small pieces get small chunks, so a piece ends near its size
        self._chunk_size = min(1 << 20, max(1 << 12, split_bytes // 8)) if split_bytes else 1 << 20

    def setup(self) -> None:
        self.actor_ids = accepted_actor_ids(self.cfg)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if why := self.disk.low(force=True):
            raise ArchiveError(f"{why}: the recorder did not start; free some space (or lower the margin)")
        self.pieces = PieceLog.resume(self.path, self.cfg.run)  # earlier recorders' pieces: read, never changed
        earlier = self.pieces.pieces()
        if earlier:
            self._restore(earlier)
            log.warning("recorder: the archive at %s already holds %d piece(s) (%s); writing the next one",
                        self.path, len(earlier), ", ".join(f"{p.path.name} {p.state}" for p in earlier))
        with self._lock:
            self._open_piece()

    # -- pieces --------------------------------------------------------------------------------
    def _restore(self, pieces: list[ArchivePiece]) -> None:
        """The counters of the archive so far: a finished piece's from its metadata, an unfinished one's from
        its messages (a rejected payload's reason went with its recorder: it counts as unknown_reason)."""
        for p in pieces:
            if p.state == "missing":
                log.warning("recorder: archive piece %s is listed but gone", p.path)
                continue
            md = read_metadata(p.path) if p.finished else {}
            if "counts" in md and "seq_next" in md:
                self.counts.update({k: int(v) for k, v in md["counts"].items()})
                for k, v in md["seq_next"].items():
                    self.next_seq[k] = max(self.next_seq.get(k, 0), int(v))
                self.seq_gaps.update({k: int(v) for k, v in md.get("seq_gaps", {}).items()})
            else:
                found: Counter[str] = Counter()
                for m in read_messages(p.path):
                    found[m.topic] += 1
                    if m.type_name in ("Rollout", "Fitness"):
                        try:
                            self._track_seq(m.topic, int(wire.decode(m.type_name, m.data).seq))
                        except wire.WireError:
                            pass
                self.counts.update(found)
                if not md:
                    for topic, n in found.items():
                        if topic.endswith(keys.REJECTED_SUFFIX):
                            self.rejected[(topic, UNKNOWN_REASON)] += n
            for channel, reasons in md.get("rejected", {}).items():
                for reason, n in json.loads(reasons).items():
                    self.rejected[(channel, reason)] += int(n)
            self.skipped.update({k: int(v) for k, v in md.get("skipped", {}).items()})
            self.rejected_skipped.update({k: int(v) for k, v in md.get("rejected_skipped", {}).items()})

    def _open_piece(self) -> None:
        k, path = self.pieces.next_piece()
        rc = self.cfg.record
        metadata = {"config": {"json": dumps_json(self.cfg)},
                    "run": {"name": self.cfg.run, "started": str(time.time())},
                    "piece": {"number": str(k), "session": str(self.pieces.session), "index": self.pieces.index.name,
                              "split_mb": f"{rc.split_mb:g}", "split_s": f"{rc.split_s:g}",
                              "weights_every": str(rc.weights_every)}}
        self.archive = ArchiveWriter(path, metadata=metadata, compression=self.compression,
                                     chunk_size=self._chunk_size, exclusive=True, sequence_start=dict(self.counts))
        self.archive.start_flush_timer()  # a killed recorder loses at most flush_seconds (1 s)
        self.pieces.opened(k)
        self.piece, self._opened_at, self._piece_weights = k, time.monotonic(), 0
        self._at_open = (Counter(self.rejected), Counter(self.seq_gaps), Counter(self.skipped),
                         Counter(self.rejected_skipped))

    def _due(self) -> str:
        """Why the open piece should end before the next message ('' if it should not)."""
        rc = self.cfg.record
        if self.archive.total == 0:
            return ""
        if rc.split_mb and self.archive.bytes_written >= rc.split_mb * 1e6:
            return "split_mb"
        if rc.split_s and time.monotonic() - self._opened_at >= rc.split_s:
            return "split_s"
        return ""

    def _close_piece(self, because: str) -> None:
        """Finish the open piece: its last weights broadcast if it was held back, then what it holds as
        metadata, the footer and summary, and its line in the index."""
        if self._held is not None:
            key, data, t = self._held
            self._held = None
            self._write(key, data, t)
        rejected0, gaps0, skipped0, rejected_skipped0 = self._at_open
        rejected: dict[str, dict[str, int]] = {}
        for (key, reason), n in sorted((self.rejected - rejected0).items()):
            rejected.setdefault(key, {})[reason] = n
        skipped = self.skipped - skipped0
        w = self.archive
        w.add_metadata("counts", {k: str(v) for k, v in sorted(w.counts.items())})
        w.add_metadata("rejected", {k: json.dumps(v) for k, v in rejected.items()})
        w.add_metadata("seq_gaps", {k: str(v) for k, v in sorted((self.seq_gaps - gaps0).items()) if v})
        w.add_metadata("skipped", {k: str(v) for k, v in sorted(skipped.items())})
        w.add_metadata("rejected_skipped",
                       {k: str(v) for k, v in sorted((self.rejected_skipped - rejected_skipped0).items())})
        w.add_metadata("seq_next", {k: str(v) for k, v in sorted(self.next_seq.items())})
        w.finish()
        self.pieces.closed(self.piece, because, w.start_ns, w.end_ns, w.total,
                           weights_skipped=sum(skipped.values()))

    def _reject(self, key: str, data: bytes, t: int, reason: str) -> None:
        """A refused payload: counted by reason, and its bytes archived raw while its channel's budget lasts."""
        channel = keys.rejected_channel(key)
        self.rejected[(channel, reason)] += 1
        if self.budget.take(channel, len(data)):
            self._write(channel, data, t, raw=True)
        else:
            self.rejected_skipped[channel] += 1

    def _write(self, key: str, data: bytes, log_time_ns: int, raw: bool = False) -> None:
        self.archive.add(key, data, log_time_ns, raw=raw)
        self.counts[key] += 1

    # -- messages ------------------------------------------------------------------------------
    def declare(self) -> None:
        self.bus.subscribe_raw(keys.everything(self.cfg.run), self._on_sample)
        if self.cfg.record.weights_every > 1:
            self.bus.watch_alive(keys.all_alive(self.cfg.run), self._on_alive)

    def _on_alive(self, key: str, alive: bool) -> None:
        """A learner that leaves (crashed) has its last broadcast archived now: a restarted learner reads the
        archive's newest version to publish above it."""
        if not alive and keys.alive_role(key)[0] == "learner":
            with self._lock:
                if self._held is not None and not self._closed:
                    key, data, t = self._held
                    self._held = None
                    self._write(key, data, t)

    def _track_seq(self, key: str, seq: int) -> None:
        expected = self.next_seq.get(key, 0)
        if seq <= expected + MAX_SEQ_JUMP:  # a number far ahead is forged or garbage (archived, but no gap of the run)
            self.seq_gaps[key] += max(seq - expected, 0)
            self.next_seq[key] = max(expected, seq + 1)

    def _check(self, key: str, data: bytes) -> str:
        """'' if ``data`` decodes as ``key``'s type (and a Rollout holds together, from an actor id the
        run accepts), else the reason. Called with the lock held."""
        actor = keys.key_actor_id(key)
        if actor is not None and actor >= self.actor_ids:
            return "unknown_actor"
        try:
            msg = wire.decode(keys.message_type(key), data)
            if isinstance(msg, wire.Rollout):
                wire.rollout_arrays(msg)
        except wire.WireError as exc:
            return exc.kind
        except ValueError:  # nothing known raises one; a payload must never vanish from the archive uncounted
            return "bad_value"
        if isinstance(msg, (wire.Rollout, wire.Fitness)):
            self._track_seq(key, int(msg.seq))
        return ""

    def _weights(self, key: str, data: bytes, t: int) -> None:
        """--record.weights-every k: broadcasts 0, k, 2k, ... of the piece are archived; the newest one is
        held back and archived when the piece closes, so the piece's last is kept too; the rest are counted."""
        n, self._piece_weights = self._piece_weights, self._piece_weights + 1
        if self._held is not None:  # a newer broadcast came: the held one is skipped for good
            self.skipped[self._held[0]] += 1
            self._held = None
        if n % self.cfg.record.weights_every == 0:
            self._write(key, data, t)
        else:
            self._held = (key, data, t)

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        with self._lock:  # log times follow file order (a held-back weights broadcast aside), piece after piece
            t = time.time_ns()
            if self._closed:
                return
            if self.disk_low:  # stopping for want of space: what is still in flight is counted, not written
                self.disk_skipped += 1
                return
            because = self._due()
            if because:
                self._close_piece(because)
                self._open_piece()
            try:
                keys.message_type(key)
            except ValueError as exc:  # not a lanebus data key: no schema to store it under
                self.bus.drops.drop("unknown_key", key, str(exc))
                self._reject(key, data, t, "unknown_key")
                return
            reason = self._check(key, data)
            if reason:
                self._reject(key, data, t, reason)
            elif key == keys.weights(self.cfg.run) and self.cfg.record.weights_every > 1:
                self._weights(key, data, t)
            else:
                self._write(key, data, t)

    def metrics(self) -> dict[str, float]:
        with self._lock:
            entries = self.pieces.data["pieces"]
            size = sum(int(e.get("bytes") or 0) for e in entries if e.get("state") != "open")
            if self.archive is not None and any(e.get("state") == "open" for e in entries):
                size += self.archive.bytes_written  # the open piece, up to its last finished chunk
            return {"recorder/messages": float(sum(self.counts.values())), "recorder/channels": float(len(self.counts)),
                    "recorder/rejected": float(sum(self.rejected.values())),
                    "recorder/rejected_skipped": float(sum(self.rejected_skipped.values())),
                    "recorder/pieces": float(len(entries)), "recorder/bytes": float(size),
                    "recorder/seq_gaps": float(sum(self.seq_gaps.values())),
                    "recorder/weights_skipped": float(sum(self.skipped.values()))}

    def loop(self) -> None:
        if self.ready is not None:
            self.ready.set()
        while not self.stop.wait(0.2):
            self.tick()
            if why := self.disk.low():
                with self._lock:
                    self.disk_low = f"{why}: the recorder finished its archive and stopped"
                log.error("recorder: %s", self.disk_low)
                self.request_stop("the archive's filesystem is nearly full")
        if not self.disk_low:
            time.sleep(self.grace_s)  # messages already in flight from other roles

    def summary(self) -> dict:
        """The whole archive: every piece, those of earlier recorders of the run included."""
        with self._lock:
            rejected: dict[str, dict[str, int]] = {}
            for (key, reason), n in sorted(self.rejected.items()):
                rejected.setdefault(key, {})[reason] = n
            return {"counts": dict(sorted(self.counts.items())), "rejected": rejected,
                    "seq_gaps": {k: v for k, v in sorted(self.seq_gaps.items()) if v},
                    "skipped": dict(sorted(self.skipped.items())), "weights_every": self.cfg.record.weights_every,
                    "rejected_skipped": dict(sorted(self.rejected_skipped.items())),
                    **({"disk_low": self.disk_low, "disk_skipped": self.disk_skipped} if self.disk_low else {}),
                    "pieces": [e["file"] for e in self.pieces.data["pieces"]], "index": self.pieces.index.name}

    def finish(self) -> dict:
        self.publish_metrics(final=True)
        time.sleep(0.05)  # our own last metrics message, archived too
        return self.summary()

    def before_close(self) -> None:
        """The archive is finished before the bus closes: a process that dies in Zenoh's close (its router
        gone with a killed launcher) or never returns from it still leaves a finished archive. Whatever
        arrives after this is not archived (STOP's grace period has passed)."""
        self.teardown()

    def teardown(self) -> None:
        """Finish the archive (a no-op after before_close(); the one place it happens when the bus never
        opened) and give back the folder's lock."""
        if self.archive is None:
            if self.pieces is not None:
                self.pieces.close()
            return
        try:
            with _interrupts_held():
                self._finish_archive()
        finally:
            self.pieces.close()

    def _finish_archive(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._close_piece("stop")
            self._closed = True
        self.final_summary = self.summary()
        RunFolder(self.path.parent).recorder_summary.write_text(json.dumps(self.final_summary, indent=2))
        log.info("recorder wrote %d messages to %s (%d pieces)", sum(self.counts.values()), self.path,
                 len(self.final_summary["pieces"]))


def run_recorder(cfg: RunConfig, path: str | Path, compression: str = "zstd", grace_s: float = 0.5,
                 ready: threading.Event | None = None) -> dict:
    """Record until STOP (or the launcher leaves) into the archive whose first piece is ``path`` (a later
    recorder of the same path adds pieces); returns the whole archive's summary (counts per channel,
    rejected payloads, sequence gaps, skipped weights, pieces). ArchiveError, its archive finished, if it
    stopped for want of disk space (--record.min-free-mb)."""
    recorder = Recorder(cfg, path, compression, grace_s, ready)
    recorder.run()
    if recorder.disk_low:  # its archive is finished; the exit code says the run lost its recorder
        raise ArchiveError(f"{recorder.disk_low}; free some space (or lower the margin) and start it again: it "
                           "writes the next piece")
    return recorder.final_summary
