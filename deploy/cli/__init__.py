"""The `lanebus` command line.

    commands   main(): parse, then dispatch through the table of verbs (VERBS); console_main(), the entry point
    arguments  each verb's arguments, one function per verb
    tools      the verbs that run whole in one step: monitor, inspect, plot, foxglove, recover
    roles      the verbs that work from a run's config (train, collect, actor, learner, record, router, replay,
               learn, eval): each its checks before anything starts, and its run
    config     where a verb's config comes from (file, run folder, archive, checkpoint, coordinator; flags over it)
    joining    a role started by hand joining a run through its coordinator
    signals    SIGTERM and SIGINT as Ctrl-C; stacks on SIGUSR1 and native crashes
"""

from lanebus.deploy.cli.commands import build_parser, console_main, main, resolve_config

__all__ = ["main", "console_main", "build_parser", "resolve_config"]
