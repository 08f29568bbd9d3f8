"""A run's archive in pieces: their names, the index file that lists them, and reading them back as one.

    runs/<run>-<timestamp>/
        archive.mcap          piece 0: the whole archive of a run that was neither split nor restarted
        archive_0001.mcap     piece 1, 2, ...: the next pieces, after a split (--record.split-mb,
        archive_0002.mcap     --record.split-s) or when a recorder is started again for the same folder
        archive-index.json    the pieces in order: file, state, log-time span, messages, bytes, which
                              recorder session wrote each and why it was closed

Every piece is an MCAP file of its own, with the run config in its metadata and the schemas of its
channels, so each one reads without the others. A piece's ``state`` is ``open`` (its recorder is writing
it, or died before anyone looked), ``finished`` (footer and summary written) or ``unfinished`` (its
recorder was killed: no footer, every complete chunk still reads, ``lanebus recover`` makes a finished
copy). The recorder rewrites the index (a temp file, then ``os.replace``) every time it opens or finishes
a piece. A piece an index does not list (an archive from before pieces, or a recorder killed between
creating a piece and listing it) is found on disk by its name.

    for m in read_archive("runs/local-20261214-120000"):   # every piece, one stream in log-time order
        print(m.topic, m.log_time_ns)
    [p.path.name for p in archive_pieces("runs/local-20261214-120000/archive.mcap")]
"""

from __future__ import annotations

import heapq
import json
import os
import re
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from lanebus.common.archive.mcap_file import (
    ArchivedMessage,
    ArchiveError,
    finished_cleanly,
    read_messages,
)
from lanebus.common.archive.run_folder import ARCHIVE_NAME

__all__ = ["INDEX_FORMAT", "ArchivePiece", "PieceLog", "archive_base", "archive_pieces", "index_path", "load_index",
           "piece_number", "piece_path", "read_archive", "write_index"]

INDEX_FORMAT = 1
INDEX_SUFFIX = "-index.json"
REORDER_WINDOW_NS = 5_000_000_000  # an unfinished piece is read as written; messages this late are put in order


def piece_path(base: str | Path, k: int) -> Path:
    """Piece ``k`` of the archive whose piece 0 is ``base``: ``archive.mcap``, ``archive_0001.mcap``, ...

    Names sort in piece order ('_' sorts after '.'), so ``sorted(folder.glob("archive*.mcap"))`` lists the
    pieces in order (``lanebus recover``'s ``*.recovered.mcap`` aside)."""
    base = Path(base)
    return base if k == 0 else base.with_name(f"{base.stem}_{k:04d}{base.suffix}")


def index_path(base: str | Path) -> Path:
    """The index beside piece 0: ``archive.mcap`` -> ``archive-index.json``."""
    base = Path(base)
    return base.with_name(base.stem + INDEX_SUFFIX)


def piece_number(base: str | Path, path: str | Path) -> int | None:
    """Which piece of ``base``'s archive ``path`` is, or None if its name is not one of them."""
    base, path = Path(base), Path(path)
    if path.parent != base.parent:
        return None
    if path.name == base.name:
        return 0
    m = re.fullmatch(re.escape(base.stem) + r"_(\d{4,})" + re.escape(base.suffix), path.name)
    return int(m.group(1)) if m and int(m.group(1)) > 0 else None


def archive_base(where: str | Path) -> Path:
    """Piece 0 of the archive that ``where`` names: a run folder, an index file, piece 0 or any later piece."""
    where = Path(where)
    if where.is_dir():
        return where / ARCHIVE_NAME
    if where.name.endswith(INDEX_SUFFIX):
        base = load_index(where).get("base") or where.name[: -len(INDEX_SUFFIX)] + ".mcap"
        return where.with_name(Path(base).name)
    m = re.fullmatch(r"(.+)_(\d{4,})(\.[^.]+)", where.name)
    if m and index_path(where.with_name(m.group(1) + m.group(3))).exists():
        return where.with_name(m.group(1) + m.group(3))
    return where


def load_index(path: str | Path) -> dict:
    """The index file's contents; ArchiveError if it is not one."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ArchiveError(f"{str(path)!r} is not a readable archive index: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("pieces"), list):
        raise ArchiveError(f"{str(path)!r} is not an archive index (no 'pieces' list)")
    return data


def write_index(path: str | Path, data: dict) -> None:
    """Write the index atomically: readers see the old one or the new one, never half of either."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(json.dumps(data, indent=2) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


@dataclass(frozen=True)
class ArchivePiece:
    piece: int
    path: Path
    state: str  # open | finished | unfinished | missing (listed, but the file is gone)
    start_ns: int | None = None
    end_ns: int | None = None
    messages: int | None = None
    bytes: int | None = None
    session: int | None = None
    closed_because: str = ""

    @property
    def finished(self) -> bool:
        return self.state == "finished"


def _state_on_disk(path: Path) -> str:
    if not path.exists():
        return "missing"
    try:
        return "finished" if finished_cleanly(path) else "unfinished"
    except ArchiveError:  # not even the magic: a recorder killed as it created the file
        return "unfinished"


def _piece(base: Path, entry: dict) -> ArchivePiece:
    path = base.parent / Path(entry["file"]).name
    state = entry.get("state", "open")
    if not path.exists():
        state = "missing"
    return ArchivePiece(int(entry["piece"]), path, state, entry.get("start_ns"), entry.get("end_ns"),
                        entry.get("messages"), entry.get("bytes"), entry.get("session"),
                        entry.get("closed_because", ""))


def _entries(base: Path) -> tuple[dict | None, dict[int, dict]]:
    """The index (None if there is none) and its entries by piece number, plus the pieces on disk it does not
    list (state as found on disk)."""
    idx = index_path(base)
    data = load_index(idx) if idx.exists() else None
    entries = {int(e["piece"]): dict(e) for e in (data or {}).get("pieces", [])}
    for path in base.parent.glob(f"{_glob_escape(base.stem)}*{_glob_escape(base.suffix)}"):
        k = piece_number(base, path)
        if k is not None and k not in entries:
            entries[k] = {"piece": k, "file": path.name, "state": _state_on_disk(path)}
    return data, entries


def _glob_escape(text: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", text)


def archive_pieces(where: str | Path) -> list[ArchivePiece]:
    """The pieces of the archive ``where`` names (a run folder, its index, or a piece), in order.

    An archive written before pieces (one ``archive.mcap``, no index) is one piece. FileNotFoundError if
    there is none."""
    base = archive_base(where)
    _data, entries = _entries(base)
    if not entries:
        raise FileNotFoundError(f"archive {str(base)!r} does not exist (nor {index_path(base).name})")
    return [_piece(base, entries[k]) for k in sorted(entries)]


def _finished_piece_messages(path: Path, topics: set[str] | None) -> Iterator[ArchivedMessage]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, m in reader.iter_messages(topics=sorted(topics) if topics is not None else None,
                                                       log_time_order=True):
            name = schema.name.rpartition(".")[2] if schema else "raw"
            yield ArchivedMessage(channel.topic, name, m.log_time, m.publish_time, m.sequence, bytes(m.data))


def _in_log_time_order(messages: Iterable[ArchivedMessage], window_ns: int = REORDER_WINDOW_NS
                       ) -> Iterator[ArchivedMessage]:
    """File order put into log-time order for messages at most ``window_ns`` late (writer threads' jitter)."""
    heap: list[tuple[int, int, ArchivedMessage]] = []
    newest = None
    for n, m in enumerate(messages):
        heapq.heappush(heap, (m.log_time_ns, n, m))
        newest = m.log_time_ns if newest is None else max(newest, m.log_time_ns)
        while heap and heap[0][0] < newest - window_ns:
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


def _piece_messages(piece: ArchivePiece, topics: set[str] | None) -> Iterator[ArchivedMessage]:
    if piece.state == "finished":
        try:  # the summary's chunk index gives exact log-time order
            with open(piece.path, "rb") as f:
                ok = make_reader(f).get_summary() is not None
        except (McapError, EOFError, ValueError, StopIteration):
            ok = False
        if ok:
            yield from _finished_piece_messages(piece.path, topics)
            return
    yield from _in_log_time_order(read_messages(piece.path, topics))


def read_archive(where: str | Path, topics: set[str] | None = None) -> Iterator[ArchivedMessage]:
    """Every message of every piece of the archive ``where`` names (a run folder, its index, or a piece; one
    plain .mcap file is an archive of one piece), as one stream in log-time order. Unfinished pieces give
    every complete chunk, as :func:`lanebus.common.archive.mcap_file.read_messages` does."""
    pieces = [p for p in archive_pieces(where) if p.state != "missing"]
    return heapq.merge(*(_piece_messages(p, topics) for p in pieces), key=lambda m: m.log_time_ns)


class PieceLog:
    """The writing side of the index: the pieces one archive is written in, opened and finished in order.

    :meth:`resume` reads what an earlier recorder of the same archive left (files are only read, never
    changed) and settles every piece it left ``open`` as ``finished`` or ``unfinished``; :meth:`next_piece`
    names a piece no file holds yet; :meth:`opened` and :meth:`closed` record it, each rewriting the index.
    One writer per folder: :meth:`resume` takes an exclusive ``flock`` on the folder (the kernel lets go of
    it when the process dies, however it dies) and :meth:`close` gives it back."""

    def __init__(self, base: str | Path, run: str, data: dict | None = None):
        self.base = Path(base)
        self.index = index_path(self.base)
        self.run = run
        self.data = data or {"format": INDEX_FORMAT, "run": run, "base": self.base.name, "sessions": 0,
                             "pieces": []}
        self._lock_fd: int | None = None

    def _lock(self) -> None:
        if not sys.platform.startswith("linux"):
            return
        import fcntl

        fd = os.open(self.base.parent, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ArchiveError(f"another recorder is writing the archive in {str(self.base.parent)!r}; one "
                               "recorder per run folder") from None
        self._lock_fd = fd

    def close(self) -> None:
        """Give back the folder's lock (a dead process's goes by itself)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    @classmethod
    def resume(cls, base: str | Path, run: str) -> PieceLog:
        """The archive at ``base`` as it is, with one more recorder session counted; ArchiveError if it is
        another run's archive or another recorder is writing in the folder."""
        base = Path(base)
        log = cls(base, run)
        log._lock()
        try:
            log._settle()
        except BaseException:
            log.close()
            raise
        return log

    def _settle(self) -> None:
        base, run = self.base, self.run
        data, entries = _entries(base)
        if data is not None and data.get("run") not in (None, run):
            raise ArchiveError(f"{str(base)!r} is the archive of run {data.get('run')!r}, not {run!r}: "
                               "give the recorder another path")
        for e in entries.values():
            path = base.parent / Path(e["file"]).name
            if e.get("state") in (None, "open") or "messages" not in e:
                e["state"] = _state_on_disk(path)
                if e["state"] != "missing":
                    e.update(_scan(path))
                    e.setdefault("closed_because", "found" if e["state"] == "finished" else "recorder died")
        self.data = {"format": INDEX_FORMAT, "run": run, "base": base.name,
                     "sessions": int((data or {}).get("sessions", 0)) + 1,
                     "pieces": [entries[k] for k in sorted(entries)]}
        if entries or data is not None:
            self._write()

    @property
    def session(self) -> int:
        """This recorder's session: 0 for the first recorder of the archive, 1 after its first restart, ..."""
        return max(int(self.data["sessions"]) - 1, 0)

    def pieces(self) -> list[ArchivePiece]:
        return [_piece(self.base, e) for e in self.data["pieces"]]

    def next_piece(self) -> tuple[int, Path]:
        """The next piece's number and path: after every piece listed or on disk."""
        k = max((int(e["piece"]) + 1 for e in self.data["pieces"]), default=0)
        while piece_path(self.base, k).exists():
            k += 1
        return k, piece_path(self.base, k)

    def _entry(self, k: int) -> dict:
        return next(e for e in self.data["pieces"] if int(e["piece"]) == k)

    def opened(self, k: int, **extra) -> None:
        self.data["pieces"].append({"piece": k, "file": piece_path(self.base, k).name, "state": "open",
                                    "session": self.session, "opened_at": time.time(), **extra})
        self._write()

    def closed(self, k: int, because: str, start_ns: int | None, end_ns: int | None, messages: int,
               **extra) -> None:
        e = self._entry(k)
        path = piece_path(self.base, k)
        e.update({"state": "finished" if finished_cleanly(path) else "unfinished", "closed_at": time.time(),
                  "closed_because": because, "start_ns": start_ns, "end_ns": end_ns, "messages": messages,
                  "bytes": path.stat().st_size, **extra})
        self._write()

    def _write(self) -> None:
        self.data["updated_at"] = time.time()
        write_index(self.index, self.data)


def _scan(path: Path) -> dict:
    """Log-time span, messages and bytes of a piece, read from its messages."""
    start = end = None
    n = 0
    for m in read_messages(path):
        n += 1
        start = m.log_time_ns if start is None else min(start, m.log_time_ns)
        end = m.log_time_ns if end is None else max(end, m.log_time_ns)
    return {"start_ns": start, "end_ns": end, "messages": n, "bytes": path.stat().st_size}
