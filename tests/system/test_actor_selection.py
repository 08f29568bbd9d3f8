"""Checkpoint selection played by the actors (`--eval.select-by auto` on lane switching with DQN).

A real `lanebus train` run; then, from its archive, every scoring asked for and the last weights are
scored with the learner's own scoring function on the same weights and seeds: an actor's episodes have
exactly those returns, and the checkpoint (written at the budget, when the learner plays a request still
open itself) holds the last of the best-scoring weights (of equal scores, the later).
"""

import json
import subprocess
import sys
from collections import defaultdict

import pytest

from lanebus.common.archive.mcap_file import read_messages
from lanebus.common.bus import wire
from lanebus.common.bus.weights import load_checkpoint, load_into
from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import make_env
from lanebus.common.networks import q_network
from lanebus.learner.selection import SELECTION_SEED, greedy_return

LANEBUS = [sys.executable, "-m", "lanebus.deploy.cli"]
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
    # every request was scored: by its actor, or (one still open at the budget) by the learner, and the
    # last weights by the learner itself
    closed = learner["select/closed_by_learner"]
    assert learner["select/scores"] == learner["select/requested"] + 1 and closed <= 1

    weights, requests, episodes, steps = {}, {}, defaultdict(dict), {True: 0, False: 0}
    for m in read_messages(run_dir / "archive.mcap"):
        if m.type_name == "Weights":
            w = wire.decode("Weights", m.data)
            weights[w.version] = w
            if w.score_episodes:
                requests[w.version] = w
        elif m.type_name == "Rollout":
            r = wire.decode("Rollout", m.data)
            steps[bool(r.score_episode)] += len(wire.to_numpy(r.actions))
            if r.score_episode:
                assert r.policy_version in requests and r.actor_id == requests[r.policy_version].score_actor
                assert (wire.to_numpy(r.log_probs) == 0.0).all()  # greedy: log 1
                if r.terminated or r.truncated:
                    episodes[r.policy_version][r.score_episode - 1] = r.episode_return
    assert len(requests) == learner["select/requested"]
    # selection episodes are archived, but never trained on nor counted in the budget
    assert steps[True] == learner["select/env_steps"] > 0
    assert steps[False] == learner["learner/env_steps"] == learner["replay/size"], (steps, learner)
    assert {requests[v].score_actor for v in requests} == {0, 1}  # the actors take turns
    played = {v: eps for v, eps in episodes.items() if len(eps) == EPISODES}
    assert len(played) >= learner["select/requested"] - closed

    env = make_env(EnvConfig())
    net = q_network(tuple(env.observation_space.shape), 3, (256, 256))
    # each request's weights and the last ones, scored here as the learner scores them; an actor's
    # episodes must have exactly those returns
    last = weights[max(weights)]
    assert last.learner_updates == learner["learner/updates"]
    candidates = [requests[v] for v in sorted(requests)] + [last]
    scores = []
    for w in candidates:
        load_into(net, w)
        returns = [greedy_return(env, net, SELECTION_SEED + k) for k in range(EPISODES)]
        for k, ret in episodes.get(w.version, {}).items():
            assert ret == pytest.approx(returns[k], abs=1e-9), (w.version, k)
        scores.append(sum(returns) / EPISODES)
    best = max(scores)
    state, header = load_checkpoint(run_dir / "checkpoint.safetensors")
    print(f"scorings {[(w.learner_updates, round(s, 3)) for w, s in zip(candidates, scores)]}, best "
          f"{learner['select/best_score']:.3f} after {header['selected_updates']} of {learner['learner/updates']} "
          f"updates, {closed:.0f} open request finished by the learner, {learner['select/late']:.0f} late pieces")
    # the checkpoint holds the last of the best-scoring weights (a tie goes to the later weights: the
    # learner is offered them in this order), and the summary agrees with it
    assert learner["select/best_score"] == pytest.approx(best, abs=1e-9)
    kept = [w for w, s in zip(candidates, scores) if s == pytest.approx(best, abs=1e-9)][-1]
    assert header["selected_updates"] == kept.learner_updates == learner["select/best_updates"]
    expected = {t.name: wire.to_numpy(t.array) for t in kept.tensors}
    assert set(state) == set(expected)
    for name, value in state.items():
        assert (value.numpy() == expected[name]).all(), name
