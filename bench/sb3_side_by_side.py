"""lanebus beside stable-baselines3 on the same task, budget and recipe, one after the other: DQN or PPO.

``--algo dqn`` (the default): SB3 runs highway-env's published DQN recipe (MLP 256-256, lr 5e-4,
gamma 0.8, buffer 15000, batch 32, one update per step, target update every 50 updates, learning
starts at 200) in one process with one torch thread, as its users run it; lanebus runs `lanebus
train --algo dqn` with the same hyperparameters (its defaults) on this machine's cores.

``--algo ppo``: SB3's PPO gets the lanebus run's own PPO recipe (the ``ppo.*`` values the flags in
``--lanebus-args`` resolve to: layer sizes, learning rate and its linear decay, gamma, GAE lambda,
clip, epochs, mini-batch size, value and entropy weights, gradient clipping, orthogonal init) on as
many envs in one process as lanebus has actors, each update on the same ``ppo.steps-per-update``
transitions.

Both train on the env the lanebus flags resolve to (its traffic, observation and lane-change guard),
and both greedy policies then play the same fixed evaluation seeds. Needs `pip install
stable-baselines3`.

    python bench/sb3_side_by_side.py                   # 20k env steps each: about 5 minutes on 2 cores
    python bench/sb3_side_by_side.py --seeds 0,1,2     # three training seeds of each, means across seeds
    python bench/sb3_side_by_side.py --seeds 0,1,2 --lanebus-args "--eval.select-every 0 --dqn.dueling true"
    python bench/sb3_side_by_side.py --steps 5000 --out /tmp/sb3
    python bench/sb3_side_by_side.py --algo ppo --steps 50000 --episodes 200 --seeds 0,1 \\
        --lanebus-args "--config deploy/configs/lane_switch_ppo_guarded.toml"
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from lanebus.common.archive.run_folder import RunFolder
from lanebus.common.config import auto_actor_count


class _SB3Greedy:
    def __init__(self, model):
        self.model = model

    def select_action(self, obs):
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action), 0.0


def lanebus_config(algo: str, extra: list[str]):
    """The RunConfig `lanebus train --algo ALGO EXTRA...` resolves to (its env is SB3's too)."""
    from lanebus.deploy.cli.commands import build_parser, resolve_config

    cfg = resolve_config(build_parser().parse_args(["train", "--algo", algo, *extra]))
    if algo == "ppo":
        if cfg.env.mask_no_ops:
            raise SystemExit("--lanebus-args: env.mask_no_ops has no counterpart in SB3's PPO (it has no action "
                             "masks); leave it off to compare")
        if cfg.ppo.orthogonal_init and cfg.ppo.policy_head_gain != 0.01:
            raise SystemExit(f"--lanebus-args: ppo.policy_head_gain {cfg.ppo.policy_head_gain}: SB3's orthogonal "
                             "init fixes the policy head's gain at 0.01; use that to compare")
    return cfg


def sb3_model(cfg, env, seed: int, n_envs: int):
    """SB3's model for ``cfg.algo``: highway-env's DQN recipe, or PPO with the lanebus run's own recipe."""
    if cfg.algo == "dqn":
        from stable_baselines3 import DQN

        return DQN("MlpPolicy", env, policy_kwargs={"net_arch": [256, 256]}, learning_rate=5e-4,
                   buffer_size=15000, learning_starts=200, batch_size=32, gamma=0.8, train_freq=1,
                   gradient_steps=1, target_update_interval=50, exploration_fraction=0.1,
                   exploration_final_eps=0.05, seed=seed, device="cpu", verbose=0)
    from stable_baselines3 import PPO

    p = cfg.ppo

    def learning_rate(progress_remaining: float) -> float:  # 1 at the start, 0 at the end of the budget
        return p.lr * (p.lr_end_fraction + (1.0 - p.lr_end_fraction) * progress_remaining)

    return PPO("MlpPolicy", env, policy_kwargs={"net_arch": {"pi": list(p.hidden), "vf": list(p.hidden)},
                                                "ortho_init": p.orthogonal_init},
               n_steps=max(1, p.steps_per_update // n_envs), batch_size=p.minibatch_size, n_epochs=p.epochs,
               learning_rate=learning_rate, gamma=p.gamma, gae_lambda=p.gae_lambda, clip_range=p.clip,
               ent_coef=p.entropy_coef, vf_coef=p.value_coef,
               max_grad_norm=p.max_grad_norm or math.inf,  # lanebus's 0 (no clipping): SB3 always clips
               seed=seed, device="cpu", verbose=0)


def run_sb3(cfg, steps: int, seed: int, episodes: int, n_envs: int) -> dict:
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from lanebus.actors.evaluation.evaluate import play_episode, summarize
    from lanebus.common.envs.factory import make_env

    torch.set_num_threads(1)
    if cfg.algo == "dqn":
        env = make_env(cfg.env, seed=seed)
    else:  # one env per lanebus actor, stepped in turn in this one process
        env = DummyVecEnv([lambda i=i: make_env(cfg.env, seed=seed + 1000 * (i + 1)) for i in range(n_envs)])
    model = sb3_model(cfg, env, seed, n_envs)
    start = time.monotonic()
    model.learn(total_timesteps=steps)
    train_s = time.monotonic() - start
    eval_env = make_env(cfg.env)
    result = summarize(f"sb3 {cfg.algo} (greedy)", [play_episode(eval_env, _SB3Greedy(model), cfg.eval.seed + k)
                                                    for k in range(episodes)])
    return {"eval": result.as_dict(), "train_seconds": train_s, "steps": steps}


def run_lanebus(algo: str, steps: int, seed: int, out: Path, episodes: int, actors: int, extra: list[str]) -> dict:
    name = f"lanebus-{algo}-s{seed}"
    cmd = [sys.executable, "-m", "lanebus.deploy.cli", "train", "--algo", algo, "--steps", str(steps), "--seed", str(seed),
           "--run", name, "--out", str(out), "--eval.episodes", str(episodes), "--quiet", *extra, "--actors",
           str(actors)]
    start = time.monotonic()
    res = subprocess.run(cmd, check=False, capture_output=True, text=True)
    wall = time.monotonic() - start
    if res.returncode != 0:
        raise SystemExit(f"lanebus train failed:\n{res.stderr[-3000:]}")
    summary = json.loads(max(out.glob(f"{name}-*/summary.json")).read_text())
    summary["command_seconds"] = wall
    summary["actors"] = json.loads(RunFolder(summary["run_dir"]).config.read_text())["actors"]
    return summary


def _greedy(lanebus_summary: dict, algo: str) -> dict:
    """lanebus's greedy-policy row of its run's evaluation."""
    return next(r for r in lanebus_summary["eval"] if r["policy"] == f"{algo} (greedy)")


def _mean_se(values: list[float]) -> tuple[float, float]:
    """Mean and standard error over training seeds (0 with one seed)."""
    v = np.asarray(values, dtype=float)
    return float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: give training seeds as integers, e.g. 0,1,2")
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: give one or more distinct seeds, e.g. 0,1,2")
    return seeds


def _parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=("dqn", "ppo"), default="dqn",
                        help="dqn: SB3 runs highway-env's DQN recipe, lanebus its defaults; ppo: SB3's PPO gets "
                             "the lanebus run's PPO recipe (default: dqn)")
    parser.add_argument("--steps", type=int, default=20000, help="env steps of each training run (default: 20000)")
    parser.add_argument("--seeds", type=_seeds, default=[0], metavar="S,S,...",
                        help="training seeds; each trains both, SB3 then lanebus, and the summary line compares "
                             "their means over the seeds with standard errors across seeds (default: 0)")
    parser.add_argument("--episodes", type=int, default=30,
                        help="evaluation episodes: seeds --eval.seed + k, 10000 + k unless --lanebus-args sets it "
                             "(default: 30)")
    parser.add_argument("--actors", type=int, default=0,
                        help="lanebus actors, and with --algo ppo SB3's envs (default 0: as --lanebus-args says, "
                             "else one per core)")
    parser.add_argument("--out", type=Path, default=Path("runs/sb3"), help="folder for lanebus's run folders")
    parser.add_argument("--lanebus-args", default="", metavar="FLAGS",
                        help="more `lanebus train` flags, one string (e.g. \"--eval.select-every 0\": keep the last "
                             "weights, as SB3 does, instead of scoring checkpoints while training); the env they "
                             "resolve to is SB3's too, and with --algo ppo so is their PPO recipe")
    args = parser.parse_args()
    return args


def _train_each_seed(args: argparse.Namespace, cfg, actors: int, extra: list[str]) -> list[tuple[int, dict, dict]]:
    """For every training seed, SB3 then lanebus trained and evaluated: (seed, sb3, lanebus) each."""
    runs = []
    for seed in args.seeds:
        sb3 = run_sb3(cfg, args.steps, seed, args.episodes, actors)
        print(f"seed {seed}: sb3 trained in {sb3['train_seconds']:.0f} s", flush=True)
        lb = run_lanebus(args.algo, args.steps, seed, args.out, args.episodes, actors, extra)
        print(f"seed {seed}: lanebus trained in {lb['train_seconds']:.0f} s", flush=True)
        runs.append((seed, sb3, lb))
    return runs


def _print_table(args: argparse.Namespace, runs: list[tuple[int, dict, dict]]) -> None:
    """The Markdown table: both greedy policies of every seed, then the reference policies."""
    by_name = {r["policy"]: r for r in runs[-1][2]["eval"]}  # the references are the same for every seed
    print(f"\n{args.steps} env steps each, {args.episodes} fixed eval seeds; lanebus with "
          f"{runs[-1][2]['actors']} actor processes\n")
    print("| policy | training seed | mean return ± s.e. | crash rate | mean speed m/s | training wall time | "
          "env steps/s |")
    print("|---|---|---|---|---|---|---|")
    for seed, sb3, lb in runs:
        for name, r, wall in ((f"lanebus {args.algo} (greedy)", _greedy(lb, args.algo), lb["train_seconds"]),
                              (f"sb3 {args.algo} (greedy)", sb3["eval"], sb3["train_seconds"])):
            print(f"| {name} | {seed} | {r['mean_return']:.2f} ± {r['stderr_return']:.2f} | {r['crash_rate']:.2f} | "
                  f"{r['mean_speed']:.2f} | {wall:.0f} s | {args.steps / wall:.0f} |")
    for name in ("always-stay", "expert"):
        if name in by_name:
            r = by_name[name]
            print(f"| {name} | | {r['mean_return']:.2f} ± {r['stderr_return']:.2f} | {r['crash_rate']:.2f} | "
                  f"{r['mean_speed']:.2f} | | |")


def _compare(args: argparse.Namespace, runs: list[tuple[int, dict, dict]]) -> tuple[float, float, float]:
    """The summary lines: (wall-time ratio lanebus / sb3, return difference lanebus - sb3, its standard error)."""
    lb_returns = [_greedy(lb, args.algo)["mean_return"] for _, _, lb in runs]
    sb3_returns = [sb3["eval"]["mean_return"] for _, sb3, _ in runs]
    ratio = sum(lb["train_seconds"] for *_, lb in runs) / sum(sb3["train_seconds"] for _, sb3, _ in runs)
    if len(runs) > 1:
        (lm, ls), (sm, ss) = _mean_se(lb_returns), _mean_se(sb3_returns)
        diff, se = lm - sm, float(np.hypot(ls, ss))
        print(f"\nover {len(runs)} training seeds: lanebus {lm:.2f} ± {ls:.2f}, sb3 {sm:.2f} ± {ss:.2f} "
              f"(mean of the seeds' eval returns ± its standard error across seeds)")
    else:
        lb_eval = _greedy(runs[0][2], args.algo)
        diff = lb_eval["mean_return"] - runs[0][1]["eval"]["mean_return"]
        se = float(np.hypot(lb_eval["stderr_return"], runs[0][1]["eval"]["stderr_return"]))
    print(f"wall-time ratio lanebus / sb3 (all seeds' training time): {ratio:.2f} (goal <= 0.5); "
          f"return lanebus - sb3: {diff:+.2f} ± {se:.2f} (goal >= 0)")
    return ratio, diff, se


def main() -> int:
    args = _parse_args()
    extra = shlex.split(args.lanebus_args)
    cfg = lanebus_config(args.algo, extra)
    actors = auto_actor_count(args.actors or cfg.actors)
    runs = _train_each_seed(args, cfg, actors, extra)
    _print_table(args, runs)
    ratio, diff, se = _compare(args, runs)
    (args.out / "sb3_side_by_side.json").write_text(json.dumps(
        {"runs": [{"seed": seed, "sb3": sb3, "lanebus": lb} for seed, sb3, lb in runs], "ratio": ratio,
         "return_difference": diff, "return_difference_se": se}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
