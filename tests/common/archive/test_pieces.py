"""Piece names, the index, and reading an archive's pieces back as one stream (real MCAP files, no bus)."""

import pytest

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.archive.pieces import (
    PieceLog,
    archive_base,
    archive_pieces,
    index_path,
    load_index,
    piece_number,
    piece_path,
    read_archive,
)
from lanebus.common.bus import keys, wire
from lanebus.common.config import RecordConfig, RunConfig
from lanebus.common.config.options import ConfigError
from lanebus.deploy.cli.commands import build_parser


def _metrics(i: int) -> bytes:
    return wire.encode(wire.Metrics(role="actor", id=0, values={"i": float(i)}))


def test_piece_names_sort_in_piece_order_and_parse_back(tmp_path):
    base = tmp_path / "archive.mcap"
    names = [piece_path(base, k).name for k in range(12)]
    assert names[:3] == ["archive.mcap", "archive_0001.mcap", "archive_0002.mcap"]
    assert sorted(names) == names
    assert [piece_number(base, piece_path(base, k)) for k in range(12)] == list(range(12))
    assert piece_number(base, tmp_path / "archive.recovered.mcap") is None
    assert index_path(base).name == "archive-index.json"


def test_an_archive_without_an_index_is_one_piece_and_a_piece_names_its_archive(tmp_path):
    base = tmp_path / "archive.mcap"
    with ArchiveWriter(base) as w:
        for i in range(3):
            w.add(keys.metrics("r", "actor", 0), _metrics(i), log_time_ns=1000 + i)
    (p,) = archive_pieces(tmp_path)
    assert (p.path, p.state) == (base, "finished")
    assert [m.log_time_ns for m in read_archive(base)] == [1000, 1001, 1002]
    with pytest.raises(FileNotFoundError):
        archive_pieces(tmp_path / "nothing.mcap")
    # a later piece, listed in an index, stands for the whole archive
    log = PieceLog.resume(base, "r")
    k, path = log.next_piece()
    assert (k, path.name) == (1, "archive_0001.mcap")
    with ArchiveWriter(path, exclusive=True) as w:
        log.opened(k)
        w.add(keys.metrics("r", "actor", 0), _metrics(3), log_time_ns=999)  # earlier than piece 0's end
    log.closed(k, "stop", w.start_ns, w.end_ns, w.total)
    assert archive_base(path) == archive_base(index_path(base)) == archive_base(tmp_path) == base
    assert [e["state"] for e in load_index(index_path(base))["pieces"]] == ["finished", "finished"]
    assert [m.log_time_ns for m in read_archive(path)] == [999, 1000, 1001, 1002]  # one stream, log-time order
    with pytest.raises(FileExistsError):
        ArchiveWriter(path, exclusive=True)
    with pytest.raises(ValueError, match="another recorder is writing the archive"):
        PieceLog.resume(base, "r")  # one writer per folder while the first holds it
    log.close()
    with pytest.raises(ValueError, match="archive of run 'r', not 'other'"):
        PieceLog.resume(base, "other")
    PieceLog.resume(base, "r").close()


def test_record_options_have_ranges_and_help(capsys):
    assert RunConfig().record == RecordConfig(split_mb=0.0, split_s=0.0, weights_every=1)
    with pytest.raises(ConfigError, match=r"--record.weights-every 0 is out of range: it must be >= 1"):
        RecordConfig(weights_every=0)
    with pytest.raises(ConfigError, match=r"--record.split-mb -1.0 is out of range"):
        RecordConfig(split_mb=-1.0)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--help"])
    out = capsys.readouterr().out
    for flag in ("--record.split-mb", "--record.split-s", "--record.weights-every"):
        assert flag in out
