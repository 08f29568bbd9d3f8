"""MCAP archives of the bus: every message, its key as the channel, protobuf schemas registered.

Writing: start, register, add, finish (:class:`ArchiveWriter`). Reading streams
records, so an archive whose writer was killed before ``finish()`` still gives
back every complete chunk (:func:`read_messages`).

    with ArchiveWriter("run.mcap", metadata={"config": {"json": "..."}}) as w:
        w.add("lanebus/demo/metrics/actor/0", payload_bytes, log_time_ns)
    for m in read_messages("run.mcap"):
        print(m.topic, m.type_name, len(m.data))
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mcap.exceptions import McapError
from mcap.reader import FOOTER_SIZE, make_reader
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from lanebus.common.bus import keys
from lanebus.common.bus.wire import MESSAGE_TYPES

__all__ = ["RAW_ENCODING", "ArchiveError", "ArchiveWriter", "check_archive", "check_magic", "channel_counts", "finished_cleanly", "recover", "ArchivedMessage", "ArchiveSummary", "read_messages", "read_metadata",
           "summarize", "COMPRESSIONS"]

RAW_ENCODING = "application/octet-stream"  # channels of payloads that did not decode: bytes as they came

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class ArchiveWriter:
    """Writes bus messages to one MCAP file; thread-safe; flushes a chunk at least every
    ``flush_seconds`` so a crash loses at most that much."""

    def __init__(self, path: str | Path, metadata: dict[str, dict[str, str]] | None = None,
                 compression: str = "zstd", chunk_size: int = 1 << 20, flush_seconds: float = 1.0,
                 exclusive: bool = False, sequence_start: dict[str, int] | None = None):
        """``exclusive``: FileExistsError rather than overwrite ``path``; ``sequence_start``: the first MCAP
        sequence number per channel (a later piece of a split archive goes on counting)."""
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression={compression!r} is not valid; choose one of {list(COMPRESSIONS)}")
        self.path = Path(path)
        self._file = open(self.path, "xb" if exclusive else "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self._writer.start(profile="", library="lanebus")
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._sequence_start = dict(sequence_start or {})
        self.start_ns: int | None = None  # the log-time span of what was added
        self.end_ns: int | None = None
        self._flush_seconds = flush_seconds
        self._last_flush = time.monotonic()
        self._finished = False
        for name, data in (metadata or {}).items():
            self._writer.add_metadata(name, data)

    def __enter__(self) -> "ArchiveWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.finish()

    def _channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            type_name = keys.message_type(topic)
            schema = self._schemas.get(type_name)
            if schema is None:
                cls = MESSAGE_TYPES[type_name]
                schema = self._writer.register_schema(
                    name=cls.DESCRIPTOR.full_name, encoding=SchemaEncoding.Protobuf,
                    data=build_file_descriptor_set(cls).SerializeToString())
                self._schemas[type_name] = schema
            channel = self._writer.register_channel(topic=topic, message_encoding=MessageEncoding.Protobuf,
                                                    schema_id=schema)
            self._channels[topic] = channel
        return channel

    def _raw_channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._writer.register_channel(topic=topic, message_encoding=RAW_ENCODING, schema_id=0)
            self._channels[topic] = channel
        return channel

    def add(self, topic: str, data: bytes, log_time_ns: int | None = None, publish_time_ns: int | None = None,
            raw: bool = False) -> None:
        """Append one message; ``topic`` must be a lanebus data key (its type picks the schema), or with
        ``raw`` any channel name, stored without a schema (payloads that failed to decode)."""
        now = time.time_ns()
        with self._lock:
            if self._finished:
                raise RuntimeError(f"archive {self.path} is finished")
            channel = self._raw_channel(topic) if raw else self._channel(topic)
            n = self.counts.get(topic, 0)
            log_time = log_time_ns or now
            self._writer.add_message(channel_id=channel, log_time=log_time,
                                     publish_time=publish_time_ns or log_time, data=data,
                                     sequence=self._sequence_start.get(topic, 0) + n)
            self.counts[topic] = n + 1
            self.start_ns = log_time if self.start_ns is None else min(self.start_ns, log_time)
            self.end_ns = log_time if self.end_ns is None else max(self.end_ns, log_time)
            if time.monotonic() - self._last_flush > self._flush_seconds:
                self._writer.flush()
                self._last_flush = time.monotonic()

    def flush_if_due(self) -> None:
        """Flush the open chunk if ``flush_seconds`` passed since the last flush."""
        with self._lock:
            if not self._finished and time.monotonic() - self._last_flush > self._flush_seconds:
                self._writer.flush()
                self._last_flush = time.monotonic()

    def start_flush_timer(self, period: float = 0.2) -> None:
        """Call :meth:`flush_if_due` every ``period`` seconds until :meth:`finish`, so a quiet bus still gets
        its last messages onto disk. It runs on its own thread: a KeyboardInterrupt (SIGTERM) raised in the
        main thread can never cut a chunk in half."""

        def run() -> None:
            while not self._finished:
                time.sleep(period)
                self.flush_if_due()

        threading.Thread(target=run, name="archive-flush", daemon=True).start()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        with self._lock:
            self._writer.add_metadata(name, data)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def bytes_written(self) -> int:
        """Bytes of the file so far (finished chunks; the open chunk is not in it yet)."""
        return self._file.tell() if not self._file.closed else self.path.stat().st_size

    def finish(self) -> None:
        with self._lock:
            if self._finished:
                return
            self._finished = True
            self._writer.finish()
            self._file.close()


@dataclass(frozen=True)
class ArchivedMessage:
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


def _records(path: str | Path, strict: bool = False, chunks: bool = False) -> Iterator[object]:
    """Every complete record, chunks opened (unless ``chunks``); stops quietly at a cut-off end (a writer that
    never finished). ``strict``: CRCs checked, and ArchiveError (one line) for a file that is not MCAP, breaks
    off inside a record (a truncated copy) or holds one that does not parse; an end between records is
    still an unfinished file, not an error."""
    if strict:
        check_magic(path)
    size = Path(path).stat().st_size
    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=strict, record_size_limit=None)
        end = len(MCAP_MAGIC)  # where the last complete record ends
        try:
            for record in reader.records:
                if isinstance(record, Chunk) and not chunks:
                    yield from breakup_chunk(record, validate_crc=strict)
                else:
                    yield record
                end = f.tell()
        except Exception as exc:  # noqa: BLE001 -- bad bytes raise McapError, EOFError, struct.error, zstd's...
            if strict and end < size:
                raise ArchiveError(_broken_at(path, end, size, f.tell() >= size, exc)) from None


def _broken_at(path: str | Path, end: int, size: int, ran_out: bool, exc: Exception) -> str:
    what = (f"it ends inside the record at byte {end:,} of {size:,} (a truncated copy, or a writer killed "
            f"mid-write)" if ran_out else
            f"the record at byte {end:,} of {size:,} is corrupt ({type(exc).__name__}: {exc})".replace("\n", " "))
    return f"archive {str(path)!r} is cut off or corrupt: {what}; `lanebus recover` keeps every message before it"


def read_messages(path: str | Path, topics: set[str] | None = None, strict: bool = False) -> Iterator[ArchivedMessage]:
    """Messages in file order (log-time order per writer); schema names come from the file. ``strict``: a
    truncated or corrupt file raises ArchiveError where it breaks off (see :func:`check_archive`)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in _records(path, strict):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            ch = channels.get(record.channel_id)
            if ch is None or (topics is not None and ch.topic not in topics):
                continue
            schema = schemas.get(ch.schema_id)
            name = schema.name.rpartition(".")[2] if schema else "raw"
            yield ArchivedMessage(ch.topic, name, record.log_time, record.publish_time, record.sequence,
                                  bytes(record.data))


MCAP_MAGIC = b"\x89MCAP0\r\n"


class ArchiveError(ValueError):
    """A file that is not an MCAP archive at all, or is cut off or corrupt; the message says what was found."""


def check_magic(path: str | Path) -> None:
    """ArchiveError, one line, unless ``path`` starts as an MCAP file does."""
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise ArchiveError(f"{str(path)!r} is not an MCAP file (it starts with {head[:8]!r}, not {MCAP_MAGIC!r})")


def check_archive(path: str | Path) -> None:
    """ArchiveError, one line, if ``path`` is not MCAP, breaks off inside a record (a truncated copy) or fails
    its data CRC; reads every record without opening chunks, so it is quick. A file that ends between records
    (a killed writer's) passes: what it holds is readable. A chunk that fails to open shows when a strict
    reader opens it."""
    for _ in _records(path, strict=True, chunks=True):
        pass


def channel_counts(path: str | Path) -> dict[str, int] | None:
    """Messages per channel from a finished file's summary, without reading its data; None if it has none."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 -- an unfinished or broken file has no summary to read
        return None
    if summary is None or summary.statistics is None:
        return None
    counts: dict[str, int] = {}
    for channel_id, n in summary.statistics.channel_message_counts.items():
        topic = summary.channels[channel_id].topic
        counts[topic] = counts.get(topic, 0) + n
    return counts


def finished_cleanly(path: str | Path) -> bool:
    """Whether the writer finished the file: a footer and the closing magic are there (read from the file's
    end, where a finished MCAP file keeps them, so a big archive is not read through)."""
    check_magic(path)
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < 2 * len(MCAP_MAGIC) + FOOTER_SIZE:
            return False
        f.seek(-len(MCAP_MAGIC), 2)
        if f.read() != MCAP_MAGIC:
            return False
        f.seek(-(FOOTER_SIZE + len(MCAP_MAGIC)), 2)
        try:
            return isinstance(next(StreamReader(f, skip_magic=True).records), Footer)
        except (McapError, EOFError, ValueError, StopIteration):
            return False


def recover(broken: str | Path, fixed: str | Path) -> tuple[int, int]:
    """Rewrite every complete message of an unfinished (or any) archive into a finished one, with the same
    channels, schemas, metadata and times; returns (messages kept, bytes of the broken file after the last
    complete record are not counted). ArchiveError if ``broken`` is not an MCAP file."""
    check_magic(broken)
    if Path(fixed).resolve() == Path(broken).resolve():
        raise ArchiveError("recover writes a new file: give FIXED a different path")
    kept = 0
    with ArchiveWriter(fixed, metadata=read_metadata(broken)) as out:
        for m in read_messages(broken):
            out.add(m.topic, m.data, m.log_time_ns, m.publish_time_ns, raw=m.type_name == "raw")
            kept += 1
        out.add_metadata("recovered", {"from": str(broken), "messages": str(kept)})
    return kept, Path(broken).stat().st_size


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Every metadata record by name; a finished file's come through its summary's index (no full read)."""
    try:
        finished = finished_cleanly(path)
    except ArchiveError:  # not MCAP at all: the stream read below finds nothing, as before
        finished = False
    if finished:
        try:
            with open(path, "rb") as f:
                return {r.name: dict(r.metadata) for r in make_reader(f).iter_metadata()}
        except (McapError, EOFError, ValueError):
            pass
    return {r.name: dict(r.metadata) for r in _records(path) if isinstance(r, Metadata)}


@dataclass
class ArchiveSummary:
    path: str
    messages: int = 0
    bytes: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    channels: dict[str, dict] = field(default_factory=dict)
    metadata: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) / 1e9


def summarize(path: str | Path, strict: bool = False) -> ArchiveSummary:
    """Channels with their schema names and message counts, the time span, the metadata names (``strict``:
    see :func:`read_messages`)."""
    s = ArchiveSummary(path=str(path))
    for m in read_messages(path, strict=strict):
        ch = s.channels.setdefault(m.topic, {"schema": "none (raw)" if m.type_name == "raw" else f"lanebus.{m.type_name}", "messages": 0, "bytes": 0})
        ch["messages"] += 1
        ch["bytes"] += len(m.data)
        s.messages += 1
        s.bytes += len(m.data)
        s.start_ns = m.log_time_ns if s.start_ns is None else min(s.start_ns, m.log_time_ns)
        s.end_ns = m.log_time_ns if s.end_ns is None else max(s.end_ns, m.log_time_ns)
    s.metadata = sorted(read_metadata(path))
    return s
