"""Checkpoint selection played by the actors (`--eval.select-by auto` on lane switching with DQN).

A real `lanebus train` run; then, from its archive, every scoring an actor played is checked
against the learner's own scoring function on the same weights and seeds, so an actor's score is
the score the learner would have computed, and the checkpoint holds the best-scoring weights.
"""

import json
import subprocess
import sys
from collections import defaultdict

import pytest

from common import wire
from common.archive import read_messages
from common.config import EnvConfig
from common.envs import make_env
from common.networks import q_network
from common.weights import load_checkpoint, load_into
from learner.selection import SELECTION_SEED, greedy_return

LANEBUS = [sys.executable, "-m", "deploy.cli"]
EPISODES = 2


def test_actors_play_the_selection_episodes_and_their_scores_are_the_learners(tmp_path, endpoint):
    res = subprocess.run(
        LANEBUS + ["train", "--steps", "1600", "--actors", "2", "--run", "sel", "--out", str(tmp_path),
                   "--eval.select-every", "200", "--eval.select-episodes", str(EPISODES), "--eval.episodes", "2",
                   "--bus.listen", endpoint, "--bus.connect", endpoint, "--quiet"],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    (run_dir,) = list(tmp_path.glob("sel-*"))
    learner = json.loads((run_dir / "summary.json").read_text())["learner"]
    assert learner["select/requested"] >= 3 and learner["select/abandoned"] == 0 and learner["select/ignored"] == 0
    completed = learner["select/scores"] - 1  # the last weights are scored by the learner itself
    assert completed >= learner["select/requested"] - 1  # at most the last request was still open

    weights, requests, episodes = {}, {}, defaultdict(dict)
    for m in read_messages(run_dir / "archive.mcap"):
        if m.type_name == "Weights":
            w = wire.decode("Weights", m.data)
            weights[w.version] = w
            if w.score_episodes:
                requests[w.version] = w
        elif m.type_name == "Rollout":
            r = wire.decode("Rollout", m.data)
            if r.score_episode:
                assert r.policy_version in requests and r.actor_id == requests[r.policy_version].score_actor
                assert (wire.to_numpy(r.log_probs) == 0.0).all()  # greedy: log 1
                if r.terminated or r.truncated:
                    episodes[r.policy_version][r.score_episode - 1] = r.episode_return
    assert len(requests) == learner["select/requested"]
    assert {requests[v].score_actor for v in requests} == {0, 1}  # the actors take turns
    played = {v: eps for v, eps in episodes.items() if len(eps) == EPISODES}
    assert len(played) == completed

    env = make_env(EnvConfig())
    net = q_network(tuple(env.observation_space.shape), 3, (256, 256))
    scores = {}
    for version, eps in played.items():
        load_into(net, requests[version])
        for k, ret in eps.items():
            assert ret == pytest.approx(greedy_return(env, net, SELECTION_SEED + k), abs=1e-9), (version, k)
        scores[version] = sum(eps.values()) / EPISODES
    # the checkpoint is the best of the scorings: the actors', or the learner's own of the last weights
    best = max(scores.values())
    state, header = load_checkpoint(run_dir / "checkpoint.safetensors")
    print(f"actor scorings {sorted(scores.items())}, best {learner['select/best_score']:.3f} after "
          f"{header['selected_updates']} of {learner['learner/updates']} updates")
    if header["selected_updates"] == learner["learner/updates"]:
        assert learner["select/best_score"] >= best - 1e-9
        return
    assert learner["select/best_score"] == pytest.approx(best, abs=1e-9)
    (version,) = [v for v, score in scores.items() if score == pytest.approx(best, abs=1e-9)][:1]
    assert header["selected_updates"] == requests[version].learner_updates
    expected = {t.name: wire.to_numpy(t.array) for t in requests[version].tensors}
    assert set(state) == set(expected)
    for name, value in state.items():
        assert (value.numpy() == expected[name]).all(), name
