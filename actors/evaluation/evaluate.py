"""Evaluation over fixed seeds: the trained greedy policy beside every reference, on the same episodes.

The references of lane switching are uniform random, each constant policy
(always-left, always-stay, always-right), the rule-based expert
(actors/evaluation/expert.py), the hand-written rules that leave safety to the
env's guard (farthest-gap, guard-decides: actors/evaluation/rules.py) and, as the
ceiling, a lookahead planner on copies of the true simulator (actors/evaluation/planner.py;
``--eval.planner false`` leaves it out); any other env gets random and one constant policy per
action. Episode k of every policy is reset with seed ``cfg.eval.seed + k`` (the test set by
default: common/config/seeds.py). Episodes run in a pool of processes (one torch thread each),
and the references' episodes are kept per task, policy, seed and code (they do not depend on
training; actors/evaluation/reference_store.py), so a run pays only for its own policy.

    results = evaluate_run(cfg, "runs/local-.../checkpoint.safetensors")
    print(format_eval(results))
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lanebus.actors.evaluation import reference_store
from lanebus.actors.evaluation.rules import RULES
from lanebus.actors.rollout.policies import ConstantPolicy, EnvMasked, RandomPolicy, behaviour_policy
from lanebus.common.bus.weights import load_checkpoint
from lanebus.common.config import RunConfig
from lanebus.common.config.options import from_dict, to_dict
from lanebus.common.envs.factory import crashed, env_spec, make_env
from lanebus.common.threads import set_single_thread

PLANNER = "planner"  # the reference that sees the true simulator: the ceiling
PLANNER_COST = 40  # a planner's episode plays about this many episodes' worth of simulator steps

__all__ = ["PLANNER", "Episode", "EvalResult", "play_episode", "summarize", "greedy_policy", "greedy_policy_from_checkpoint",
           "reference_specs", "references_key", "evaluated_references", "policy_by_name", "evaluate_run", "play_policies", "paired", "compare", "beats"]


@dataclass(frozen=True)
class Episode:
    ret: float
    length: int
    crashed: bool
    mean_speed: float  # [m/s] mean over decision steps of the ego's speed; nan for envs without one
    lane_changes: int


@dataclass(frozen=True)
class EvalResult:
    policy: str
    episodes: int
    mean_return: float
    std_return: float
    stderr_return: float  # std / sqrt(episodes - 1): the standard error of the mean return
    crash_rate: float
    mean_speed: float
    lane_changes: float  # per episode
    mean_length: float
    returns: tuple[float, ...] = ()  # per episode, in seed order: lets two policies be compared seed by seed

    def as_dict(self) -> dict:
        return asdict(self)


def play_episode(env, policy, seed: int) -> Episode:
    """One episode reset with ``seed``."""
    obs, _ = env.reset(seed=seed)
    total, length, done, info, speeds, changes = 0.0, 0, False, {}, [], 0
    while not done:
        action, _ = policy.select_action(np.asarray(obs, dtype=np.float32))
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        length += 1
        if "speed" in info:
            speeds.append(float(info["speed"]))
        changes += int(bool(info.get("lane_change", False)))
        done = terminated or truncated
    return Episode(total, length, crashed(info), float(np.mean(speeds)) if speeds else math.nan, changes)


def _stderr(x: np.ndarray) -> float:
    """std / sqrt(n - 1) with the population std: the standard error of the mean of ``x``."""
    return float(x.std() / math.sqrt(max(len(x) - 1, 1)))


def summarize(name: str, episodes: list[Episode]) -> EvalResult:
    r = np.asarray([e.ret for e in episodes])
    return EvalResult(name, len(r), float(r.mean()), float(r.std()), _stderr(r),
                      float(np.mean([e.crashed for e in episodes])),
                      float(np.mean([e.mean_speed for e in episodes])),
                      float(np.mean([e.lane_changes for e in episodes])),
                      float(np.mean([e.length for e in episodes])), tuple(float(x) for x in r))


def greedy_policy(cfg: RunConfig, state: dict, env):
    """The run's greedy policy with the network weights ``state`` (masked as it trained, env.mask_no_ops)."""
    obs_shape, n_actions = env_spec(env)
    policy = behaviour_policy(cfg, obs_shape, n_actions, seed=cfg.eval.seed, greedy=True)
    policy.net.load_state_dict(state)
    return EnvMasked(policy, env) if cfg.env.mask_no_ops else policy


def greedy_policy_from_checkpoint(cfg: RunConfig, path: str | Path, env):
    return greedy_policy(cfg, load_checkpoint(path, arrays=True)[0], env)


def check_checkpoint_fits(cfg: RunConfig, path: str | Path, env) -> None:
    """ValueError, before any episode is played, if the network in ``path`` is not the one ``cfg`` builds for
    ``env`` (another env's observations or actions, other hidden sizes or another algo's network)."""
    state, header = load_checkpoint(path, arrays=True)
    obs_shape, n_actions = env_spec(env)
    expected = behaviour_policy(cfg, obs_shape, n_actions, greedy=True).net.state_dict()
    got = {k: tuple(v.shape) for k, v in state.items()}
    want = {k: tuple(v.shape) for k, v in expected.items()}
    if got != want:
        trained, algo = header.get("config", {}), header.get("algo", "?")
        name = next((k for k in sorted(set(got) | set(want)) if got.get(k) != want.get(k)))
        raise ValueError(
            f"checkpoint {str(path)!r} holds a {algo} network trained on {trained.get('env', {}).get('id', '?')} "
            f"(hidden sizes {trained.get(algo, {}).get('hidden', '?')}) that does not fit {cfg.algo} on {cfg.env.id} "
            f"(observations {obs_shape}, {n_actions} actions): tensor {name!r} is {got.get(name, 'missing')} in the "
            f"file, {want.get(name, 'not there')} here. Evaluate it without --env, --algo or hidden-size flags: "
            f"its own config comes from its header")


def reference_specs(env) -> list[tuple[str, tuple]]:
    """(name, spec) of each reference policy for ``env``; specs are plain tuples a worker rebuilds."""
    indexes = getattr(getattr(env.unwrapped, "action_type", None), "actions_indexes", None)
    specs = [("random", ("random",))]
    if indexes and "IDLE" in indexes:
        for label, name in (("LANE_LEFT", "always-left"), ("IDLE", "always-stay"), ("LANE_RIGHT", "always-right")):
            specs.append((name, ("constant", int(indexes[label]))))
        specs.append(("expert", ("expert",)))
        specs += [(name, ("rule", name)) for name in RULES]
        specs.append((PLANNER, ("planner",)))
    else:
        specs += [(f"always-{a}", ("constant", a)) for a in range(env_spec(env)[1])]
    return specs


def _policy(spec: tuple, env, cfg: RunConfig, seed: int):
    kind = spec[0]
    if kind == "random":
        return RandomPolicy(env_spec(env)[1], seed)  # reseeded per episode: results do not depend on chunking
    if kind == "constant":
        return ConstantPolicy(spec[1])
    if kind == "expert":
        from lanebus.actors.evaluation.expert import LaneSwitchExpert

        return LaneSwitchExpert(env)
    if kind == "rule":
        return RULES[spec[1]](env)
    if kind == "planner":
        from lanebus.actors.evaluation.planner import LookaheadPlanner

        return LookaheadPlanner(env)
    if kind == "trained":
        return greedy_policy_from_checkpoint(cfg, spec[1], env)
    raise ValueError(f"unknown policy spec {spec!r}")


def policy_by_name(name: str, env, cfg: RunConfig, checkpoint: str | Path | None = None, seed: int = 0):
    """'trained' (the checkpoint's greedy policy) or a reference by its table name: expert, always-stay, ..."""
    if name == "trained":
        return _policy(("trained", str(checkpoint)), env, cfg, seed)
    specs = dict(reference_specs(env))
    if name not in specs:
        raise ValueError(f"policy {name!r} is not valid for {cfg.env.id}; choose one of {['trained', *specs]}")
    return _policy(specs[name], env, cfg, seed)


def _play_chunk(job: tuple[str, tuple, list[int]]) -> list[dict]:
    """A worker's share: one policy on some seeds (rebuilt here from plain data; numpy only, one thread)."""
    set_single_thread()
    cfg_json, spec, seeds = job
    cfg = from_dict(RunConfig, json.loads(cfg_json))
    env = make_env(cfg.env)
    fixed = None if spec[0] == "random" else _policy(spec, env, cfg, 0)  # random is reseeded per episode
    out = [asdict(play_episode(env, fixed or _policy(spec, env, cfg, s), s)) for s in seeds]
    env.close()
    return out


def references_key(cfg: RunConfig) -> str:
    """The key under which ``cfg``'s evaluation keeps its references' episodes (reference_store.py)."""
    return reference_store.task_key(cfg)


def evaluated_references(cfg: RunConfig) -> list[tuple[str, tuple]]:
    """(name, spec) of the references ``cfg``'s evaluation plays: all but the planner with --eval.planner false."""
    env = make_env(cfg.env)
    refs = [(n, spec) for n, spec in reference_specs(env) if cfg.eval.planner or n != PLANNER]
    env.close()
    return refs


def _spawn_pool(processes: int):
    """A pool of spawned workers. A script read from standard input (``python -``) has ``__main__.__file__``
    '<stdin>', which each spawned worker would try to run and die on, restarted by the pool forever: that name is
    hidden while the workers start (they need nothing of ``__main__``)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is None or os.path.isfile(path):
        return multiprocessing.get_context("spawn").Pool(processes)
    del main.__file__
    try:
        return multiprocessing.get_context("spawn").Pool(processes)
    finally:
        main.__file__ = path


def _run_jobs(jobs, processes: int, progress) -> list[list[dict]]:
    if processes <= 1:
        results = []
        for job in jobs:
            results.append(_play_chunk(job))
            progress(len(job[2]))
        return results
    with _spawn_pool(processes) as pool:
        results = []
        for job, res in zip(jobs, pool.imap(_play_chunk, jobs)):
            results.append(res)
            progress(len(job[2]))
        return results


SPAWN_EPISODES = 8  # episodes a worker process must play to earn its start (importing torch and the env)


def _worker_count(episodes: int) -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    return max(1, min(8, cores, episodes // SPAWN_EPISODES))


def evaluate_run(cfg: RunConfig, checkpoint: str | Path | None, progress: bool = False, processes: int = 0,
                 cache: bool = True) -> list[EvalResult]:
    """The trained greedy policy (if ``checkpoint``) and every reference, on seeds eval.seed + k.

    ``processes``: worker processes (0: one per core, at most 8, and none for an evaluation of fewer than
    SPAWN_EPISODES episodes per worker, which plays faster here than workers start); ``progress``: a progress bar;
    ``cache``: take the references' kept episodes and keep those played here (False: play every one, keep none).
    Every episode is seeded, so the results are the same whichever process plays it.
    """
    refs = evaluated_references(cfg)
    seeds = [cfg.eval.seed + k for k in range(cfg.eval.episodes)]
    key = reference_store.task_key(cfg)
    kept = reference_store.load(key) if cache else {}
    todo = [(f"{cfg.algo} (greedy)", ("trained", str(checkpoint)), seeds)] if checkpoint else []
    todo += [(name, spec, [s for s in seeds if s not in kept.get(name, {})]) for name, spec in refs]
    played = play_policies(cfg, [t for t in todo if t[2]], processes, progress, len(seeds) * len(todo))
    if cache and any(name in dict(refs) for name in played):
        reference_store.save(key, {name: by_seed for name, by_seed in played.items() if name in dict(refs)})
    episodes = {name: {**kept.get(name, {}), **played.get(name, {})} for name, _, _ in todo}
    return [summarize(name, [Episode(**episodes[name][s]) for s in seeds]) for name, _, _ in todo]


def play_policies(cfg: RunConfig, todo: list[tuple[str, tuple, list[int]]], processes: int = 0,
                  progress: bool = False, total: int = 0) -> dict[str, dict[int, dict]]:
    """Plays each (name, spec, seeds) of ``todo`` in a pool of workers: {name: {seed: Episode fields}}; the bar
    counts to ``total`` episodes (those not played here count as done)."""
    episodes = sum(len(seeds) for _, _, seeds in todo)
    processes = processes or _worker_count(sum(len(seeds) * (PLANNER_COST if spec[0] == "planner" else 1)
                                               for _, spec, seeds in todo))
    cfg_json = json.dumps(to_dict(cfg))
    labelled = []
    for name, spec, seeds in todo:
        chunk = 1 if spec[0] == "planner" else max(1, math.ceil(len(seeds) / max(1, processes)))
        labelled += [(name, (cfg_json, spec, seeds[i:i + chunk])) for i in range(0, len(seeds), chunk)]
    out: dict[str, dict[int, dict]] = {}
    with tqdm(total=max(total, episodes), initial=max(total, episodes) - episodes, unit="ep", desc="eval",
              disable=not progress, dynamic_ncols=True) as bar:
        for (name, job), eps in zip(labelled, _run_jobs([job for _, job in labelled], processes, bar.update)):
            out.setdefault(name, {}).update(zip(job[2], eps))
    return out


def paired(a: EvalResult, b: EvalResult) -> bool:
    """Whether ``a`` and ``b`` carry per-episode returns of the same seeds (one evaluation), so differ seed by seed."""
    return len(a.returns) == len(b.returns) == a.episodes == b.episodes > 1


def compare(a: EvalResult, b: EvalResult, z: float = 2.0) -> tuple[float, float, str]:
    """(mean return difference a - b, its standard error, 'beats' / 'below' beyond ``z`` of them, else 'ties').

    Every policy of an evaluation plays the same seeds, so where both carry their per-episode returns the
    standard error is that of the per-seed differences (a paired comparison: the traffic of a seed, which
    moves every policy's return alike, cancels); otherwise the unpaired hypot of the two standard errors.
    """
    diff = a.mean_return - b.mean_return
    if paired(a, b):
        se = _stderr(np.asarray(a.returns) - np.asarray(b.returns))
    else:
        se = math.hypot(a.stderr_return, b.stderr_return)
    return diff, se, "beats" if diff > z * se else ("below" if -diff > z * se else "ties")


def beats(a: EvalResult, b: EvalResult, z: float = 2.0) -> bool:
    """True when ``a``'s mean return is above ``b``'s by more than ``z`` standard errors of the difference."""
    return compare(a, b, z)[2] == "beats"
