"""Offline (batch) DQN and CQL: learn from archived rollouts, with no actor running.

The data is every Rollout in the given archives (run folders, indexes or .mcap files; an
unfinished piece gives every complete chunk), checked as a live learner checks them and
taken once per (actor, process, sequence number), so an archive replayed into another one
does not count twice. The learner then does ``offline.updates`` mini-batch updates of the
seed's DQN (a target network from the previous parameters, TD loss) on that fixed replay;
``offline.method cql`` adds CQL(H)'s regularizer (:func:`lanebus.learner.dqn.trainer.cql_penalty`), the
standard conservative fix for the way plain DQN over-values actions the data never took.

What it did goes to its own run folder: the checkpoint (the final weights; no env is
played to select them, so it stays offline), ``config.json``, ``learner_summary.json``
and an archive of its metrics and weights every ``offline.log_every`` updates.

    summary = learn_offline(cfg, ["runs/dqn-20261214-120000"], "runs/offline-...")
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lanebus.common.archive.mcap_file import ArchiveError, ArchiveWriter, channel_counts
from lanebus.common.archive.pieces import archive_pieces, read_archive
from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.bus import keys, wire
from lanebus.common.bus.validation import RolloutLimits, check_rollout_contents, max_episode_steps
from lanebus.common.bus.weights import save_checkpoint, to_message
from lanebus.common.config import LimitsConfig, RunConfig
from lanebus.common.config.options import dumps_json, to_dict
from lanebus.common.envs.factory import env_spec, make_env
from lanebus.common.threads import set_single_thread
from lanebus.learner.dqn.replay_buffer import ReplayBuffer
from lanebus.learner.dqn.trainer import QNetworks

__all__ = ["OfflineData", "load_rollouts", "learn_offline"]


class OfflineData:
    """The archived pieces, checked and de-duplicated, and what was left out and why."""

    def __init__(self):
        self.pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = []
        self.steps = self.episodes = 0
        self.returns: list[float] = []
        self.left_out: dict[str, int] = {}

    def skip(self, why: str) -> None:
        self.left_out[why] = self.left_out.get(why, 0) + 1

    def replay(self, n_step: int, gamma: float) -> ReplayBuffer:
        buffer = ReplayBuffer(max(self.steps, 1), self.pieces[0][0].shape[1:], n_step, gamma)
        for obs, actions, rewards, terminated in self.pieces:
            buffer.add_rollout(obs, actions, rewards, terminated)
        return buffer


def _rollouts_in(sources: list[str | Path]) -> int | None:
    """How many Rollout messages the sources hold, from their finished pieces' summaries (None if one has
    none: an unfinished piece is only known by reading it)."""
    total = 0
    for source in sources:
        for piece in archive_pieces(source):
            if piece.state == "missing":
                continue
            counts = channel_counts(piece.path)
            if counts is None:
                return None
            total += sum(n for topic, n in counts.items() if _rollout_channel(topic))
    return total


def _rollout_channel(topic: str) -> bool:
    try:
        return not topic.endswith(keys.REJECTED_SUFFIX) and keys.family(topic) == "rollout"
    except ValueError:  # a channel that is no lanebus key
        return False


def load_rollouts(sources: list[str | Path], obs_shape: tuple[int, ...], n_actions: int,
                  episode_steps: int, progress: bool = False, bounds: LimitsConfig | None = None) -> OfflineData:
    """Every valid Rollout of ``sources``, once each (``progress``: a bar over the rollouts read; ``bounds``:
    the run's ``--limits.*``, else their defaults)."""
    bounds = bounds or LimitsConfig()
    limits = RolloutLimits(tuple(obs_shape), n_actions, 65536, episode_steps, episode_steps,
                           max_reward=bounds.max_reward, max_observation=bounds.max_observation)
    data, seen = OfflineData(), set()
    bar = tqdm(total=_rollouts_in(sources) if progress else None, unit="rollout", desc="load rollouts",
               disable=not progress, dynamic_ncols=True)
    with bar:
        for m in (m for source in sources for m in read_archive(source)):
            if m.type_name != "Rollout" or m.topic.endswith(keys.REJECTED_SUFFIX):
                continue
            bar.update()
            try:
                msg = wire.decode("Rollout", m.data)
                arrays = wire.check_rollout(msg, limits.obs_shape)
                check_rollout_contents(msg, arrays, limits)
            except wire.WireError as exc:
                data.skip(exc.kind)
                continue
            ident = (msg.actor_id, msg.actor_epoch, msg.seq)
            if ident in seen:
                data.skip("duplicate")
                continue
            seen.add(ident)
            data.pieces.append((arrays["observations"], arrays["actions"], arrays["rewards"], bool(msg.terminated)))
            data.steps += len(arrays["actions"])
            if msg.terminated or msg.truncated:
                data.episodes += 1
                data.returns.append(float(msg.episode_return))
    return data


def learn_offline(cfg: RunConfig, sources: list[str | Path], run_dir: str | Path, progress: bool = True) -> dict:
    """Train ``cfg.offline.method`` on the rollouts of ``sources``; writes the run folder, returns the summary."""
    set_single_thread()  # one torch thread and one BLAS thread, as every lanebus process
    folder = RunFolder(Path(run_dir))
    (folder.root / "logs").mkdir(parents=True, exist_ok=True)
    folder.config.write_text(dumps_json(cfg))
    env = make_env(cfg.env, seed=cfg.seed)
    obs_shape, n_actions = env_spec(env)
    episode_steps = max_episode_steps(env)
    env.close()
    data = load_rollouts(sources, obs_shape, n_actions, episode_steps, progress=progress, bounds=cfg.limits)
    if data.steps == 0:
        raise ArchiveError(f"no usable rollouts in {[str(s) for s in sources]} for this env ({cfg.env.id}, "
                         f"observations {obs_shape}); left out: {data.left_out or 'none'}")
    replay = data.replay(cfg.dqn.n_step, cfg.dqn.gamma)
    off = cfg.offline
    nets = QNetworks(obs_shape, n_actions, cfg.dqn, cfg.seed, total_updates=off.updates)
    alpha = off.cql_alpha if off.method == "cql" else 0.0
    rng = np.random.default_rng(cfg.seed)
    metrics_key, weights_key = keys.metrics(cfg.run, "learner", 0), keys.weights(cfg.run)
    about = {"sources": json.dumps([str(s) for s in sources]), "method": off.method,
             "transitions": str(data.steps), "episodes": str(data.episodes)}
    start = time.monotonic()
    last: dict[str, float] = {}
    with ArchiveWriter(folder.archive, metadata={"config": {"json": dumps_json(cfg)}, "offline": about}) as archive:
        for u in tqdm(range(1, off.updates + 1), disable=not progress, unit="update", desc=f"offline {off.method}",
                      dynamic_ncols=True):
            last = nets.update(replay.sample(cfg.dqn.batch_size, rng), cql_alpha=alpha)
            if u % off.log_every == 0 or u == off.updates:
                values = {**last, "learner/updates": float(u), "offline/transitions": float(data.steps),
                          "learner/updates_per_s": u / max(time.monotonic() - start, 1e-9)}
                now = time.time_ns()
                archive.add(metrics_key, wire.encode(wire.Metrics(role="learner", id=0, wall_time=now / 1e9,
                                                                  values=values)), now)
                archive.add(weights_key, wire.encode(to_message(nets.q.state_dict(), u // off.log_every, "dqn", u)),
                            now)
    seconds = time.monotonic() - start
    save_checkpoint(folder.checkpoint, nets.q.state_dict(),
                    {"algo": "dqn", "version": off.updates // off.log_every, "updates": off.updates,
                     "env_steps": 0, "config": to_dict(cfg), "selected": "final",
                     "offline": {"method": off.method, "transitions": data.steps, "sources": [str(s) for s in sources]}})
    summary = {"offline/method": off.method, "offline/transitions": data.steps, "offline/episodes": data.episodes,
               "offline/data_mean_return": float(np.mean(data.returns)) if data.returns else float("nan"),
               "offline/left_out": data.left_out, "offline/updates": off.updates, "offline/seconds": seconds,
               **{k: v for k, v in last.items()}}
    folder.learner_summary.write_text(json.dumps(summary, indent=2, sort_keys=True))
    return summary
