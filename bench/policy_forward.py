"""What an actor's action costs: torch's batch-of-one forward against the numpy one actors use now.

For the lane-switch networks (the DQN Q-network, its dueling form and the policy network, MLP
256-256 on the 5x5 kinematics), alternated in one run, each timed over ``--calls`` observations per
repeat, median (min-max) over ``--repeats``:

- **torch**: ``net(torch.as_tensor(obs).unsqueeze(0))[0]`` under ``no_grad``, then the argmax (the
  actors' forward before they ran numpy);
- **numpy**: the network's numpy twin (``lanebus.common.numpy_networks``, what actors run) with the same
  weights, ``twin(obs)``, then the argmax;

and, for scale, one step of the default lane-switch env with a mostly-stay policy. One torch thread.

**After an env step** (the last three columns): the same forwards again, each timed right after a step of
the lane-switch env on that env's own observation, as an actor's loop runs them (``--env-steps`` per
network and kind). The env step leaves the network's weights and the code of the forward out of the
caches, so an action costs several times what it costs in a tight loop: that, not the tight-loop
figure, is what an actor pays.

    python bench/policy_forward.py                 # about 2 minutes
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import make_env, stay_action
from lanebus.common.networks import policy_network, q_network
from lanebus.common.numpy_networks import numpy_policy_network, numpy_q_network
from lanebus.common.threads import set_single_thread


def torch_argmax(net, obs) -> int:
    with torch.no_grad():
        return int(net(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].argmax())


def per_call_us(fn, observations) -> float:
    t0 = time.perf_counter()
    for obs in observations:
        fn(obs)
    return (time.perf_counter() - t0) / len(observations) * 1e6


def mostly_stay_steps(env, steps: int, rng):
    """Step ``env`` ``steps`` times with a mostly-stay policy (stay with probability 0.9, resets included),
    yielding each step's observation (after a reset, the new episode's first)."""
    stay, n = stay_action(env), int(env.action_space.n)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(stay if rng.random() < 0.9 else int(rng.integers(n)))
        if terminated or truncated:
            obs, _ = env.reset()
        yield obs


def after_env_step_us(fn, env, steps: int, rng) -> float:
    """``fn(obs)`` timed alone, each call right after a step of ``env`` on that step's observation."""
    spent = 0.0
    for obs in mostly_stay_steps(env, steps, rng):
        t0 = time.perf_counter()
        fn(np.asarray(obs, dtype=np.float32))
        spent += time.perf_counter() - t0
    return spent / steps * 1e6


def env_step_us(steps: int, seed: int) -> float:
    env = make_env(EnvConfig(), seed=seed)
    t0 = time.perf_counter()
    for _ in mostly_stay_steps(env, steps, np.random.default_rng(seed)):
        pass
    env.close()
    return (time.perf_counter() - t0) / steps * 1e6


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calls", type=int, default=3000, help="forwards per network and repeat (default: 3000)")
    p.add_argument("--repeats", type=int, default=5, help="alternated repeats (default: 5)")
    p.add_argument("--env-steps", type=int, default=300, help="env steps timed for scale, and forwards timed after "
                   "an env step per network, kind and repeat (default: 300)")
    args = p.parse_args(argv)
    if args.calls < 1 or args.repeats < 1 or args.env_steps < 1:
        p.error("--calls, --repeats and --env-steps must be at least 1")
    set_single_thread()
    torch.manual_seed(0)
    nets = {"DQN Q-network": (q_network((5, 5), 3, (256, 256)), numpy_q_network((5, 5), 3, (256, 256))),
            "dueling Q-network": (q_network((5, 5), 3, (256, 256), dueling=True),
                                  numpy_q_network((5, 5), 3, (256, 256), dueling=True)),
            "policy network": (policy_network((5, 5), 3, (256, 256)), numpy_policy_network((5, 5), 3, (256, 256)))}
    for net, twin in nets.values():
        twin.load_state_dict(net.state_dict())
    observations = np.random.default_rng(0).normal(size=(args.calls, 5, 5)).astype(np.float32)
    kinds = ("torch", "numpy", "torch after a step", "numpy after a step")
    times = {(name, kind): [] for name in nets for kind in kinds}
    env, rng = make_env(EnvConfig(), seed=1), np.random.default_rng(1)
    env.reset(seed=1)
    for _ in range(args.repeats):
        for name, (net, forward) in nets.items():
            fns = {"torch": lambda o: torch_argmax(net, o), "numpy": lambda o: int(forward(o).argmax())}
            for kind, fn in fns.items():
                times[(name, kind)].append(per_call_us(fn, observations))
            for kind, fn in fns.items():
                times[(name, f"{kind} after a step")].append(after_env_step_us(fn, env, args.env_steps, rng))
    env.close()
    step = env_step_us(args.env_steps, 0)
    print(f"us per action, median (min-max) of {args.repeats} repeats of {args.calls}; one lane-switch env step: "
          f"{step:.0f} us")
    print("| network | torch | numpy | torch / numpy | torch after an env step | numpy after an env step | "
          "numpy after a step, share of the step |")
    print("|---|---|---|---|---|---|---|")

    def cell(xs):
        return f"{statistics.median(xs):.0f} ({min(xs):.0f}-{max(xs):.0f})"
    for name in nets:
        t, n = times[(name, "torch")], times[(name, "numpy")]
        ratios = [a / b for a, b in zip(t, n)]
        cold = times[(name, "numpy after a step")]
        print(f"| {name} | {cell(t)} | {cell(n)} | {statistics.median(ratios):.1f} | "
              f"{cell(times[(name, 'torch after a step')])} | {cell(cold)} | {statistics.median(cold) / step:.1%} |")


if __name__ == "__main__":
    main()
