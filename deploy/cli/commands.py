"""The ``lanebus`` command line: parsing lives here, each verb calls a typed ``main``.

    lanebus train --env CartPole-v1 --steps 20000
    lanebus inspect runs/local-20261213-120000/archive.mcap
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import logging
import os
import signal
import sys
from pathlib import Path

from lanebus.common.bus import keys
from lanebus.common.config import BusConfig, HostConfig, RunConfig
from lanebus.common.config.options import ConfigError, add_arguments, from_dict, load_toml, merge, overrides_from_args

__all__ = ["main", "build_parser", "resolve_config"]

ROLES = {
    "train": "a run and its coordinator: router (or --bus.connect), recorder, learner and actors as processes "
             "(--roles: only some here, the others started by hand on any host), then evaluation",
    "actor": "one actor process: drives an env and publishes rollouts (started by train, or by hand on any "
             "host: --bus.connect ROUTER --run NAME)",
    "learner": "the learner process: trains on rollouts and broadcasts weights (started by train)",
    "record": "the recorder process: archives every message of a run to MCAP (started by train, or by hand: "
              "--bus.connect ROUTER --run NAME --archive PATH)",
    "router": "a Zenoh router on its own (--bus.listen, --bus.config-file), up across runs: `train --bus.connect` "
              "and roles started by hand on any host use it",
    "inspect": "print an MCAP archive's channels (counts, rates, sizes, sequence gaps), policy versions, run "
               "config, time span, schemas, metadata and whether it was finished",
    "replay": "publish archived messages back onto the bus (their original bytes, in log-time order) at the "
              "recorded pace or faster, under their run name or a new one",
    "monitor": "a live terminal dashboard of a run (roles alive, actors, learner, recorder, rejected messages, "
               "return against env steps), built only from its bus messages; it publishes nothing",
    "recover": "rewrite every complete message of an unfinished archive (a killed recorder's) into a finished one",
    "eval": "evaluate a checkpoint on fixed seeds beside random, the constant policies and the expert",
    "collect": "actors drive a fixed policy (the expert, random, a constant one or a checkpoint) only to record "
               "data: router, recorder, a counting learner and actors, no learning",
    "learn": "offline DQN or CQL from archived rollouts (--from ARCHIVE...), no actor running; then the evaluation",
    "plot": "learning curves of one or more archived runs into a PNG: return and crash rate against env steps and "
            "wall time, loss, env steps/s, policy lag, or any metric by name (--metric)",
    "foxglove": "a Foxglove WebSocket server with a live run's channels and their protobuf schemas (subscribes "
                "only, with the run's read-only monitor user)",
}


JOINING_ROLES = ("actor", "learner", "record")  # without --config they fetch it from the run's coordinator
HOST_OPTIONS = {"train": {"cores", "roles", "wait_s"}, "collect": {"cores"}, **{r: {"cores", "wait_s"} for r in JOINING_ROLES}}


def _config_args(p: argparse.ArgumentParser, role: str) -> None:
    config_help = "a TOML (or JSON) file of config values; flags override it"
    if role in JOINING_ROLES:
        config_help += (" (without it: the config of run --run, fetched from its coordinator, `lanebus train`, "
                        "through --bus.connect; its bus options are this command's own)")
    p.add_argument("--config", metavar="FILE", help=config_help)
    add_arguments(p, RunConfig)
    if role in HOST_OPTIONS:
        add_arguments(p, HostConfig, prefix="host:", only=HOST_OPTIONS[role])


def host_config(args: argparse.Namespace) -> HostConfig:
    """This process's --cores, --roles and --wait-s (ConfigError naming a bad one)."""
    return from_dict(HostConfig, overrides_from_args(args, prefix="host:"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lanebus", description="Distributed actor-learner deep RL over Zenoh, archived to MCAP.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="roles:\n" + "\n".join(f"  {k:<9} {v}" for k, v in ROLES.items()))
    parser.add_argument("--log-level", default="warning", choices=["debug", "info", "warning", "error"],
                        help="logging level of this process (default: warning)")
    sub = parser.add_subparsers(dest="role", metavar="ROLE", required=True)
    for name, help_text in ROLES.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == "inspect":
            p.add_argument("archive", help="path of an .mcap file written by the recorder")
            p.add_argument("--json", action="store_true", help="print the summary as JSON")
            continue
        if name == "replay":
            from lanebus.deploy.archive.replay import ReplayConfig

            p.formatter_class = argparse.RawDescriptionHelpFormatter
            p.description = ("Publish archived messages back onto the bus: each on its channel's key, its bytes\n"
                             "unchanged, in log-time order across the files, reliable and blocking (none is dropped),\n"
                             "so a recorder, a learner or any subscriber takes them as it took the live run's.")
            p.epilog = ("Against a run started by `lanebus train`, replay presents the run's replay user\n"
                        "($LANEBUS_ROLE_CREDENTIALS if it is that user's file, else the run's *.replay.json that train\n"
                        "wrote for you, the user who started the run on --bus.connect); that\n"
                        "run's router lets only its launcher publish on its control key, so control messages under\n"
                        "that run's name are skipped and counted. With --bus.auth false it presents none; --bus.listen\n"
                        "is not used. At the end it prints how many messages went out per family, and what was\n"
                        "skipped and why. A truncated or corrupt file is refused before anything is sent.\n\n"
                        "  lanebus replay runs/local-*/archive.mcap --run again --speed 10\n"
                        "  lanebus replay a.mcap b.mcap --fast --topics rollout,weights --start 30 --end 90")
            p.add_argument("archives", nargs="+", metavar="ARCHIVE",
                           help="MCAP files written by the recorder (unfinished ones too), or run folders / "
                                "archive indexes (every piece of that archive), merged by log time")
            p.add_argument("--fast", action="store_true", help="as fast as the bus takes them: --speed 0")
            p.add_argument("--quiet", action="store_true", help="no progress bar")
            add_arguments(p, ReplayConfig)
            continue
        if name == "plot":
            from lanebus.deploy.observe.plot import X_AXES

            p.formatter_class = argparse.RawDescriptionHelpFormatter
            p.epilog = ("Every run's curves go on the same axes, one colour per run, named by the run of its config\n"
                        "metadata. Env steps are the learner's learner/env_steps (all actors); wall time counts from\n"
                        "the run's first metrics message. Return panels get the expert's and the best constant\n"
                        "policy's evaluation returns as lines when the run folder has a summary.json.\n\n"
                        "  lanebus plot runs/dqn-* runs/ppo-* -o curves.png\n"
                        "  lanebus plot runs/dqn-* --metric losses/q_values --metric actor/epsilon -o q.png\n"
                        "  lanebus plot runs/figures/dqn-20k-* --metric charts/mean_return --x steps -o return.png")
            p.add_argument("archives", nargs="+", metavar="ARCHIVE",
                           help="run folders, archive indexes or .mcap files (every piece of an archive is read)")
            p.add_argument("-o", "--out", required=True, metavar="FILE",
                           help="image to write (PNG; another suffix matplotlib knows, e.g. .svg or .pdf, picks "
                                "that format)")
            p.add_argument("--metric", action="append", default=[], metavar="NAME",
                           help="plot this metric, by its name in the Metrics messages (e.g. charts/episodic_return, "
                                "losses/q_values), instead of the default panels; repeat for more, one row each. "
                                "The learner's if it publishes NAME, else every other process's of the run merged "
                                "in time order. An unknown name is an error listing the names there are")
            p.add_argument("--x", default="both", choices=X_AXES,
                           help="x axis of the panels: env steps, wall time, or both side by side (default: both)")
            p.add_argument("--title", default=None, help="a title above the figure")
            p.add_argument("--no-references", action="store_true",
                           help="no evaluation reference lines (expert, best constant policy) on return panels")
            p.add_argument("--quiet", action="store_true", help="no progress bar")
            continue
        if name == "foxglove":
            from lanebus.deploy.observe.foxglove_bridge import FoxgloveConfig

            p.formatter_class = argparse.RawDescriptionHelpFormatter
            p.epilog = ("In Foxglove: Open connection > Foxglove WebSocket > ws://127.0.0.1:8765. Channels are the run's\n"
                        "keys, as in its archive; a Plot panel series for the learner's mean return is\n"
                        "  lanebus/<run>/metrics/learner/0.values[:]{key==\"charts/mean_return\"}.value\n"
                        "(quote the topic, \"lanebus/<run>/metrics/learner/0\".values..., if the run name has a '.').\n"
                        "Needs the foxglove-sdk package: pip install -e '.[foxglove]'.")
            add_arguments(p, FoxgloveConfig)
            continue
        if name == "monitor":
            from lanebus.deploy.observe.monitor_view import add_monitor_arguments

            add_monitor_arguments(p)
            continue
        if name == "recover":
            p.add_argument("broken", help="the unfinished .mcap file")
            p.add_argument("fixed", nargs="?", help="where to write the finished copy (default: BROKEN with "
                                                    ".recovered.mcap in place of .mcap)")
            continue
        _config_args(p, name)
        if name == "train":
            p.add_argument("--quiet", action="store_true", help="no progress bars or summary table")
            p.add_argument("--resume", metavar="RUN_DIR",
                           help="continue a run that was stopped or killed: its config.json (flags override it, "
                                "e.g. a larger --steps), its learner from resume.safetensors, its archive into "
                                "the next piece, new actors")
        elif name == "actor":
            p.add_argument("--id", type=int, default=None,
                           help="this actor's id, 0..actor-ids-1 (default: a free one, handed out by the run's "
                                "coordinator, so identical commands on many hosts each get their own)")
        elif name == "learner":
            p.add_argument("--run-dir", required=True, help="folder for the checkpoint and the summary")
            p.add_argument("--resume", action="store_true",
                           help="start from the run folder's resume.safetensors and catch up from its archive "
                                "(how the launcher restarts a crashed learner)")
        elif name == "record":
            p.add_argument("--archive", required=True,
                           help="path of the archive's first piece (.mcap); later pieces (NAME_0001.mcap, ...) and "
                                "NAME-index.json go beside it, and a recorder started again on the same path "
                                "(its predecessor crashed) adds the next piece and never overwrites one")
            p.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"],
                           help="MCAP chunk compression (default: zstd)")
        elif name == "collect":
            p.add_argument("policy", metavar="POLICY",
                           help="expert, random, always-left/-stay/-right (lane switching; always-0.. elsewhere), or "
                                "a checkpoint.safetensors whose greedy policy drives")
            p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
        elif name == "learn":
            p.add_argument("--from", dest="sources", nargs="+", required=True, metavar="ARCHIVE",
                           help="run folders, archive indexes or .mcap files whose rollouts are the data; the first "
                                "one's run config is the base config (--config and flags override it)")
            p.add_argument("--quiet", action="store_true", help="no progress bars or table")
        elif name == "eval":
            p.add_argument("checkpoint", help="a checkpoint.safetensors written by the learner; its header holds "
                                              "the run's config, which --config and flags override")
            p.add_argument("--json", action="store_true", help="print the results as JSON")
            p.add_argument("--video", metavar="OUT.gif", help="also render one episode into an animated GIF "
                                                              "(highway-env's offscreen renderer)")
            p.add_argument("--video-policy", default="trained",
                           choices=["trained", "expert", "always-stay", "always-left", "always-right", "random"],
                           help="which policy --video shows (default: trained)")
            p.add_argument("--video-seed", type=int, default=None,
                           help="reset seed of the video's episode (default: the first evaluation seed)")
            p.add_argument("--no-table", action="store_true", help="with --video: skip the evaluation table")
    return parser


class JoinFailed(RuntimeError):
    """No coordinator answered for the run, or it had no actor id left (exit code 1)."""


def join_coordinator(args: argparse.Namespace, host: HostConfig) -> None:
    """actor, learner, record: without --config, the run's config from its coordinator (``args.fetched``); an
    actor without --id also gets a free id from it. JoinFailed if that fails."""
    from lanebus.deploy.launch.coordinator import JoinRefused, NoCoordinator, join_run

    wants_id = args.role == "actor" and args.id is None
    if args.config and not wants_id:
        return
    overrides = overrides_from_args(args)
    bus, run = from_dict(BusConfig, overrides.get("bus", {})), overrides.get("run", RunConfig().run)
    keys.validate_run_name(run)  # named here, not as a coordinator that cannot be found
    if not args.config:
        refuse_read_only_session(args.role, bus)  # before an id is handed out to a process that cannot use it
    try:
        data, ident = join_run(bus, run, host.wait_s, actor=wants_id, who=f"lanebus {args.role}")
    except (NoCoordinator, JoinRefused) as exc:
        raise JoinFailed(str(exc)) from None
    if not args.config:
        data.pop("bus", None)  # how this host reaches the router is its own: its flags and defaults
        args.fetched = data
    if ident is not None:
        args.id = ident
    print(f"lanebus {args.role}: joined run {run} at {bus.connect}"
          + (f" as actor {args.id}" if args.role == "actor" else "")
          + ("" if args.config else " (config from its coordinator)"), file=sys.stderr, flush=True)


def refuse_read_only_session(role: str, bus: BusConfig) -> None:
    """A role started by hand against `train`'s own router would present the run's read-only monitor user (all
    this host has): the router would drop everything it published, silently. JoinFailed saying so instead."""
    from lanebus.common.bus.credentials import RunCredentials

    if not bus.auth or bus.config_file:
        return
    monitor = RunCredentials.find_monitor(bus.connect)
    if monitor is not None and RunCredentials.find(bus.connect) == monitor[0]:
        raise JoinFailed(f"the router at {bus.connect} is the one `lanebus train` embeds for run {monitor[1]}: it "
                         "admits the roles train starts and, from here, read-only tools only; for roles such as "
                         f"`lanebus {role}` started by hand run `lanebus router` and `lanebus train --bus.connect` "
                         "(README: \"A router of its own\")")


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """Defaults < the --config file (for eval: else the checkpoint's own config; for a role that joined a run:
    the coordinator's) < flags."""
    data: dict = {}
    if not args.config and getattr(args, "fetched", None) is not None:
        data = args.fetched
    elif not args.config and getattr(args, "resume", None) and isinstance(args.resume, str):
        config = Path(args.resume) / "config.json"
        if not config.is_file():
            raise FileNotFoundError(f"--resume {args.resume}: no config.json there; is it a lanebus run folder?")
        data = json.loads(config.read_text())
    elif not args.config and getattr(args, "sources", None):
        from lanebus.deploy.archive.learn_offline import archived_config

        data = archived_config(args.sources[0])
        data["algo"] = "dqn"
        data["run"] = f"{data.get('run', 'local')}-offline"
    elif not args.config and getattr(args, "checkpoint", None):
        from lanebus.common.bus.weights import load_checkpoint

        data = load_checkpoint(args.checkpoint)[1].get("config", {})
    elif args.config:
        path = Path(args.config)
        data = json.loads(path.read_text()) if path.suffix == ".json" else load_toml(path)
    overrides = overrides_from_args(args)
    if getattr(args, "role", None) == "collect":
        trained = args.policy.endswith(".safetensors")
        if trained and not Path(args.policy).is_file():
            raise FileNotFoundError(f"collect: checkpoint {args.policy!r} does not exist")
        overrides = merge(overrides, {"collect": {"policy": "trained" if trained else args.policy,
                                                  "checkpoint": args.policy if trained else ""}})
    return from_dict(RunConfig, merge(data, overrides))


def _replay_config(args: argparse.Namespace):
    from lanebus.deploy.archive.replay import replay_config

    return replay_config(args)


def _sigterm_as_interrupt() -> None:
    """SIGTERM ends a role the way Ctrl-C does (it finishes its files); SIGUSR1 writes every
    thread's stack to its log, for a role that seems stuck (`kill -USR1 <pid>`); a crash in native
    code (SIGSEGV, SIGABRT, SIGBUS, SIGFPE, SIGILL) writes them there too before the process dies."""
    def handler(signum, frame):
        # once: a killed launcher's threads each send the parent-death SIGTERM as they die (the kernel hands
        # the child to the next thread, then signals again), and a second KeyboardInterrupt would cut the
        # clean shutdown the first one started (measured: four in one recorder, the last inside its fsync)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, handler)
    faulthandler.enable(all_threads=True)
    faulthandler.register(signal.SIGUSR1, all_threads=True)


def _ctrl_c_interrupts() -> None:
    """SIGINT raises KeyboardInterrupt even where it came ignored: a shell without job control starts a
    background job (``lanebus train ... &`` in a script, a CI step) with SIGINT ignored, and Python then
    installs no handler of its own, so ``kill -INT`` did nothing (a run given SIGINT that way trained on)."""
    try:
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread (main() called from a thread): leave the process's handlers alone
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _ctrl_c_interrupts()
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        if args.role == "monitor":  # parses its own options (exit code 2 for a bad one) and handles Ctrl-C
            from lanebus.deploy.observe.monitor_view import monitor_main

            return monitor_main(args)
        if args.role == "inspect":
            from lanebus.deploy.observe.inspect_archive import inspect_archive

            print(inspect_archive(args.archive, as_json=args.json))
            return 0
        if args.role == "plot":
            from lanebus.deploy.observe.plot import describe, plot_archives

            for source in args.archives:
                if not Path(source).exists():
                    raise FileNotFoundError(f"archive {str(source)!r} does not exist")
            fig = plot_archives(args.archives, args.out, metrics=args.metric, x=args.x, title=args.title,
                                references=not args.no_references, progress=not args.quiet)
            print(describe(fig, args.out))
            return 0
        if args.role == "foxglove":
            from lanebus.deploy.observe.foxglove_bridge import foxglove_config, run_bridge

            cfg = foxglove_config(args)
            _sigterm_as_interrupt()
            try:
                run_bridge(cfg)
            except (RuntimeError, OSError) as exc:
                print(f"lanebus foxglove: error: {exc}", file=sys.stderr)
                return 1
            return 0
        if args.role == "recover":
            from lanebus.common.archive.mcap_file import recover

            broken = Path(args.broken)
            if not broken.is_file():
                raise FileNotFoundError(f"archive {str(broken)!r} does not exist")
            fixed = Path(args.fixed) if args.fixed else broken.with_name(broken.stem + ".recovered.mcap")
            kept, size = recover(broken, fixed)
            print(f"recovered {kept} messages from {broken} ({size / 1e6:.2f} MB) into {fixed}")
            return 0
        host = host_config(args) if args.role in HOST_OPTIONS else HostConfig()
        if host.cores and args.role in JOINING_ROLES:
            from lanebus.deploy.launch.placement import pin

            pin(host.core_list)  # first: every thread started from here on (Zenoh's, torch's) inherits it
        if args.role in JOINING_ROLES:
            join_coordinator(args, host)
        cfg = resolve_config(args) if args.role != "replay" else _replay_config(args)
        if args.role in JOINING_ROLES:
            refuse_read_only_session(args.role, cfg.bus)
        if args.role in ("train", "collect", "eval", "learn"):  # named here, before a process or folder is made
            from lanebus.common.envs.factory import check_env_id

            check_env_id(cfg.env.id)
            keys.validate_run_name(cfg.run)
        if args.role in ("train", "collect"):
            from lanebus.common.config import check_actor_count

            check_actor_count(cfg)
        if args.role == "collect":
            from lanebus.actors.evaluation.evaluate import policy_by_name
            from lanebus.common.envs.factory import make_env

            if cfg.collect.policy != "trained":  # a bad name is named before anything starts
                env = make_env(cfg.env)
                try:
                    policy_by_name(cfg.collect.policy, env, cfg)
                finally:
                    env.close()
        if args.role == "eval" and args.video and not args.video.lower().endswith(".gif"):
            raise ValueError(f"--video {args.video!r}: the file name must end in .gif")
        if args.role == "eval":  # another env's or shape's network is named before any episode is played
            from lanebus.actors.evaluation.evaluate import check_checkpoint_fits
            from lanebus.common.envs.factory import make_env

            env = make_env(cfg.env)
            try:
                check_checkpoint_fits(cfg, args.checkpoint, env)
            finally:
                env.close()
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        parser.exit(2, f"lanebus: error: {exc}\n")
    except JoinFailed as exc:
        print(f"lanebus {args.role}: error: {exc}", file=sys.stderr)
        return 1
    _sigterm_as_interrupt()
    try:
        if args.role == "train":
            from lanebus.deploy.launch.launcher import train

            train(cfg, quiet=args.quiet, resume=args.resume, host=host)
        elif args.role == "collect":
            from lanebus.deploy.launch.launcher import train

            train(cfg, quiet=args.quiet, host=host)
        elif args.role == "actor" and cfg.collect.policy:  # `lanebus collect`: a fixed policy drives
            from lanebus.actors.collect import CollectActor

            CollectActor(cfg, args.id).run()
        elif args.role == "actor":
            from lanebus.actors.rollout.role import run_actor

            run_actor(cfg, args.id)
        elif args.role == "router":
            from lanebus.deploy.launch.router import run_router

            run_router(cfg.bus)
        elif args.role == "learner":
            from lanebus.learner.role import run_learner

            run_learner(cfg, args.run_dir, resume=args.resume)
        elif args.role == "replay":
            from lanebus.deploy.archive.replay import replay

            print(replay(args.archives, cfg, progress=not args.quiet).format())
        elif args.role == "record":
            from lanebus.deploy.archive.recorder import run_recorder

            run_recorder(cfg, args.archive, compression=args.compression)
        elif args.role == "learn":
            from lanebus.deploy.archive.learn_offline import run_learn

            run_learn(cfg, args.sources, quiet=args.quiet)
        elif args.role == "eval":
            from lanebus.actors.evaluation.evaluate import evaluate_run, format_eval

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
                print(json.dumps(results, indent=2) if args.json else format_eval(results))
    except KeyboardInterrupt:
        if args.role == "train":
            print("lanebus train: interrupted; every role was stopped and the archive finished", file=sys.stderr)
        return 130
    except Exception as exc:
        from lanebus.common.archive.mcap_file import ArchiveError
        from lanebus.common.bus.session import BusError
        from lanebus.common.archive.run_folder import RunFolderError
        from lanebus.deploy.launch.launcher import RunFailed

        if isinstance(exc, (ArchiveError, BusError, RunFailed, RunFolderError, TimeoutError)):
            print(f"lanebus {args.role}: error: {exc}", file=sys.stderr)
            return 1
        raise
    return 0


def console_main() -> None:
    """``lanebus ...`` and ``python -m lanebus.deploy.cli ...`` (how the launcher starts roles): the process ends
    when the command returns, even if a thread Zenoh started for a callback is still waiting (a close cut
    short by SIGTERM leaves some behind, and the interpreter would wait for them forever) or a session's
    close was given up on (the launcher's, deploy/launch/launcher.py ``_close_bounded``)."""
    try:
        code = main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    console_main()
