"""What REINFORCE and PPO share: freshness of data, and pieces joined into episodes.

Every piece carries the policy version that produced it. Its lag is the
learner's version minus that. Pieces with lag > ``max_lag`` are *stale*:
``stale="drop"`` drops them (and counts them); ``stale="correct"`` keeps them
and marks their steps, so the loss weights them by truncated importance
ratios rho_t = min(rho_clip, pi/mu) (V-trace style). Stale data is never used
as if it were fresh.

    fresh = Freshness(cfg.onpolicy)
    piece = fresh.admit(msg, arrays, learner_version)   # None when dropped
    episode = assembler.add(piece) if piece else assembler.drop(actor, episode_id, episode_end)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from lanebus.common.config import OnPolicyConfig
from lanebus.common.networks import policy_network

__all__ = ["Piece", "Freshness", "EpisodeAssembler", "concat", "step_masks", "OnPolicyTrainer"]


@dataclass
class Piece:
    """A contiguous run of steps: T+1 observations, T actions, rewards, behaviour log-probs."""

    actor_id: int
    episode_id: int
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    behaviour_logp: np.ndarray
    stale: np.ndarray          # per step: came from a stale piece (only kept when stale="correct")
    terminated: bool
    truncated: bool
    episode_end: bool
    version: int
    offset: int = 0            # the episode step of its first transition (Rollout.step_offset)
    epoch: int = 0             # the actor process's start (Rollout.actor_epoch): episode ids restart with it
    masks: np.ndarray | None = None  # [T+1, n_actions] bool: the actions the env allowed (env.mask_no_ops)

    def __len__(self) -> int:
        return len(self.actions)


class Freshness:
    """Admits fresh pieces, drops or marks stale ones, and counts both."""

    def __init__(self, cfg: OnPolicyConfig):
        self.cfg = cfg
        self.used_steps = 0
        self.dropped_steps = 0
        self.corrected_steps = 0
        self.dropped_pieces = 0

    def admit(self, msg, arrays, learner_version: int) -> Piece | None:
        lag = learner_version - int(msg.policy_version)
        stale = lag > self.cfg.max_lag
        t = len(arrays["actions"])
        if stale and self.cfg.stale == "drop":
            self.dropped_steps += t
            self.dropped_pieces += 1
            return None
        if stale:
            self.corrected_steps += t
        self.used_steps += t
        done = bool(msg.terminated or msg.truncated)
        own = {k: np.array(v) for k, v in arrays.items()}  # writable copies, not views of the message
        masks = own.get("action_masks")
        return Piece(int(msg.actor_id), int(msg.episode_id), own["observations"].astype(np.float32, copy=False),
                     own["actions"].astype(np.int64, copy=False), own["rewards"].astype(np.float32, copy=False),
                     own["log_probs"].astype(np.float32, copy=False), np.full(t, stale), bool(msg.terminated),
                     bool(msg.truncated), done, int(msg.policy_version), int(msg.step_offset),
                     int(msg.actor_epoch), None if masks is None else masks.astype(bool))

    def rejudge(self, piece: Piece, learner_version: int) -> Piece | None:
        """Judge a piece again when it is used: one that waited past a full batch may have gone stale."""
        if learner_version - piece.version <= self.cfg.max_lag or piece.stale.all():
            return piece
        if self.cfg.stale == "drop":
            self.used_steps -= len(piece)
            self.dropped_steps += len(piece)
            self.dropped_pieces += 1
            return None
        self.corrected_steps += int((~piece.stale).sum())
        piece.stale = np.ones_like(piece.stale)
        return piece

    def metrics(self) -> dict[str, float]:
        seen = self.used_steps + self.dropped_steps
        return {"onpolicy/dropped_steps": float(self.dropped_steps),
                "onpolicy/corrected_steps": float(self.corrected_steps),
                "onpolicy/dropped_fraction": self.dropped_steps / seen if seen else 0.0}


def concat(pieces: list[Piece]) -> Piece:
    """One piece from consecutive pieces of one episode."""
    first, last = pieces[0], pieces[-1]
    masks = None if first.masks is None else np.concatenate([p.masks[:-1] for p in pieces] + [last.masks[-1:]])
    return Piece(first.actor_id, first.episode_id,
                 np.concatenate([p.obs[:-1] for p in pieces] + [last.obs[-1:]]),
                 np.concatenate([p.actions for p in pieces]), np.concatenate([p.rewards for p in pieces]),
                 np.concatenate([p.behaviour_logp for p in pieces]), np.concatenate([p.stale for p in pieces]),
                 last.terminated, last.truncated, last.episode_end, min(p.version for p in pieces), first.offset,
                 first.epoch, masks)


def step_masks(pieces: list[Piece]) -> torch.Tensor | None:
    """The masks of the pieces' T acting steps, stacked as their observations are (None: no masks)."""
    if pieces[0].masks is None:
        return None
    return torch.from_numpy(np.concatenate([p.masks[:-1] for p in pieces]))


class EpisodeAssembler:
    """Joins each actor's pieces into whole episodes; an episode missing a piece is discarded.

    A piece must start where the episode's pieces so far end (its step_offset): a lost,
    repeated or forged piece breaks the episode, which is discarded and counted, never spliced.
    """

    def __init__(self):
        self._open: dict[tuple[int, int], list[Piece]] = {}
        self._broken: set[tuple[int, int]] = set()
        self.discarded = 0

    def drop(self, actor_id: int, episode_id: int, episode_end: bool, epoch: int = 0) -> None:
        """A piece of this episode was dropped: the rest of the episode cannot be used either."""
        key = (actor_id, episode_id, epoch)
        if self._open.pop(key, None) is not None or key not in self._broken:
            self.discarded += 1
        if episode_end:
            self._broken.discard(key)
        else:
            self._broken.add(key)

    def add(self, piece: Piece) -> Piece | None:
        """The whole episode once its last piece arrives, else None."""
        key = (piece.actor_id, piece.episode_id, piece.epoch)
        if key in self._broken:
            if piece.episode_end:
                self._broken.discard(key)
            return None
        parts = self._open.setdefault(key, [])
        if piece.offset != sum(len(p) for p in parts):
            self.drop(piece.actor_id, piece.episode_id, piece.episode_end, piece.epoch)
            return None
        parts.append(piece)
        if not piece.episode_end:
            return None
        del self._open[key]
        return parts[0] if len(parts) == 1 else concat(parts)


class OnPolicyTrainer:
    """What the REINFORCE and PPO trainers share: the acting policy, freshness, version and step counts."""

    algo = ""

    def __init__(self, obs_shape, n_actions: int, hidden: tuple[int, ...], onpolicy: OnPolicyConfig, seed: int):
        torch.manual_seed(seed)
        self.onpolicy = onpolicy
        self.policy = policy_network(obs_shape, n_actions, hidden)
        self.fresh = Freshness(onpolicy)
        self.version = self.updates = self.inserted = 0
        self.last: dict[str, float] = {}

    def admit(self, msg, arrays) -> Piece | None:
        """Count the piece's steps and pass it through :class:`Freshness` (None: dropped)."""
        self.inserted += len(arrays["actions"])
        return self.fresh.admit(msg, arrays, self.version)

    def _updated(self, stats: dict[str, float]) -> int:
        """Record one finished update: it bumps the policy version."""
        self.last = stats
        self.version += 1
        self.updates += 1
        return 1

    @property
    def network(self) -> torch.nn.Module:
        """The acting network (what actors receive and the checkpoint holds)."""
        return self.policy

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.policy.state_dict()

    def parts(self) -> tuple[dict[str, torch.nn.Module], dict[str, torch.optim.Optimizer]]:
        """The networks and optimizers a resume state holds (subclasses add theirs)."""
        return {"policy": self.policy}, {}

    def refill(self, msg, arrays) -> None:
        """On-policy data an earlier learner process already used: nothing to refill."""

    def save_state(self, state) -> None:
        """Into a :class:`lanebus.learner.resume.ResumeState`; a batch still being gathered is not kept (the
        restarted learner starts a fresh one)."""
        modules, optimizers = self.parts()
        for name, m in modules.items():
            state.add_module(name, m)
        for name, o in optimizers.items():
            state.add_optimizer(name, o)
        state.meta["trainer"] = {"updates": self.updates, "version": self.version, "inserted": self.inserted}

    def load_state(self, state) -> None:
        modules, optimizers = self.parts()
        for name, m in modules.items():
            state.load_module(name, m)
        for name, o in optimizers.items():
            state.load_optimizer(name, o)
        t = state.meta["trainer"]
        self.updates, self.version, self.inserted = int(t["updates"]), int(t["version"]), int(t["inserted"])
