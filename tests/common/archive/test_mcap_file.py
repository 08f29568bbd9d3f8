"""Real MCAP files: every message back, decodable without lanebus, and a killed writer's file recovers."""

import os
import subprocess
import sys
import textwrap

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from lanebus.common.archive.mcap_file import ArchiveWriter, read_messages, read_metadata, summarize
from lanebus.common.bus import keys, wire
from lanebus.deploy.observe.inspect_archive import inspect_archive


def _write(path, n=50, **kw):
    with ArchiveWriter(path, metadata={"config": {"json": '{"steps": 5}'}}, **kw) as w:
        for i in range(n):
            w.add(keys.metrics("r", "actor", i % 2), wire.encode(wire.Metrics(role="actor", id=i % 2,
                                                                               values={"i": float(i)})))
        w.add(keys.weights("r"), wire.encode(wire.Weights(version=1, tensors=[
            wire.Tensor(name="w", array=wire.from_numpy(np.arange(6, dtype=np.float32)))])))


def test_round_trip_and_summary(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path)
    msgs = list(read_messages(path))
    assert len(msgs) == 51
    values = [wire.decode("Metrics", m.data).values["i"] for m in msgs if m.type_name == "Metrics"]
    assert values == [float(i) for i in range(50)]
    s = summarize(path)
    assert s.channels[keys.metrics("r", "actor", 0)]["messages"] == 25
    assert s.channels[keys.weights("r")]["schema"] == "lanebus.Weights"
    assert read_metadata(path)["config"]["json"] == '{"steps": 5}'
    text = inspect_archive(path)
    assert "lanebus/r/metrics/actor/1" in text and "lanebus.Metrics" in text and "51" in text


def test_any_protobuf_reader_decodes_the_archive_without_lanebus(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path, n=4)
    # A fresh interpreter that never imports lanebus: schemas come from the file alone.
    code = textwrap.dedent(f"""
        import sys
        from mcap.reader import make_reader
        from mcap_protobuf.decoder import DecoderFactory
        with open({str(path)!r}, "rb") as f:
            out = [(c.topic, type(m).__name__, s.name) for s, c, _, m in
                   make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
        assert not any(k in sys.modules for k in ("common", "actors", "learner", "deploy")), sys.modules.keys()
        print(len(out), out[-1])
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("5 ('lanebus/r/weights', 'Weights', 'lanebus.Weights')")
    with open(path, "rb") as f:
        decoded = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert list(decoded[-1].tensors[0].array.shape) == [6]


def test_a_writer_killed_before_finish_leaves_every_flushed_chunk_readable(tmp_path):
    path = tmp_path / "killed.mcap"
    code = textwrap.dedent(f"""
        import os
        from lanebus.common.bus import keys, wire
        from lanebus.common.archive.mcap_file import ArchiveWriter
        w = ArchiveWriter({str(path)!r}, chunk_size=1 << 10, flush_seconds=0.0)
        for i in range(300):
            w.add(keys.metrics("r", "actor", 0), wire.encode(wire.Metrics(values={{"i": float(i)}})))
        os._exit(9)  # no finish(): no summary, no footer
    """)
    subprocess.run([sys.executable, "-c", code], check=False)
    with open(path, "rb") as f:
        try:
            list(make_reader(f).iter_messages())
            seekable_ok = True
        except Exception:
            seekable_ok = False
    recovered = [wire.decode("Metrics", m.data).values["i"] for m in read_messages(path)]
    assert not seekable_ok or len(recovered) == 300
    assert recovered == [float(i) for i in range(len(recovered))] and len(recovered) == 300


def test_lanebus_recover_makes_a_killed_writers_file_whole_and_refuses_what_is_not_mcap(tmp_path):
    path = tmp_path / "killed.mcap"
    code = textwrap.dedent(f"""
        import os
        from lanebus.common.bus import keys, wire
        from lanebus.common.archive.mcap_file import ArchiveWriter
        w = ArchiveWriter({str(path)!r}, metadata={{"config": {{"json": "{{}}"}}}}, chunk_size=1 << 10,
                          flush_seconds=0.0)
        for i in range(300):
            w.add(keys.metrics("r", "actor", 0), wire.encode(wire.Metrics(values={{"i": float(i)}})))
        w.add("lanebus/r/rollout#rejected", b"garbage", raw=True)
        os._exit(9)  # no finish()
    """)
    subprocess.run([sys.executable, "-c", code], check=False)
    cli = [sys.executable, "-m", "lanebus.deploy.cli"]
    out = subprocess.run(cli + ["inspect", str(path)], capture_output=True, text=True)
    assert out.returncode == 0 and "finished:  NO" in out.stdout
    res = subprocess.run(cli + ["recover", str(path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    fixed = tmp_path / "killed.recovered.mcap"
    complete = sum(1 for _ in read_messages(path))
    assert f"recovered {complete} messages" in res.stdout and complete >= 290  # at most the open chunk is lost
    with open(fixed, "rb") as f:  # a seeking reader takes it: summary, footer, every message
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert sum(reader.get_summary().statistics.channel_message_counts.values()) == complete
        values = [m.values["i"] for _, ch, _, m in reader.iter_decoded_messages(topics=["lanebus/r/metrics/actor/0"])]
    assert values == [float(i) for i in range(len(values))]
    assert read_metadata(fixed)["config"] == {"json": "{}"}
    assert "finished:  yes" in subprocess.run(cli + ["inspect", str(fixed)], capture_output=True, text=True).stdout
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an archive at all")
    bad = subprocess.run(cli + ["recover", str(junk)], capture_output=True, text=True)
    assert bad.returncode == 2 and "is not an MCAP file" in bad.stderr and "Traceback" not in bad.stderr


def test_inspect_shows_rates_sequence_gaps_per_producer_policy_versions_and_the_run_config(tmp_path):
    import json

    from lanebus.common.config import RunConfig
    from lanebus.common.config.options import dumps_json, from_dict

    cfg = from_dict(RunConfig, {"run": "seen", "env": {"id": "CartPole-v1"}, "steps": 5000, "actors": 2, "seed": 7})
    t0, epoch_a, epoch_b = 1_765_000_000 * 10**9, 1_765_000_000 * 10**9, 1_765_000_005 * 10**9
    path = tmp_path / "seen.mcap"
    rollouts = [(0, epoch_a, s) for s in (0, 1, 2, 4, 5, 5, 6)]  # 3 is missing, 5 comes twice
    rollouts += [(1, epoch_a, s) for s in range(4)] + [(1, epoch_b, s) for s in range(3)]  # actor 1 restarted
    with ArchiveWriter(path, metadata={"config": {"json": dumps_json(cfg)}}) as w:
        for i, (actor, epoch, seq) in enumerate(rollouts):
            w.add(keys.rollout("seen", actor), wire.encode(wire.Rollout(actor_id=actor, seq=seq, actor_epoch=epoch,
                                                                         policy_version=i % 4)), t0 + i * 10**8)
        for i, version in enumerate((1, 2, 3, 5)):
            w.add(keys.weights("seen"), wire.encode(wire.Weights(version=version)), t0 + i * 10**9)
        for seq in (0, 2):
            w.add(keys.fitness("seen", 0), wire.encode(wire.Fitness(actor_id=0, seq=seq, generation=4)), t0 + 5 * 10**9)
        w.add(keys.control("seen"), wire.encode(wire.Control(command=wire.Control.STOP)), t0 + 10 * 10**9)
    text = inspect_archive(path)
    assert "run:       seen: algo dqn, env CartPole-v1, steps 5000, actors 2, seed 7" in text
    assert "versions:  fitness 4..4 (1 distinct), rollout 0..3 (4 distinct), weights 1..5 (4 distinct)" in text
    channels, sequences = text.split("sequence numbers per producer")
    rows = {line.split()[0]: line.split()[1:] for line in channels.splitlines() if line.startswith("lanebus/")}
    assert rows["lanebus/seen/rollout/0"] == ["lanebus.Rollout", "7", "0.70", "0.00"]  # 7 messages in 10 s
    seq_rows = [line.split() for line in sequences.splitlines() if line.startswith("lanebus/")]
    assert ["lanebus/seen/fitness/0", "0", "2", "1", "0"] in seq_rows  # first, last, missing, repeated
    assert ["lanebus/seen/rollout/0", "0", "6", "1", "1"] in seq_rows
    restarted = [r for r in seq_rows if r[0] == "lanebus/seen/rollout/1" and r[1].startswith("@")]
    assert [r[2:] for r in restarted] == [["0", "3", "0", "0"], ["0", "2", "0", "0"]]  # two processes, no gap
    data = json.loads(inspect_archive(path, as_json=True))
    assert data["config"]["dqn"]["lr"] == cfg.dqn.lr and data["config"]["env"]["id"] == "CartPole-v1"
    assert data["versions"]["weights"] == {"min": 1, "max": 5, "distinct": 4}
    assert data["sequences"]["lanebus/seen/rollout/0"]["missing"] == 1
    assert data["sequences"]["lanebus/seen/rollout/0"]["repeated"] == 1
    assert data["channels"]["lanebus/seen/rollout/0"]["rate_per_s"] == 0.7 and data["finished"] is True
