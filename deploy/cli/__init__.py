"""The `lanebus` command line.

    commands   main(): parse, then dispatch through the table of verbs; console_main(), the entry point
"""

from lanebus.deploy.cli.commands import build_parser, console_main, main, resolve_config

__all__ = ["main", "console_main", "build_parser", "resolve_config"]
