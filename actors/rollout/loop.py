"""The actor loop, written once against small interfaces; the Zenoh wiring is in actors/rollout/role.py.

An :class:`Actor` steps one env with a behaviour policy and cuts what happens
into Rollout messages: contiguous pieces of one episode, at most ``unroll``
transitions each (whole episodes with ``unroll=0``). Weights switch only at a
piece's first step, so every piece was produced by exactly one policy version,
and an actor that waited (for credit, say) acts with what arrived meanwhile.

A selection request (a Weights message with ``score_episodes`` > 0, from ``scoring()``) is taken
when an episode ends: the actor then plays that many episodes greedily with exactly those
weights, reset with seeds ``score_seed + k`` and marked ``score_episode = k + 1``, and goes back
to its own episodes (the next reset seeded from its env's RNG, so the seeded resets do not
repeat its later episodes) and to the newest weights.

With ``masked`` (env.mask_no_ops) the policy chooses among the actions the env's mask allows in each
state, and every piece carries those T+1 masks (``Rollout.action_masks``).

    actor = Actor(env, policy, sink=send, weights=latest_weights, actor_id=0, unroll=8)  # on_weights(msg): after a load
    while not stopping():
        actor.step()
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from lanebus.common.bus.wire import Rollout, from_numpy
from lanebus.common.config.seeds import train_seed
from lanebus.common.envs.factory import action_mask, crashed

__all__ = ["Actor", "EpisodeStats", "WeightsSource"]


class WeightsSource(Protocol):
    def latest(self):
        """The newest Weights message received, or None."""


@dataclass(frozen=True)
class EpisodeStats:
    actor_id: int
    episode_id: int
    episode_return: float
    length: int
    crashed: bool


class Actor:
    def __init__(self, env, policy, sink: Callable[[Rollout], None], weights: WeightsSource | None,
                 actor_id: int = 0, unroll: int = 8, on_episode: Callable[[EpisodeStats], None] | None = None,
                 on_weights: Callable[[object], None] | None = None, scoring: Callable[[], object] | None = None,
                 masked: bool = False):
        self.env, self.policy, self.sink, self.weights = env, policy, sink, weights
        self.masked = masked
        self.actor_id, self.unroll, self.on_episode, self.on_weights = actor_id, unroll, on_episode, on_weights
        self.scoring = scoring
        self._score = None  # the selection request being played, and which of its episodes
        self._score_k = 0
        self._resume_seed: int | None = None
        self.scorings = 0  # requests played to the end
        self.seq = 0
        self.episode_id = 0
        self.epoch = time.time_ns()  # this process's start: tells a restarted actor's pieces apart
        self.env_steps = 0
        # where the step time goes (seconds): the env's step and reset, the policy, building and sending pieces
        self.env_s = self.policy_s = self.send_s = 0.0
        self._obs, _ = env.reset()
        self._mask = self._current_mask()
        self._episode_return = 0.0
        self._episode_len = 0
        self._start_piece()

    def _current_mask(self) -> np.ndarray | None:
        return action_mask(self.env) if self.masked else None

    def _start_piece(self) -> None:
        self._piece_offset = self._episode_len
        self._obs_buf = [np.asarray(self._obs, dtype=np.float32)]
        self._mask_buf = [self._mask]
        self._act_buf: list[int] = []
        self._rew_buf: list[float] = []
        self._logp_buf: list[float] = []

    def _switch_weights(self) -> None:
        if self._score is not None:  # a scoring plays exactly the weights it asked for
            if self.policy.version != int(self._score.version):
                self.policy.load(self._score)
            return
        if self.weights is None:
            return
        msg = self.weights.latest()
        if msg is not None and int(msg.version) != self.policy.version:
            self.policy.load(msg)
            if self.on_weights:
                self.on_weights(msg)

    @property
    def at_piece_start(self) -> bool:
        """No step taken yet in the current piece (where an actor may wait for credit)."""
        return not self._act_buf

    def step(self) -> None:
        """One env step; publishes a piece when it is full or the episode ends."""
        t0 = time.perf_counter()
        if not self._act_buf:  # a piece's first step: the newest weights act for all of it
            self._switch_weights()
        mask = self._mask_buf[-1]
        extra = {} if mask is None else {"mask": mask}
        if self._score is not None:
            action, logp = self.policy.greedy(self._obs_buf[-1], **extra), 0.0
        else:
            action, logp = self.policy.select_action(self._obs_buf[-1], **extra)
        t1 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.env.step(action)
        t2 = time.perf_counter()
        self.policy_s += t1 - t0
        self.env_s += t2 - t1
        self.env_steps += 1
        self._episode_return += float(reward)
        self._episode_len += 1
        self._obs = obs
        self._mask = self._current_mask()
        self._obs_buf.append(np.asarray(obs, dtype=np.float32))
        self._mask_buf.append(self._mask)
        self._act_buf.append(action)
        self._rew_buf.append(float(reward))
        self._logp_buf.append(logp)
        done = bool(terminated or truncated)
        full = bool(self.unroll) and len(self._act_buf) >= self.unroll
        if done or full:
            self._send(bool(terminated), bool(truncated) and not terminated, crashed(info) if done else False)
            self.send_s += time.perf_counter() - t2
        if done:
            if self.on_episode and self._score is None:  # a scoring's episodes are the learner's to report
                self.on_episode(EpisodeStats(self.actor_id, self.episode_id, self._episode_return,
                                             self._episode_len, crashed(info)))
            self.episode_id += 1
            self._episode_return, self._episode_len = 0.0, 0
            t3 = time.perf_counter()
            self._obs, _ = self.env.reset(seed=self._next_reset_seed())
            self._mask = self._current_mask()
            self.env_s += time.perf_counter() - t3
        if done or full:
            self._start_piece()

    def _next_reset_seed(self) -> int | None:
        """The seed of the episode about to start: a scoring's, the one after a scoring, or None."""
        if self._score is not None:  # one of its episodes just ended
            self._score_k += 1
            if self._score_k < int(self._score.score_episodes):
                return int(self._score.score_seed) + self._score_k
            self._score, self.scorings = None, self.scorings + 1
            return self._resume_seed
        request = self.scoring() if self.scoring is not None else None
        if request is None:
            return None
        self._score, self._score_k = request, 0
        self._resume_seed = train_seed(int(self.env.np_random.integers(2**31 - 1)))
        return int(request.score_seed)

    def _send(self, terminated: bool, truncated: bool, crash: bool) -> None:
        msg = Rollout(
            actor_id=self.actor_id, episode_id=self.episode_id, seq=self.seq,
            policy_version=max(self.policy.version, 0), step_offset=self._piece_offset,
            observations=from_numpy(np.stack(self._obs_buf)),
            actions=from_numpy(np.asarray(self._act_buf, dtype=np.int64)),
            rewards=from_numpy(np.asarray(self._rew_buf, dtype=np.float32)),
            log_probs=from_numpy(np.asarray(self._logp_buf, dtype=np.float32)),
            terminated=terminated, truncated=truncated,
            episode_return=self._episode_return if (terminated or truncated) else 0.0,
            crashed=crash, wall_time=time.time(), actor_env_steps=self.env_steps, actor_epoch=self.epoch,
            score_episode=self._score_k + 1 if self._score is not None else 0,
        )
        if self.masked:
            msg.action_masks.CopyFrom(from_numpy(np.stack(self._mask_buf).astype(np.uint8)))
        self.seq += 1
        self._act_buf, self._rew_buf, self._logp_buf = [], [], []
        self.sink(msg)
