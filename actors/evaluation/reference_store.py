"""The references' results, kept: played once per env config, seeds, policies and code, then read back.

The references (random, the constant policies, the expert) do not depend on training, so their results on a
set of seeds are stored under a key: a hash of the env's config (less what a policy observes), the seeds, the
policy names, the installed highway-env and gymnasium, the source of the code they drive with and the
evaluation protocol. Two places hold them, looked up in this order:

- the user's cache, written by every evaluation that played them: ``$LANEBUS_CACHE_DIR/references``, else
  ``$XDG_CACHE_HOME/lanebus/references`` (``~/.cache/lanebus/references``);
- the results shipped with lanebus (``shipped_references/`` beside this module), written by
  ``python bench/references.py`` for the default task's evaluation seeds, so that a first run of the default
  task plays only its own policy.

A result whose code or versions changed has another key, so it is never found: the references are then
played again.

    key = reference_key(cfg, seeds, names)
    results = load(key)            # None: play them, then save(key, results)
"""

from __future__ import annotations

import hashlib
import json
import os
from importlib import metadata
from pathlib import Path

from lanebus.common.config import RunConfig
from lanebus.common.config.options import to_dict

__all__ = ["EVAL_PROTOCOL", "SHIPPED", "reference_key", "cache_dir", "load", "save"]

EVAL_PROTOCOL = 2  # bump when how an episode is played or scored changes: it invalidates every kept result
SHIPPED = Path(__file__).with_name("shipped_references")


def _driving_code() -> bytes:
    """The source of every module the references' driving depends on."""
    from lanebus.actors.evaluation import expert, rules
    from lanebus.actors.rollout import policies
    from lanebus.common.envs import factory, fast_road, fast_sim, fast_vehicles, lane_safety, lane_switch

    modules = (expert, rules, policies, lane_switch, factory, lane_safety, fast_sim, fast_road, fast_vehicles)
    return b"".join(Path(m.__file__).read_bytes() for m in modules)


def reference_key(cfg: RunConfig, seeds: list[int], names: list[str]) -> str:
    """The key of the references ``names`` played on ``seeds`` of ``cfg.env`` with today's code."""
    # what the policy observes does not change how the references drive: one key for every observation
    env = {k: v for k, v in to_dict(cfg.env).items() if k not in ("observation", "vehicles")}
    versions = {p: metadata.version(p) for p in ("highway-env", "gymnasium")}
    key = json.dumps({"env": env, "seeds": seeds, "names": names, "versions": versions,
                      "protocol": EVAL_PROTOCOL}, sort_keys=True).encode()
    return hashlib.sha256(key + _driving_code()).hexdigest()[:16]


def cache_dir() -> Path:
    """The user's cache of references' results (``$LANEBUS_CACHE_DIR/references`` first)."""
    if os.environ.get("LANEBUS_CACHE_DIR"):
        return Path(os.environ["LANEBUS_CACHE_DIR"]) / "references"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "lanebus" / "references"


def load(key: str) -> list[dict] | None:
    """The kept results of ``key`` (EvalResult dicts), from the user's cache, else those shipped; None if neither
    holds them."""
    for folder in (cache_dir(), SHIPPED):
        path = folder / f"{key}.json"
        if path.is_file():
            return json.loads(path.read_text())["results"]
    return None


def save(key: str, results: list[dict], folder: Path | None = None, about: dict | None = None) -> Path:
    """Writes ``results`` under ``key`` into ``folder`` (the user's cache by default), whole, then renamed into
    place, so that concurrent evaluations never read half a file; ``about``: what the file is, for a reader."""
    folder = folder or cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.json"
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"about": about or {}, "results": results}, indent=1) + "\n")
    tmp.replace(path)
    return path
