"""lanebus from Python: ``train`` a run and get its result, ``evaluate`` a checkpoint, and the config classes.

This package is ``lanebus`` itself (pyproject.toml maps it), the layer above the command line: ``lanebus train``
and ``lanebus.train`` run the same launcher, with the same checks and the same run folder.

    import lanebus

    result = lanebus.train("deploy/configs/cartpole_dqn.toml", steps=20000, seed=1)
    result.mean_return, result.run_dir          # the trained greedy policy's, and where everything went
    result.eval["always-1"].mean_return         # any reference of the same evaluation

    # five training seeds of one recipe
    runs = [lanebus.train(env={"id": "CartPole-v1"}, steps=20000, seed=s, run=f"sweep-{s}") for s in range(5)]
    print([round(r.mean_return, 1) for r in runs])

    results = lanebus.evaluate(result.checkpoint, episodes=20)   # {policy: EvalResult}, the references too

A config is a :class:`RunConfig`, a dict of its fields (nested sections as dicts, as in a run's config.json),
or the path of a TOML or JSON config file; keyword options override it the same way (``dqn={"lr": 3e-4}``).
A bad option raises :class:`ConfigError` naming it and its valid range or choices.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from lanebus.actors.evaluation.evaluate import EvalResult
from lanebus.common.config import (
    ConfigError,
    DQNConfig,
    EnvConfig,
    EvalConfig,
    HostConfig,
    PPOConfig,
    ReinforceConfig,
    RunConfig,
    SearchConfig,
)
from lanebus.common.config.options import from_dict, load_toml, merge, to_dict

__all__ = ["train", "evaluate", "TrainResult", "config", "RunConfig", "EnvConfig", "DQNConfig", "PPOConfig",
           "ReinforceConfig", "SearchConfig", "EvalConfig", "HostConfig", "ConfigError", "EvalResult"]


def config(base: RunConfig | dict | str | Path | None = None, **options) -> RunConfig:
    """The :class:`RunConfig` of ``base`` (a RunConfig, a dict of its fields, or a TOML/JSON file) with
    ``options`` over it (a section's options as a dict: ``dqn={"lr": 3e-4}``); ConfigError for a bad one.

    >>> config(env={"id": "CartPole-v1"}, steps=500).env.id
    'CartPole-v1'
    """
    if base is None:
        data: dict = {}
    elif isinstance(base, RunConfig):
        data = to_dict(base)
    elif isinstance(base, dict):
        data = base
    else:
        path = Path(base)
        if path.suffix == ".json":
            if not path.is_file():
                raise ConfigError(f"config file {str(path)!r} does not exist")
            data = json.loads(path.read_text())
        else:
            data = load_toml(path)
    return from_dict(RunConfig, merge(data, options))


@dataclass(frozen=True)
class TrainResult:
    """What a finished run left: its summary (summary.json's content), its evaluation by policy, its paths."""

    summary: dict
    eval: dict[str, EvalResult]
    run_dir: Path
    checkpoint: Path | None
    archive: Path | None

    @property
    def trained(self) -> EvalResult | None:
        """The trained greedy policy's evaluation (None for a run that only collected data)."""
        return next((r for name, r in self.eval.items() if name.endswith("(greedy)")), None)

    @property
    def mean_return(self) -> float:
        """The trained greedy policy's mean return on the evaluation seeds (nan without one)."""
        return self.trained.mean_return if self.trained is not None else float("nan")


def train(base: RunConfig | dict | str | Path | None = None, *, quiet: bool = True, resume: str | Path | None = None,
          host: HostConfig | None = None, **options) -> TrainResult:
    """Train a run to its budget, then evaluate it: what `lanebus train` does, returned instead of printed.

    ``base`` and ``options``: the run's config (see :func:`config`); ``quiet``: no progress bars or summary
    table (False: as the command prints them); ``resume``: a run folder to continue (its config.json is the
    base, ``options`` override it); ``host``: the roles started here and their cores. Raises ConfigError for
    a bad option and lanebus.deploy.launch.launcher.RunFailed if the run fails.
    """
    from lanebus.common.bus import keys
    from lanebus.common.config import check_actor_count
    from lanebus.common.envs.factory import check_env_id
    from lanebus.deploy.launch.launcher import train as launch

    if resume is not None and base is None:
        saved = Path(resume) / "config.json"
        if not saved.is_file():
            raise FileNotFoundError(f"resume={str(resume)!r}: no config.json there; is it a lanebus run folder?")
        base = saved
    cfg = config(base, **options)
    check_env_id(cfg.env.id)
    keys.validate_run_name(cfg.run)
    check_actor_count(cfg)
    summary = launch(cfg, quiet=quiet, resume=resume, host=host)
    return TrainResult(summary=summary, eval={r["policy"]: EvalResult(**r) for r in summary.get("eval", [])},
                       run_dir=Path(summary["run_dir"]),
                       checkpoint=Path(summary["checkpoint"]) if summary.get("checkpoint") else None,
                       archive=Path(summary["archive"]) if summary.get("archive") else None)


def evaluate(checkpoint: str | Path, *, episodes: int | None = None, seed: int | None = None,
             progress: bool = False, **options) -> dict[str, EvalResult]:
    """The checkpoint's greedy policy and every reference on fixed seeds: what `lanebus eval` prints.

    The config is the checkpoint's own (its header), with ``options`` over it (``env={...}`` to see the policy
    in other traffic, ``eval={"planner": False}``); ``episodes`` and
    ``seed`` are ``eval.episodes`` and ``eval.seed`` (the test set's 100 seeds by default). ValueError, before
    any episode, for a checkpoint whose network is not the one the config builds.
    """
    from lanebus.actors.evaluation.evaluate import check_checkpoint_fits, evaluate_run
    from lanebus.common.bus.weights import load_checkpoint
    from lanebus.common.envs.factory import make_env

    header = load_checkpoint(checkpoint, arrays=True)[1].get("config", {})
    cfg = config(header, **options)
    wanted = {k: v for k, v in (("episodes", episodes), ("seed", seed)) if v is not None}
    if wanted:
        cfg = config(cfg, eval=wanted)
    env = make_env(cfg.env)
    try:
        check_checkpoint_fits(cfg, checkpoint, env)
    finally:
        env.close()
    return {r.policy: r for r in evaluate_run(cfg, checkpoint, progress=progress)}
