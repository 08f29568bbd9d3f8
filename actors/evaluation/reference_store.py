"""The references' episodes, kept: each played once per task, policy, seed and code, then read back.

The references (random, the constant policies, the expert, the rules, the planner) do not depend on training,
so their episodes are stored, seed by seed, under a key of the task: a hash of the env's config (less what a
policy observes), the installed highway-env and gymnasium, the source of the code they drive with and the
evaluation protocol. An evaluation takes every (policy, seed) it finds and plays only the others, so a run
of 2 episodes on seeds the shipped file holds plays no reference at all. Two places hold them, looked up in
this order:

- the user's cache, written by every evaluation that played some: ``$LANEBUS_CACHE_DIR/references``, else
  ``$XDG_CACHE_HOME/lanebus/references`` (``~/.cache/lanebus/references``);
- the episodes shipped with lanebus (``shipped_references/`` beside this module), written by
  ``python bench/references.py`` for the default task's test seeds, so that a first run of the default task
  plays only its own policy.

A task whose code or versions changed has another key, so its old episodes are never found: the references
are then played again.

    key = task_key(cfg)
    kept = load(key)                         # {policy: {seed: episode dict}}, {} if nothing is kept
    save(key, {"expert": {10000: {...}}})    # merged into the user's cache
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from importlib import metadata
from pathlib import Path

from lanebus.common.config import RunConfig
from lanebus.common.config.options import to_dict

__all__ = ["EVAL_PROTOCOL", "SHIPPED", "Kept", "task_key", "cache_dir", "load", "read", "save"]

EVAL_PROTOCOL = 3  # bump when how an episode is played or scored changes: it invalidates every kept episode
SHIPPED = Path(__file__).with_name("shipped_references")

Kept = dict[str, dict[int, dict]]  # policy -> seed -> an Episode's fields


def _driving_code() -> bytes:
    """The source of every module the references' driving depends on."""
    from lanebus.actors.evaluation import expert, planner, rules
    from lanebus.actors.rollout import policies
    from lanebus.common.envs import factory, fast_road, fast_sim, fast_vehicles, lane_safety, lane_switch

    modules = (expert, planner, rules, policies, lane_switch, factory, lane_safety, fast_sim, fast_road,
               fast_vehicles)
    return b"".join(Path(m.__file__).read_bytes() for m in modules)


def task_key(cfg: RunConfig) -> str:
    """The key of ``cfg.env``'s references with today's code and versions."""
    # what the policy observes and which of its actions are masked do not change how the references drive
    env = {k: v for k, v in to_dict(cfg.env).items() if k not in ("observation", "vehicles", "mask_no_ops")}
    versions = {p: metadata.version(p) for p in ("highway-env", "gymnasium")}
    key = json.dumps({"env": env, "versions": versions, "protocol": EVAL_PROTOCOL}, sort_keys=True).encode()
    return hashlib.sha256(key + _driving_code()).hexdigest()[:16]


def cache_dir() -> Path:
    """The user's cache of references' episodes (``$LANEBUS_CACHE_DIR/references`` first)."""
    if os.environ.get("LANEBUS_CACHE_DIR"):
        return Path(os.environ["LANEBUS_CACHE_DIR"]) / "references"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "lanebus" / "references"


def read(path: Path) -> Kept:
    """The episodes of one file ({} if there is none)."""
    if not path.is_file():
        return {}
    episodes = json.loads(path.read_text())["episodes"]
    return {policy: {int(s): e for s, e in by_seed.items()} for policy, by_seed in episodes.items()}


def load(key: str) -> Kept:
    """Every kept episode of ``key``: those shipped, overlaid by the user's cache."""
    kept: Kept = {}
    for folder in (SHIPPED, cache_dir()):
        for policy, by_seed in read(folder / f"{key}.json").items():
            kept.setdefault(policy, {}).update(by_seed)
    return kept


def _dumps(about: dict, kept: Kept) -> str:
    """JSON with one line per episode, so that a regenerated file's diff shows which episodes changed."""
    blocks = []
    for policy in sorted(kept):
        lines = ",\n".join(f'    "{s}": {json.dumps(kept[policy][s], sort_keys=True)}' for s in sorted(kept[policy]))
        blocks.append(f"  {json.dumps(policy)}: {{\n{lines}\n  }}")
    return f'{{"about": {json.dumps(about, sort_keys=True)},\n"episodes": {{\n' + ",\n".join(blocks) + "\n}}\n"


def save(key: str, episodes: Kept, folder: Path | None = None, about: dict | None = None) -> Path:
    """Merges ``episodes`` into ``key``'s file in ``folder`` (the user's cache by default): under a lock, written
    whole, then renamed into place, so concurrent evaluations neither lose each other's episodes nor read half
    a file; ``about``: what the file is, for a reader."""
    folder = folder or cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.json"
    with open(folder / f".{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        merged = read(path)
        for policy, by_seed in episodes.items():
            merged.setdefault(policy, {}).update(by_seed)
        if about is None and path.is_file():
            about = json.loads(path.read_text()).get("about", {})
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(_dumps(about or {}, merged))
        tmp.replace(path)
    return path
