"""Where a verb's config comes from: defaults < a --config file (or the run folder, archive, checkpoint or
coordinator the verb names) < flags; and a process's own --cores, --roles and --wait-s."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lanebus.common.config import HostConfig, RunConfig
from lanebus.common.config.options import from_dict, load_toml, merge, overrides_from_args
from lanebus.deploy.cli.joining import JOINING_ROLES

__all__ = ["HOST_OPTIONS", "host_config", "resolve_config"]

HOST_OPTIONS = {"train": {"cores", "roles", "wait_s"}, "collect": {"cores"}, **{r: {"cores", "wait_s"} for r in JOINING_ROLES}}


def host_config(args: argparse.Namespace) -> HostConfig:
    """This process's --cores, --roles and --wait-s (ConfigError naming a bad one)."""
    return from_dict(HostConfig, overrides_from_args(args, prefix="host:"))


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """Defaults < the --config file (for eval: else the checkpoint's own config; for collect with a checkpoint:
    else its env; for a role that joined a run: the coordinator's) < flags."""
    data = _base_config(args)
    overrides = overrides_from_args(args)
    if getattr(args, "role", None) == "collect":
        trained = args.policy.endswith(".safetensors")
        if trained and not Path(args.policy).is_file():
            raise FileNotFoundError(f"collect: checkpoint {args.policy!r} does not exist")
        overrides = merge(overrides, {"collect": {"policy": "trained" if trained else args.policy,
                                                  "checkpoint": args.policy if trained else ""}})
    return from_dict(RunConfig, merge(data, overrides))


def _base_config(args: argparse.Namespace) -> dict:
    """The config values the flags override: the --config file's, else those of what the verb was given."""
    if not args.config and getattr(args, "fetched", None) is not None:
        return args.fetched
    if not args.config and getattr(args, "resume", None) and isinstance(args.resume, str):
        config = Path(args.resume) / "config.json"
        if not config.is_file():
            raise FileNotFoundError(f"--resume {args.resume}: no config.json there; is it a lanebus run folder?")
        return json.loads(config.read_text())
    if not args.config and getattr(args, "sources", None):
        from lanebus.deploy.archive.learn_offline import archived_config

        data = archived_config(args.sources[0])
        data["algo"] = "dqn"
        data["run"] = f"{data.get('run', 'local')}-offline"
        return data
    if not args.config and getattr(args, "role", None) == "collect" and args.policy.endswith(".safetensors") \
            and Path(args.policy).is_file():  # the env the checkpoint's network was trained on
        from lanebus.common.bus.weights import load_checkpoint

        return {"env": load_checkpoint(args.policy, arrays=True)[1].get("config", {}).get("env", {})}
    if not args.config and getattr(args, "checkpoint", None):
        from lanebus.common.bus.weights import load_checkpoint

        return load_checkpoint(args.checkpoint, arrays=True)[1].get("config", {})
    if args.config:
        path = Path(args.config)
        return json.loads(path.read_text()) if path.suffix == ".json" else load_toml(path)
    return {}
