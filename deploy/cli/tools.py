"""The verbs that run whole in one step, without a run's config: monitor, inspect, plot, foxglove, recover,
export, tensorboard.

Each takes the parsed arguments and returns the exit code; a FileNotFoundError, ValueError or ConfigError it
raises is an error of use (exit code 2, ``commands.main``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lanebus.deploy.cli.signals import sigterm_as_interrupt

__all__ = ["run_monitor", "run_inspect", "run_plot", "run_foxglove", "run_recover", "run_export",
           "run_tensorboard"]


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


def run_export(args: argparse.Namespace) -> int:
    """Exit code 2 with one line if onnx or onnxruntime is missing; 1 if the graph does not act as lanebus does."""
    from lanebus.deploy.export.onnx_policy import ExportMismatch, OnnxMissing, export_onnx

    try:
        print(export_onnx(args.checkpoint, args.onnx, opset=args.opset).describe())
    except OnnxMissing as exc:
        print(f"lanebus export: error: {exc}", file=sys.stderr)
        return 2
    except ExportMismatch as exc:
        print(f"lanebus export: error: nothing written: {exc}", file=sys.stderr)
        return 1
    return 0


def run_tensorboard(args: argparse.Namespace) -> int:
    """Exit code 2 with one line if the tensorboard package is missing; Ctrl-C (or SIGTERM) ends a live export
    with its events written (exit code 0), an export of archives with 130."""
    from lanebus.deploy.observe.tensorboard_events import TensorboardMissing
    from lanebus.deploy.observe.tensorboard_export import tensorboard_main

    if not args.sources:  # live: SIGTERM ends it as Ctrl-C does, its events written
        sigterm_as_interrupt()
    try:
        return tensorboard_main(args)
    except TensorboardMissing as exc:
        print(f"lanebus tensorboard: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lanebus tensorboard: interrupted", file=sys.stderr)
        return 130
