"""The verbs that run whole in one step, without a run's config: monitor, inspect, plot, foxglove, recover.

Each takes the parsed arguments and returns the exit code; a FileNotFoundError, ValueError or ConfigError it
raises is an error of use (exit code 2, ``commands.main``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lanebus.deploy.cli.signals import sigterm_as_interrupt

__all__ = ["run_monitor", "run_inspect", "run_plot", "run_foxglove", "run_recover"]


def run_monitor(args: argparse.Namespace) -> int:
    """Parses its own options (exit code 2 for a bad one) and handles Ctrl-C."""
    from lanebus.deploy.observe.monitor_view import monitor_main

    return monitor_main(args)


def run_inspect(args: argparse.Namespace) -> int:
    from lanebus.deploy.observe.inspect_archive import inspect_archive

    print(inspect_archive(args.archive, as_json=args.json))
    return 0


def run_plot(args: argparse.Namespace) -> int:
    from lanebus.deploy.observe.plot import describe, plot_archives

    for source in args.archives:
        if not Path(source).exists():
            raise FileNotFoundError(f"archive {str(source)!r} does not exist")
    fig = plot_archives(args.archives, args.out, metrics=args.metric, x=args.x, title=args.title,
                        references=not args.no_references, progress=not args.quiet, band=args.band)
    print(describe(fig, args.out))
    return 0


def run_foxglove(args: argparse.Namespace) -> int:
    from lanebus.deploy.observe.foxglove_bridge import foxglove_config, run_bridge

    cfg = foxglove_config(args)
    sigterm_as_interrupt()
    try:
        run_bridge(cfg)
    except (RuntimeError, OSError) as exc:
        print(f"lanebus foxglove: error: {exc}", file=sys.stderr)
        return 1
    return 0


def run_recover(args: argparse.Namespace) -> int:
    from lanebus.common.archive.mcap_file import recover

    broken = Path(args.broken)
    if not broken.is_file():
        raise FileNotFoundError(f"archive {str(broken)!r} does not exist")
    fixed = Path(args.fixed) if args.fixed else broken.with_name(broken.stem + ".recovered.mcap")
    kept, size = recover(broken, fixed)
    print(f"recovered {kept} messages from {broken} ({size / 1e6:.2f} MB) into {fixed}")
    return 0
