"""The verbs that work from a run's config: train and collect (a whole run), actor, learner and record (one of
its processes), router, replay, learn and eval.

Each has a ``prepare_*`` (its host options, its config, its checks: a bad env id, run name, policy, checkpoint
or file is named before any process starts or any folder is made) returning ``(config, host)``, and a
``run_*`` that does the work with them.
"""

from __future__ import annotations

import argparse
import json
import sys

from lanebus.common.bus import keys
from lanebus.common.config import HostConfig, RunConfig, check_actor_count
from lanebus.deploy.cli.config import host_config, resolve_config
from lanebus.deploy.cli.joining import join_coordinator, refuse_read_only_session

__all__ = ["prepare_train", "prepare_collect", "prepare_joining", "prepare_router", "prepare_replay",
           "prepare_learn", "prepare_eval", "run_train", "run_collect", "run_actor", "run_learner", "run_record",
           "run_router", "run_replay", "run_learn", "run_eval"]

Prepared = tuple[RunConfig, HostConfig]


def _check_env_and_run(cfg: RunConfig) -> None:
    """Named here, before a process or folder is made."""
    from lanebus.common.envs.factory import check_env_id

    check_env_id(cfg.env.id)
    keys.validate_run_name(cfg.run)


def prepare_train(args: argparse.Namespace) -> Prepared:
    host = host_config(args)
    cfg = resolve_config(args)
    _check_env_and_run(cfg)
    check_actor_count(cfg)
    return cfg, host


def prepare_collect(args: argparse.Namespace) -> Prepared:
    """As train; and a bad policy name is named before anything starts."""
    from lanebus.actors.evaluation.evaluate import policy_by_name
    from lanebus.common.envs.factory import make_env

    cfg, host = prepare_train(args)
    if cfg.collect.policy != "trained":
        env = make_env(cfg.env)
        try:
            policy_by_name(cfg.collect.policy, env, cfg)
        finally:
            env.close()
    return cfg, host


def prepare_joining(args: argparse.Namespace) -> Prepared:
    """actor, learner, record: pinned to --cores first (every thread started from here on, Zenoh's and torch's,
    inherits it), then the run's config from its coordinator where --config is not given."""
    host = host_config(args)
    if host.cores:
        from lanebus.deploy.launch.placement import pin

        pin(host.core_list)
    join_coordinator(args, host)
    cfg = resolve_config(args)
    refuse_read_only_session(args.role, cfg.bus)
    return cfg, host


def prepare_router(args: argparse.Namespace) -> Prepared:
    return resolve_config(args), HostConfig()


def prepare_replay(args: argparse.Namespace):
    """A ReplayConfig (not a run's config), its archives checked before anything is sent."""
    from lanebus.deploy.archive.replay import replay_config

    return replay_config(args), HostConfig()


def prepare_learn(args: argparse.Namespace) -> Prepared:
    cfg = resolve_config(args)
    _check_env_and_run(cfg)
    return cfg, HostConfig()


def prepare_eval(args: argparse.Namespace) -> Prepared:
    """Another env's or shape's network is named before any episode is played."""
    from lanebus.actors.evaluation.evaluate import check_checkpoint_fits
    from lanebus.common.envs.factory import make_env

    cfg = resolve_config(args)
    _check_env_and_run(cfg)
    if args.video and not args.video.lower().endswith(".gif"):
        raise ValueError(f"--video {args.video!r}: the file name must end in .gif")
    env = make_env(cfg.env)
    try:
        check_checkpoint_fits(cfg, args.checkpoint, env)
    finally:
        env.close()
    return cfg, HostConfig()


def run_train(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    from lanebus.deploy.launch.launcher import train

    train(cfg, quiet=args.quiet, resume=args.resume, host=host)


def run_collect(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    from lanebus.deploy.launch.launcher import train

    train(cfg, quiet=args.quiet, host=host)


def run_actor(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    if cfg.collect.policy:  # `lanebus collect`: a fixed policy drives
        from lanebus.actors.collect import CollectActor

        CollectActor(cfg, args.id).run()
    else:
        from lanebus.actors.rollout.role import run_actor as rollout_actor

        rollout_actor(cfg, args.id)


def run_learner(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    from lanebus.learner.role import run_learner as learner

    learner(cfg, args.run_dir, resume=args.resume)


def run_record(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    from lanebus.deploy.archive.recorder import run_recorder

    run_recorder(cfg, args.archive, compression=args.compression)


def run_router(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    from lanebus.deploy.launch.router import run_router as router

    router(cfg.bus)


def run_replay(args: argparse.Namespace, cfg, host: HostConfig) -> None:
    from lanebus.deploy.archive.replay import replay

    print(replay(args.archives, cfg, progress=not args.quiet).format())


def run_learn(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    from lanebus.deploy.archive.learn_offline import run_learn as learn

    learn(cfg, args.sources, quiet=args.quiet)


def run_eval(args: argparse.Namespace, cfg: RunConfig, host: HostConfig) -> None:
    from lanebus.actors.evaluation.evaluate import evaluate_run
    from lanebus.actors.evaluation.table import format_eval

    if args.video:
        from lanebus.actors.evaluation.evaluate import policy_by_name
        from lanebus.actors.evaluation.video import record_episode

        seed = cfg.eval.seed if args.video_seed is None else args.video_seed
        shown = record_episode(cfg, lambda env: policy_by_name(args.video_policy, env, cfg, args.checkpoint, seed),
                               seed, args.video, name=args.video_policy)
        print(f"video: {shown['video']} ({shown['frames']} frames, {shown['steps']} steps, return "
              f"{shown['return']:.2f}{', crashed' if shown['crashed'] else ''})", file=sys.stderr)
    if not (args.video and args.no_table):
        results = [r.as_dict() for r in evaluate_run(cfg, args.checkpoint, progress=True)]
        print(json.dumps(results, indent=2) if args.json else format_eval(results, cfg.eval.seed))
