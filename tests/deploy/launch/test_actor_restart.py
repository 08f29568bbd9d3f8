"""kill -9 of an actor mid-run: the launcher restarts it, the run finishes with its checkpoint, and the
restarted actor's pieces are told apart from the dead process's (its own sequence from 0, nothing lost)."""

import json
import os
import signal
import time
from collections import defaultdict

from lanebus.common.archive.mcap_file import read_messages
from lanebus.common.bus import keys, wire
from tests.cartpole_run import role_pid, start_run, wait_until_training


def test_a_killed_actor_is_restarted_and_the_run_finishes(tmp_path, endpoint):
    launcher = start_run(tmp_path, endpoint, "sup")
    pid = role_pid(tmp_path, "actor", 0)
    assert pid is not None
    wait_until_training(tmp_path, "sup")
    time.sleep(1.0)
    os.kill(pid, signal.SIGKILL)
    out, err = launcher.communicate(timeout=600)
    assert launcher.returncode == 0, err[-3000:]
    (run_dir,) = tmp_path.glob("sup-*")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert [r["exit_code"] for r in summary["restarts"]["actor-0"]] == [-signal.SIGKILL]
    assert "actor-1" not in summary["restarts"] or summary["restarts"]["actor-1"] == []
    learner = summary["learner"]
    assert learner["learner/finished"] == 1 and (run_dir / "checkpoint.safetensors").is_file()
    assert learner["ingest/actor_restarts"] == 1 and learner["ingest/seq_gaps"] == 0
    seqs = defaultdict(list)  # (actor, process) -> sequence numbers in the archive
    for m in read_messages(run_dir / "archive.mcap", topics={keys.rollout("sup", 0), keys.rollout("sup", 1)}):
        r = wire.decode("Rollout", m.data)
        seqs[(r.actor_id, r.actor_epoch)].append(r.seq)
    processes = sorted(k for k in seqs if k[0] == 0)
    assert len(processes) == 2  # the killed actor 0 and its replacement, told apart
    for key, got in seqs.items():
        assert got == list(range(len(got))), f"{key}: a hole in the sequence"
    assert learner["ingest/rollouts/0"] == sum(len(seqs[k]) for k in processes)  # the learner used all of them
