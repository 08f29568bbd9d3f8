"""kill -9 of the recorder mid-run: the launcher restarts it into the next archive piece, the run finishes with
its checkpoint, every rollout the learner took is in the archive or counted as missing (the ones published while
no recorder was up), the killed piece kept all but at most about one flush interval, and `lanebus recover` makes
it a finished file holding the same messages."""

import json
import os
import signal
import subprocess
import sys
import time
from collections import defaultdict

from lanebus.common.archive.mcap_file import finished_cleanly, read_messages
from lanebus.common.archive.pieces import archive_pieces
from lanebus.common.bus import keys, wire
from tests.cartpole_run import role_pid, start_run, wait_until_training


def _seqs(messages):
    out = defaultdict(list)  # actor -> [(seq, wall_time)]
    for m in messages:
        if m.type_name == "Rollout":
            r = wire.decode("Rollout", m.data)
            out[r.actor_id].append((r.seq, r.wall_time))
    return out


def test_a_killed_recorder_is_restarted_into_a_new_piece(tmp_path, endpoint):
    launcher = start_run(tmp_path, endpoint, "rec")
    assert role_pid(tmp_path, "actor", 1) is not None
    pid = role_pid(tmp_path, "record")
    wait_until_training(tmp_path, "rec")
    time.sleep(1.0)  # some of it flushed to the first piece
    killed_at = time.time()
    os.kill(pid, signal.SIGKILL)
    out, err = launcher.communicate(timeout=600)
    assert launcher.returncode == 0, err[-3000:]
    (run_dir,) = tmp_path.glob("rec-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert [r["exit_code"] for r in summary["restarts"]["recorder"]] == [-signal.SIGKILL]
    assert summary["learner"]["learner/finished"] == 1 and (run_dir / "checkpoint.safetensors").is_file()

    old, new = archive_pieces(run_dir)
    assert old.state == "unfinished" and new.state == "finished" and not finished_cleanly(old.path)
    before, after = _seqs(read_messages(old.path)), _seqs(read_messages(new.path))
    missing = summary["archive_check"]["missing"]
    for actor in (0, 1):
        kept_before = [s for s, _ in before[actor]]
        kept_after = [s for s, _ in after[actor]]
        assert kept_before == list(range(len(kept_before)))  # the killed piece: no hole up to where it ends
        assert kept_after == list(range(kept_after[0], kept_after[0] + len(kept_after)))
        lost = kept_after[0] - len(kept_before)  # published while no recorder was up
        taken = summary["learner"][f"ingest/rollouts/{actor}"]
        assert taken == len(kept_before) + lost + len(kept_after)  # the learner had every one
        assert missing.get(keys.rollout("rec", actor), 0) == lost  # and the summary names the ones not archived
        # the kill lost at most about one flush interval (1 s) of what came before it
        assert max(w for _, w in before[actor]) >= killed_at - 2.0

    fixed = run_dir / "recovered.mcap"
    res = subprocess.run([sys.executable, "-m", "lanebus.deploy.cli", "recover", str(old.path), str(fixed)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert finished_cleanly(fixed) and _seqs(read_messages(fixed)) == before
    assert f"recovered {sum(1 for _ in read_messages(old.path))} messages" in res.stdout
