"""``lanebus learn --from ARCHIVE...``: offline DQN / CQL from archived rollouts, then the usual evaluation.

    summary = run_learn(cfg, ["runs/dqn-20261214-120000"])
"""

from __future__ import annotations

import json
from pathlib import Path

from lanebus.actors.evaluation.evaluate import evaluate_run
from lanebus.actors.evaluation.table import format_eval
from lanebus.common.archive.mcap_file import check_magic, read_metadata
from lanebus.common.archive.pieces import archive_pieces
from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.config import RunConfig
from lanebus.learner.dqn.offline import learn_offline

__all__ = ["archived_config", "check_sources", "run_learn"]


def archived_config(source: str | Path) -> dict:
    """The run config the recorder stored in the first piece of ``source`` ({} if it holds none)."""
    first = _pieces(source)[0].path
    check_magic(first)  # its metadata is read before run_learn checks every source
    text = read_metadata(first).get("config", {}).get("json")
    return json.loads(text) if text else {}


def _pieces(source: str | Path) -> list:
    """The archive pieces of ``source`` that are there; FileNotFoundError if none is."""
    pieces = [p for p in archive_pieces(source) if p.state != "missing"]
    if not pieces:
        raise FileNotFoundError(f"--from {source}: no archive there (a run folder, an archive index or an .mcap file)")
    return pieces


def check_sources(sources: list[str]) -> None:
    """FileNotFoundError or ArchiveError naming the first source that holds no archive, or a piece that is not
    MCAP, before a run folder is made for nothing."""
    for source in sources:
        for piece in _pieces(source):
            check_magic(piece.path)


def run_learn(cfg: RunConfig, sources: list[str], quiet: bool = False) -> dict:
    check_sources(sources)
    folder = RunFolder.create(cfg.out, cfg.run)
    summary = {"run_dir": str(folder.root), "learner": learn_offline(cfg, sources, folder.root, progress=not quiet)}
    results = evaluate_run(cfg, folder.checkpoint, progress=not quiet)
    summary.update(eval=[r.as_dict() for r in results], eval_seed=cfg.eval.seed, checkpoint=str(folder.checkpoint),
                   archive=str(folder.archive))
    folder.summary.write_text(json.dumps(summary, indent=2))
    if not quiet:
        ln = summary["learner"]
        print(format_eval(summary["eval"], cfg.eval.seed))
        print(f"offline {ln['offline/method']}: {ln['offline/updates']} updates on {ln['offline/transitions']} "
              f"archived transitions ({ln['offline/episodes']} episodes, behaviour return "
              f"{ln['offline/data_mean_return']:.2f}) in {ln['offline/seconds']:.0f} s; checkpoint: {folder.checkpoint}")
    return summary
