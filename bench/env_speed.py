"""Env steps/s of the lane-switch task on highway-env's own code (--env.sim stock) and on lanebus's fast
simulator (--env.sim fast), side by side in one process.

The same seeds and one fixed, mostly-stay action sequence (90% stay, 10% left or right) for both;
the two simulators alternate within each repeat (the order flips every repeat, so a slow spell of a
shared machine falls on both); each repeat prints both rates and their ratio, the end the medians and
the spread. A whole ``env.step`` is timed (simulation, observation, reward); the observation alone is
timed apart, on the states the episodes pass through, and not counted in the step rate.

    python bench/env_speed.py                          # default task, 5 repeats of 6 episodes
    python bench/env_speed.py --repeats 3 --episodes 4 --env vehicles=10
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import make_env, stay_action


def actions(n_actions: int, stay: int, length: int = 1000, seed: int = 0) -> list[int]:
    """The fixed sequence: stay 90% of the time, else a random other action."""
    rng = np.random.default_rng(seed)
    others = [a for a in range(n_actions) if a != stay]
    return [stay if rng.random() < 0.9 else int(rng.choice(others)) for _ in range(length)]


def run(env, seeds, sequence) -> tuple[int, float, float]:
    """Plays one episode per seed; returns (steps, step seconds, observation seconds)."""
    steps, step_s, obs_s = 0, 0.0, 0.0
    observation = env.unwrapped.observation_type
    for seed in seeds:
        env.reset(seed=seed)
        observation = env.unwrapped.observation_type
        done, t = False, 0
        while not done:
            start = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(sequence[t])
            middle = time.perf_counter()
            observation.observe()
            obs_s += time.perf_counter() - middle
            step_s += middle - start
            steps, t, done = steps + 1, t + 1, terminated or truncated
    return steps, step_s, obs_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="repeats (each runs both simulators once)")
    parser.add_argument("--episodes", type=int, default=6, help="episodes per simulator per repeat")
    parser.add_argument("--env", nargs="*", default=[], metavar="KEY=VALUE",
                        help="EnvConfig fields, e.g. vehicles=10 variant=uniform")
    args = parser.parse_args()
    if args.repeats < 1 or args.episodes < 1:
        parser.error("--repeats and --episodes must be at least 1")
    fields = {k: type(getattr(EnvConfig(), k))(v) for k, v in (kv.split("=", 1) for kv in args.env)}
    envs = {sim: make_env(EnvConfig(**fields, sim=sim), seed=0) for sim in ("stock", "fast")}
    sequence = actions(envs["stock"].action_space.n, stay_action(envs["stock"]))
    seeds = list(range(1000, 1000 + args.episodes))
    rates: dict[str, list[float]] = {"stock": [], "fast": []}
    obs_ms: dict[str, list[float]] = {"stock": [], "fast": []}
    print(f"lane-switch env {fields or 'defaults'}: {args.episodes} episodes x {args.repeats} repeats, "
          f"seeds {seeds[0]}-{seeds[-1]}, 90% stay")
    for r in range(args.repeats):
        order = ("stock", "fast") if r % 2 == 0 else ("fast", "stock")
        for sim in order:
            steps, step_s, obs_s = run(envs[sim], seeds, sequence)
            rates[sim].append(steps / step_s)
            obs_ms[sim].append(1000 * obs_s / steps)
        print(f"repeat {r}: stock {rates['stock'][-1]:6.1f} steps/s  fast {rates['fast'][-1]:6.1f} steps/s  "
              f"ratio {rates['fast'][-1] / rates['stock'][-1]:.2f}x  ({steps} steps each)")
    ratios = [f / s for f, s in zip(rates["fast"], rates["stock"])]
    for sim in ("stock", "fast"):
        print(f"{sim:5}: median {statistics.median(rates[sim]):6.1f} steps/s ({1000 / statistics.median(rates[sim]):.2f}"
              f" ms/step; observation alone {statistics.median(obs_ms[sim]):.2f} ms)")
    print(f"ratio fast/stock: median {statistics.median(ratios):.2f}x, min {min(ratios):.2f}x, max {max(ratios):.2f}x")


if __name__ == "__main__":
    main()
