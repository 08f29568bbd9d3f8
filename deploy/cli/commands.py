"""The ``lanebus`` command line: the table of verbs, the parser built from it, and ``main``, which runs the verb.

    lanebus train --env CartPole-v1 --steps 20000
    lanebus inspect runs/local-20261213-120000/archive.mcap

Each verb is one ``Verb`` in ``VERBS``: its name, its one-line help, the function that adds its arguments
(deploy/cli/arguments.py) and the function that runs it (deploy/cli/tools.py, deploy/cli/roles.py).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from dataclasses import dataclass
from typing import Any, Callable

# the modules by their full names: `from lanebus.deploy.cli import ...` would go through the package, which
# imports this module (tests/test_layers.py counts that a cycle)
import lanebus.deploy.cli.arguments as arguments
import lanebus.deploy.cli.roles as roles
import lanebus.deploy.cli.tools as tools
from lanebus.common.config.options import ConfigError
from lanebus.deploy.cli.config import HOST_OPTIONS, host_config, resolve_config
from lanebus.deploy.cli.joining import JOINING_ROLES, JoinFailed, join_coordinator, refuse_read_only_session
from lanebus.deploy.cli.signals import ctrl_c_interrupts, sigterm_as_interrupt

__all__ = ["main", "console_main", "build_parser", "resolve_config", "host_config", "Verb", "VERBS", "ROLES",
           "JOINING_ROLES", "HOST_OPTIONS", "JoinFailed", "join_coordinator", "refuse_read_only_session"]


@dataclass(frozen=True)
class Verb:
    """One verb of ``lanebus``. A tool (``prepare`` None) runs whole in ``run(args) -> exit code``, where a
    ConfigError, FileNotFoundError or ValueError is an error of use (exit code 2). Any other verb first
    ``prepare(args) -> (config, host)``, every check done there (errors of use, exit code 2; JoinFailed, 1),
    then, with SIGTERM taken as Ctrl-C, ``run(args, config, host)``; ``interrupted`` is printed if Ctrl-C
    ends it."""

    name: str
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[..., Any]
    prepare: Callable[[argparse.Namespace], tuple] | None = None
    interrupted: str = ""


VERBS: tuple[Verb, ...] = (
    Verb("train", "a run and its coordinator: router (or --bus.connect), recorder, learner and actors as processes "
                  "(--roles: only some here, the others started by hand on any host), then evaluation",
         arguments.train_arguments, roles.run_train, roles.prepare_train,
         interrupted="lanebus train: interrupted; every role was stopped and the archive finished"),
    Verb("actor", "one actor process: drives an env and publishes rollouts (started by train, or by hand on any "
                  "host: --bus.connect ROUTER --run NAME)",
         arguments.actor_arguments, roles.run_actor, roles.prepare_joining),
    Verb("learner", "the learner process: trains on rollouts and broadcasts weights (started by train)",
         arguments.learner_arguments, roles.run_learner, roles.prepare_joining),
    Verb("record", "the recorder process: archives every message of a run to MCAP (started by train, or by hand: "
                   "--bus.connect ROUTER --run NAME --archive PATH)",
         arguments.record_arguments, roles.run_record, roles.prepare_joining),
    Verb("router", "a Zenoh router on its own (--bus.listen, --bus.config-file), up across runs: `train --bus.connect` "
                   "and roles started by hand on any host use it",
         arguments.router_arguments, roles.run_router, roles.prepare_router),
    Verb("inspect", "print an MCAP archive's channels (counts, rates, sizes, sequence gaps), policy versions, run "
                    "config, time span, schemas, metadata and whether it was finished",
         arguments.inspect_arguments, tools.run_inspect),
    Verb("replay", "publish archived messages back onto the bus (their original bytes, in log-time order) at the "
                   "recorded pace or faster, under their run name or a new one",
         arguments.replay_arguments, roles.run_replay, roles.prepare_replay),
    Verb("monitor", "a live terminal dashboard of a run (roles alive, actors, learner, recorder, rejected messages, "
                    "return against env steps), built only from its bus messages; it publishes nothing",
         arguments.monitor_arguments, tools.run_monitor),
    Verb("recover", "rewrite every complete message of an unfinished archive (a killed recorder's) into a finished one",
         arguments.recover_arguments, tools.run_recover),
    Verb("eval", "evaluate a checkpoint on fixed seeds beside random, the constant policies and the expert",
         arguments.eval_arguments, roles.run_eval, roles.prepare_eval),
    Verb("export", "write a checkpoint's greedy policy as an ONNX graph (raw observation in; action and Q-values or "
                   "logits out; lane switching's action mask an input) for a stack that runs it without lanebus",
         arguments.export_arguments, tools.run_export),
    Verb("collect", "actors drive a fixed policy (the expert, random, a constant one or a checkpoint) only to record "
                    "data: router, recorder, a counting learner and actors, no learning",
         arguments.collect_arguments, roles.run_collect, roles.prepare_collect),
    Verb("learn", "offline DQN or CQL from archived rollouts (--from ARCHIVE...), no actor running; then the evaluation",
         arguments.learn_arguments, roles.run_learn, roles.prepare_learn),
    Verb("plot", "learning curves of one or more archived runs into a PNG: return and crash rate against env steps and "
                 "wall time, loss, env steps/s, policy lag, or any metric by name (--metric)",
         arguments.plot_arguments, tools.run_plot),
    Verb("foxglove", "a Foxglove WebSocket server with a live run's channels and their protobuf schemas (subscribes "
                     "only, with the run's read-only monitor user)",
         arguments.foxglove_arguments, tools.run_foxglove),
    Verb("tensorboard", "TensorBoard event files of archived runs (or of a live run, subscribing only): their metrics "
                        "at the learner's env steps, charts/SPS, the evaluation and config as text",
         arguments.tensorboard_arguments, tools.run_tensorboard),
)
BY_NAME = {verb.name: verb for verb in VERBS}
ROLES = {verb.name: verb.help for verb in VERBS}  # verb -> its one-line help


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lanebus", description="Distributed actor-learner deep RL over Zenoh, archived to MCAP.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="roles:\n" + "\n".join(f"  {k:<9} {v}" for k, v in ROLES.items()))
    parser.add_argument("--log-level", default="warning", choices=["debug", "info", "warning", "error"],
                        help="logging level of this process (default: warning)")
    sub = parser.add_subparsers(dest="role", metavar="ROLE", required=True)
    for verb in VERBS:
        verb.arguments(sub.add_parser(verb.name, help=verb.help, description=verb.help))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    ctrl_c_interrupts()
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    verb = BY_NAME[args.role]
    try:
        if verb.prepare is None:
            return verb.run(args)
        cfg, host = verb.prepare(args)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        parser.exit(2, f"lanebus: error: {exc}\n")
    except JoinFailed as exc:
        print(f"lanebus {args.role}: error: {exc}", file=sys.stderr)
        return 1
    sigterm_as_interrupt()
    return _run(verb, args, cfg, host)


def _run(verb: Verb, args: argparse.Namespace, cfg, host) -> int:
    """The verb's work: exit code 0; 130 for Ctrl-C or SIGTERM; 1 for a run, bus or archive that failed."""
    try:
        verb.run(args, cfg, host)
    except KeyboardInterrupt:
        if verb.interrupted:
            print(verb.interrupted, file=sys.stderr)
        return 130
    except Exception as exc:
        from lanebus.common.archive.mcap_file import ArchiveError
        from lanebus.common.archive.run_folder import RunFolderError
        from lanebus.common.bus.session import BusError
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
    except BrokenPipeError:  # `lanebus inspect RUN | head`: the reader has what it wanted
        code = _reader_left()
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    logging.shutdown()
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        code = _reader_left()
    sys.stderr.flush()
    os._exit(code)


def _reader_left() -> int:
    """stdout's reader closed the pipe: nothing more is written there, and the exit code is a shell's for SIGPIPE."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 128 + 13


if __name__ == "__main__":
    console_main()
