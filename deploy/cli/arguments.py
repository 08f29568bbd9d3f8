"""Each verb's arguments: one function per verb, given the verb's subparser (``commands.VERBS`` names it).

The verbs that run with a run's config (train, the roles, eval, collect, learn, router) take --config and every
RunConfig flag first (``config_arguments``), then their own; the others take only their own.
"""

from __future__ import annotations

import argparse

from lanebus.actors.evaluation.rules import RULES
from lanebus.common.config import HostConfig, RunConfig
from lanebus.common.config.options import add_arguments
from lanebus.deploy.cli.config import HOST_OPTIONS
from lanebus.deploy.cli.joining import JOINING_ROLES

__all__ = ["config_arguments", "train_arguments", "actor_arguments", "learner_arguments", "record_arguments",
           "router_arguments", "inspect_arguments", "replay_arguments", "monitor_arguments", "recover_arguments",
           "eval_arguments", "export_arguments", "collect_arguments", "learn_arguments", "plot_arguments", "foxglove_arguments",
           "tensorboard_arguments"]


def config_arguments(p: argparse.ArgumentParser, role: str) -> None:
    """--config, every RunConfig flag, and the HostConfig flags of ``role`` (--cores, --roles, --wait-s)."""
    config_help = "a TOML (or JSON) file of config values; flags override it"
    if role in JOINING_ROLES:
        config_help += (" (without it: the config of run --run, fetched from its coordinator, `lanebus train`, "
                        "through --bus.connect; its bus options are this command's own)")
    p.add_argument("--config", metavar="FILE", help=config_help)
    add_arguments(p, RunConfig)
    if role in HOST_OPTIONS:
        add_arguments(p, HostConfig, prefix="host:", only=HOST_OPTIONS[role])


def train_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "train")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary table")
    p.add_argument("--resume", metavar="RUN_DIR",
                   help="continue a run that was stopped or killed: its config.json (flags override it, "
                        "e.g. a larger --steps), its learner from resume.safetensors, its archive into "
                        "the next piece, new actors")


def actor_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "actor")
    p.add_argument("--id", type=int, default=None,
                   help="this actor's id, 0..actor-ids-1 (default: a free one, handed out by the run's "
                        "coordinator, so identical commands on many hosts each get their own)")


def learner_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "learner")
    p.add_argument("--run-dir", required=True, help="folder for the checkpoint and the summary")
    p.add_argument("--resume", action="store_true",
                   help="start from the run folder's resume.safetensors and catch up from its archive "
                        "(how the launcher restarts a crashed learner)")


def record_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "record")
    p.add_argument("--archive", required=True,
                   help="path of the archive's first piece (.mcap); later pieces (NAME_0001.mcap, ...) and "
                        "NAME-index.json go beside it, and a recorder started again on the same path "
                        "(its predecessor crashed) adds the next piece and never overwrites one")
    p.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"],
                   help="MCAP chunk compression (default: zstd)")


def router_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "router")


def inspect_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("archive", help="path of an .mcap file written by the recorder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def replay_arguments(p: argparse.ArgumentParser) -> None:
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


def monitor_arguments(p: argparse.ArgumentParser) -> None:
    from lanebus.deploy.observe.monitor_view import add_monitor_arguments

    add_monitor_arguments(p)


def recover_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("broken", help="the unfinished .mcap file")
    p.add_argument("fixed", nargs="?", help="where to write the finished copy (default: BROKEN with "
                                            ".recovered.mcap in place of .mcap)")


def eval_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "eval")
    p.add_argument("checkpoint", help="a checkpoint.safetensors written by the learner; its header holds "
                                      "the run's config, which --config and flags override")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--video", metavar="OUT.gif", help="also render one episode into an animated GIF "
                                                      "(highway-env's offscreen renderer)")
    p.add_argument("--video-policy", default="trained",
                   choices=["trained", "expert", *RULES, "planner", "always-stay", "always-left", "always-right",
                            "random"],
                   help="which policy --video shows (default: trained; planner: the lookahead planner on copies of "
                        "the true simulator, slow)")
    p.add_argument("--video-seed", type=int, default=None,
                   help="reset seed of the video's episode (default: the first evaluation seed)")
    p.add_argument("--no-table", action="store_true", help="with --video: skip the evaluation table")


def export_arguments(p: argparse.ArgumentParser) -> None:
    from lanebus.deploy.export.interface import EPILOG, OPSET, OPSETS

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG
    p.add_argument("checkpoint", help="a checkpoint.safetensors written by the learner (train, learn); its header's "
                                      "run config says which network, algorithm and env")
    p.add_argument("--onnx", required=True, metavar="FILE",
                   help="the ONNX file to write (its folder is made; a file there is replaced, and only once the "
                        "graph has been checked)")
    p.add_argument("--opset", type=int, default=OPSET, choices=OPSETS, metavar="N",
                   help=f"ONNX opset of the graph, {OPSETS[0]}..{OPSETS[-1]} (default: {OPSET}, which ONNX Runtime "
                        f"1.12 and later runs); an older one for an older runtime")


def collect_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "collect")
    p.add_argument("policy", metavar="POLICY",
                   help="expert, random, always-left/-stay/-right (lane switching; always-0.. elsewhere), or "
                        "a checkpoint.safetensors whose greedy policy drives")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def learn_arguments(p: argparse.ArgumentParser) -> None:
    config_arguments(p, "learn")
    p.add_argument("--from", dest="sources", nargs="+", required=True, metavar="ARCHIVE",
                   help="run folders, archive indexes or .mcap files whose rollouts are the data; the first "
                        "one's run config is the base config (--config and flags override it)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or table")


def plot_arguments(p: argparse.ArgumentParser) -> None:
    from lanebus.deploy.observe.plot import X_AXES

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = ("Every run's curves go on the same axes, one colour per run, named by the run of its config\n"
                "metadata. Env steps are the learner's learner/env_steps (all actors); wall time counts from\n"
                "the run's first metrics message. Return panels get evaluation returns as lines when the run\n"
                "folder has a summary.json: the planner, the best rule, the expert, the best constant policy.\n"
                "--band draws runs that differ only in their seed as one line, their mean, in a shaded band.\n\n"
                "  lanebus plot runs/dqn-* runs/ppo-* -o curves.png\n"
                "  lanebus plot --band runs/seeds-*/ -o learning.png\n"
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
    p.add_argument("--band", action="store_true",
                   help="group runs whose configs are the same but for seed (and run, out, bus, record) and "
                        "draw each group as one line, the mean over its runs, with a shaded band: the 95%% "
                        "percentile-bootstrap interval of that mean over runs, on a grid over the x range "
                        "every run of the group covers; a run alone in its group draws as without --band")
    p.add_argument("--no-references", action="store_true",
                   help="no evaluation reference lines (planner, best rule, expert, best constant policy) on "
                        "return panels")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def foxglove_arguments(p: argparse.ArgumentParser) -> None:
    from lanebus.deploy.observe.foxglove_bridge import FoxgloveConfig

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = ("In Foxglove: Open connection > Foxglove WebSocket > ws://127.0.0.1:8765. Channels are the run's\n"
                "keys, as in its archive; a Plot panel series for the learner's mean return is\n"
                "  lanebus/<run>/metrics/learner/0.values[:]{key==\"charts/mean_return\"}.value\n"
                "(quote the topic, \"lanebus/<run>/metrics/learner/0\".values..., if the run name has a '.').\n"
                "Needs the foxglove-sdk package: pip install -e '.[foxglove]'.")
    add_arguments(p, FoxgloveConfig)


def tensorboard_arguments(p: argparse.ArgumentParser) -> None:
    from lanebus.deploy.observe.tensorboard_export import add_tensorboard_arguments

    add_tensorboard_arguments(p)
