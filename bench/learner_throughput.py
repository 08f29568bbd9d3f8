"""The learner's speed: DQN updates/s beside stable-baselines3's, and how fast it takes in rollouts.

**updates** (in this process, one torch thread, one BLAS thread): lanebus's ``QNetworks.update_many`` on
the lane-switch Q-network (MLP 256-256 on the 5x5 kinematics observation, 3 actions, Adam, Huber loss,
gradient clipping at 10: the defaults), in calls of ``--per-call`` updates, each sampling its batch from a
``ReplayBuffer`` (the learner's loop hands over the updates a piece of 8 transitions makes due), against SB3
DQN's ``train(gradient_steps=K, batch_size=B)`` on the same architecture, the same observation shape,
the same batch and optimizer settings, sampling from its own ``ReplayBuffer``. Both buffers hold the
same random transitions. Alternated ``--repeats`` times; the ratio is lanebus ÷ SB3 (goal ≥ 1.5). Four
more lines take lanebus's parts away one at a time: one update a call (each with its own target forward
and loss), then ``torch.optim.Adam`` (fused) and per-tensor clipping instead of the flat buffers
(``learner/dqn/flat_adam.py``) as well, then autograd's backward pass instead of the hand-written gradient
(``learner/dqn/td_grad.py``) as well, then torch's per-tensor Adam loop as well.

**ingest** (real processes on a real Zenoh router opened here on a free loopback port, multicast
scouting off): the learner role (``python -m lanebus.deploy.cli learner``, DQN on the lane-switch env, every
check on) fed by ``--actors`` synthetic actor processes that publish valid Rollout pieces of
``--unroll`` random transitions as fast as the learner's credits let them (no env, no policy), while
the learner trains at ``--updates-per-step``. Transitions/s = the learner's ``learner/env_steps``
over the ``--seconds`` the actors publish (its metrics, first to last message of that span). Nothing
lost: each actor's count of pieces published equals the learner's ``ingest/rollouts/<i>``, and the
learner saw no sequence gap, no out-of-order piece and no dropped message (goal ≥ 100,000/s).

    python bench/learner_throughput.py                       # both parts, about 2 minutes
    python bench/learner_throughput.py --part updates --updates 500 --repeats 2
    python bench/learner_throughput.py --part ingest --seconds 10 --actors 2 --unroll 8
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]


# --- updates/s ---------------------------------------------------------------------------------------
def _random_transitions(n: int, obs_shape: tuple[int, ...], n_actions: int, seed: int):
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((n + 1, *obs_shape)).astype(np.float32)
    return obs, rng.integers(n_actions, size=n), rng.standard_normal(n).astype(np.float32)


def lanebus_updates(obs, actions, rewards, updates: int, batch: int, fused: bool = True,
                    manual_grad: bool = True, flat: bool = True, per_call: int = 8) -> float:
    import torch

    from lanebus.common.config import DQNConfig
    from lanebus.learner.dqn.replay_buffer import ReplayBuffer
    from lanebus.learner.dqn.trainer import QNetworks

    cfg = DQNConfig(batch_size=batch)
    nets = QNetworks(obs.shape[1:], 3, cfg, manual_grad=manual_grad, flat=flat)
    if not fused:  # what QNetworks used before: torch's per-tensor Adam loop
        nets.opt = torch.optim.Adam(nets.q.parameters(), lr=cfg.lr)
    replay = ReplayBuffer(cfg.buffer_size, obs.shape[1:], cfg.n_step, cfg.gamma)
    for i in range(0, len(actions), 8):  # pieces of 8, as the actors send them
        replay.add_rollout(obs[i:i + 9], actions[i:i + 8].astype(np.int64), rewards[i:i + 8], False)
    rng = np.random.default_rng(0)
    calls = max(1, updates // per_call)
    for _ in range(max(1, 20 // per_call)):  # warm-up
        nets.update_many([replay.sample(batch, rng) for _ in range(per_call)])
    start = time.perf_counter()
    for _ in range(calls):
        nets.update_many([replay.sample(batch, rng) for _ in range(per_call)])
    return calls * per_call / (time.perf_counter() - start)


def sb3_updates(obs, actions, rewards, updates: int, batch: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import DQN
    from stable_baselines3.common.logger import configure

    class _Shape(gym.Env):  # only its spaces matter: train() never steps an env
        observation_space = gym.spaces.Box(-np.inf, np.inf, obs.shape[1:], np.float32)
        action_space = gym.spaces.Discrete(3)

    model = DQN("MlpPolicy", _Shape(), policy_kwargs={"net_arch": [256, 256]}, learning_rate=5e-4,
                buffer_size=15000, learning_starts=0, batch_size=batch, gamma=0.8, train_freq=1, gradient_steps=1,
                target_update_interval=50, device="cpu", seed=0, verbose=0)
    model.set_logger(configure(None, []))
    model._current_progress_remaining = 1.0
    for i in range(len(actions)):
        model.replay_buffer.add(obs[i][None], obs[i + 1][None], np.array([actions[i]]), np.array([rewards[i]]),
                                np.array([False]), [{}])
    model.train(gradient_steps=20, batch_size=batch)  # warm-up
    start = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=batch)
    return updates / (time.perf_counter() - start)


def part_updates(args) -> dict:
    import torch

    from lanebus.common.threads import set_single_thread

    set_single_thread()
    obs, actions, rewards = _random_transitions(10_000, (5, 5), 3, seed=0)
    variants = {  # name: (fused Adam, hand-written gradient, flat buffers, updates per call)
        "lanebus": (True, True, True, args.per_call),
        "lanebus, one update a call": (True, True, True, 1),
        "lanebus, one a call, torch.optim.Adam and per-tensor clipping": (True, True, False, 1),
        "lanebus, one a call, torch.optim.Adam, autograd": (True, False, False, 1),
        "lanebus, one a call, per-tensor Adam loop, autograd": (False, False, False, 1),
    }
    rows = {name: [] for name in ("lanebus", "sb3", *list(variants)[1:])}
    for _ in tqdm(range(args.repeats), desc="updates", unit="repeat", dynamic_ncols=True):
        for name in rows:
            if name == "sb3":
                rows[name].append(sb3_updates(obs, actions, rewards, args.updates, args.batch))
            else:
                fused, manual, flat, per_call = variants[name]
                rows[name].append(lanebus_updates(obs, actions, rewards, args.updates, args.batch, fused, manual,
                                                  flat, per_call))
    ratios = {name: [a / b for a, b in zip(xs, rows["sb3"])] for name, xs in rows.items() if name != "sb3"}
    print(f"\nDQN updates/s, MLP 256-256 on a 5x5 observation, 3 actions, batch {args.batch}, lanebus in calls of "
          f"{args.per_call}, "
          f"{args.updates} updates per measurement, torch {torch.__version__} with {torch.get_num_threads()} "
          f"thread; median (min–max) of {args.repeats} alternated repeats\n")
    print("| learner | updates/s | ÷ sb3 |\n|---|---|---|")
    for name, xs in rows.items():
        r = ratios.get(name)
        ratio = f"{statistics.median(r):.2f} ({min(r):.2f}–{max(r):.2f})" if r else ""
        print(f"| {name} | {statistics.median(xs):.0f} ({min(xs):.0f}–{max(xs):.0f}) | {ratio} |")
    print(f"\nlanebus ÷ sb3: {statistics.median(ratios['lanebus']):.2f}; goal ≥ 1.5")
    return {**rows, "ratios": ratios}


# --- ingest --------------------------------------------------------------------------------------------
# a synthetic actor: the real credit gate, pieces of random transitions, as fast as the credit allows
_ACTOR = r"""
import json, sys, threading, time
import numpy as np
from lanebus.actors.rollout.role import CreditGate
from lanebus.common.bus import keys, wire
from lanebus.common.bus.session import Bus
from lanebus.common.config import BusConfig
endpoint, run, ident, unroll, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
rng = np.random.default_rng(ident)
gate, stop = CreditGate(ident), threading.Event()
with Bus(BusConfig(connect=endpoint), run, "actor", ident) as bus:
    bus.subscribe(keys.credit(run), "Credit", lambda _k, m: gate.offer(m))
    pub = bus.publisher(keys.rollout(run, ident))
    if gate.first(stop, timeout=30.0) is None:
        sys.exit("no credit from the learner")
    msg = wire.Rollout(actor_id=ident, actor_epoch=time.time_ns(),
                       observations=wire.from_numpy(rng.standard_normal((unroll + 1, 5, 5)).astype(np.float32)),
                       actions=wire.from_numpy(rng.integers(3, size=unroll).astype(np.int64)),
                       rewards=wire.from_numpy(rng.random(unroll).astype(np.float32)),
                       log_probs=wire.from_numpy(np.full(unroll, -1.0986, np.float32)))
    print("ready", flush=True)
    sys.stdin.readline()
    sent, start = 0, time.monotonic()
    threading.Timer(seconds, stop.set).start()
    while not stop.is_set():
        gate.wait(stop)
        if stop.is_set():
            break
        per_episode = max(40 // unroll, 1)  # lane-switch episodes are 40 steps: pieces fit in one
        msg.seq, msg.episode_id, msg.step_offset = sent, sent // per_episode, (sent % per_episode) * unroll
        msg.truncated = sent % per_episode == per_episode - 1
        msg.wall_time, msg.actor_env_steps = time.time(), (sent + 1) * unroll
        pub.put(msg.SerializeToString())
        gate.sent(unroll)
        sent += 1
    print(json.dumps({"pieces": sent, "steps": sent * unroll, "seconds": time.monotonic() - start,
                      "credit_wait_s": gate.waited_s}), flush=True)
    time.sleep(1.0)  # let the last pieces leave before the session closes
"""


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def part_ingest(args) -> dict:
    from lanebus.common.bus import keys
    from lanebus.common.bus.session import Bus
    from lanebus.common.config import BusConfig
    from lanebus.common.config.options import dumps_json

    endpoint, run = _free_endpoint(), "ingest-bench"
    learner_metrics: list[tuple[float, dict]] = []
    tmp = tempfile.mkdtemp(prefix="ingest-", dir=args.out.parent)
    with Bus(BusConfig(connect=endpoint, listen=endpoint), run, "launcher", 0, mode="router", listen=endpoint) as bus:
        (Path(tmp) / "config.json").write_text(dumps_json(_ingest_config(args, endpoint, run)))
        bus.subscribe(keys.metrics(run, "learner", 0), "Metrics",
                      lambda _k, m: learner_metrics.append((time.time(), dict(m.values))))
        learner, actors = _start_ingest(args, endpoint, run, tmp)
        t_go, sent = _publish_for(args, actors)
        _drain_and_stop(bus, run, learner, learner_metrics, sum(s["pieces"] for s in sent))
        final = json.loads((Path(tmp) / "learner_summary.json").read_text())
    return _ingest_report(args, learner_metrics, sent, final, t_go, t_end=t_go + max(s["seconds"] for s in sent))


def _ingest_config(args, endpoint: str, run: str):
    """The learner's run: DQN on the lane-switch env, no budget, no resume state, no selection."""
    from lanebus.common.config import BusConfig, DQNConfig, EvalConfig, RunConfig

    return RunConfig(run=run, actors=args.actors, force_actors=True, steps=10**9, resume_every=0,
                     bus=BusConfig(connect=endpoint, listen=endpoint, auth=False),
                     dqn=DQNConfig(unroll=args.unroll, updates_per_step=args.updates_per_step,
                                   credit_slack=args.credit_slack),
                     eval=EvalConfig(select_every=0))


def _start_ingest(args, endpoint: str, run: str, tmp: str) -> tuple[subprocess.Popen, list[subprocess.Popen]]:
    """The learner process and the synthetic actors, each actor ready (its credit came) and waiting for go."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    learner = subprocess.Popen([sys.executable, "-m", "lanebus.deploy.cli", "learner", "--config", f"{tmp}/config.json",
                                "--run-dir", tmp], env=env, stdout=subprocess.DEVNULL,
                               stderr=open(f"{tmp}/learner.log", "w"))  # noqa: SIM115 (the process owns it)
    actors = [subprocess.Popen([sys.executable, "-c", _ACTOR, endpoint, run, str(i), str(args.unroll),
                                str(args.seconds)], env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               text=True) for i in range(args.actors)]
    for a in actors:
        if a.stdout.readline().strip() != "ready":
            learner.kill()
            raise SystemExit(f"a synthetic actor failed to start; learner log:\n{Path(tmp, 'learner.log').read_text()[-2000:]}")
    return learner, actors


def _publish_for(args, actors: list[subprocess.Popen]) -> tuple[float, list[dict]]:
    """Go: the actors publish for --seconds; (unix time of go, each actor's own counts)."""
    t_go = time.time()
    for a in actors:
        a.stdin.write("go\n")
        a.stdin.flush()
    for _ in tqdm(range(int(args.seconds)), desc="ingest", unit="s", dynamic_ncols=True):
        time.sleep(1.0)
    return t_go, [json.loads(a.communicate()[0].strip().splitlines()[-1]) for a in actors]


def _drain_and_stop(bus, run: str, learner: subprocess.Popen, learner_metrics: list[tuple[float, dict]],
                    total: int) -> None:
    """Wait (up to 60 s) until the learner took in all ``total`` pieces, then STOP it and wait for it."""
    from lanebus.common.bus import keys, wire

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # the learner drains what is still queued
        if learner_metrics and learner_metrics[-1][1].get("ingest/rollouts", 0) >= total:
            break
        time.sleep(0.25)
    bus.publisher(keys.control(run)).put(wire.encode(wire.Control(command=wire.Control.STOP)))
    learner.wait(60)


def _ingest_report(args, learner_metrics: list[tuple[float, dict]], sent: list[dict], final: dict, t_go: float,
                   t_end: float) -> dict:
    """The rates over the span the actors published, and whether anything was lost; printed and returned."""
    inside = [(t, v) for t, v in learner_metrics if t_go <= t <= t_end and "learner/env_steps" in v]
    (ta, va), (tb, vb) = inside[0], inside[-1]
    rate = (vb["learner/env_steps"] - va["learner/env_steps"]) / (tb - ta)
    updates = (vb["learner/updates"] - va["learner/updates"]) / (tb - ta)
    got = [int(final.get(f"ingest/rollouts/{i}", 0)) for i in range(args.actors)]
    lost = {"pieces published": [s["pieces"] for s in sent], "pieces ingested": got,
            "seq gaps": final["ingest/seq_gaps"], "out of order": final["ingest/out_of_order"],
            "dropped": final["bus/dropped"]}
    nothing_lost = (got == [s["pieces"] for s in sent] and final["ingest/seq_gaps"] == 0
                    and final["ingest/out_of_order"] == 0 and final["bus/dropped"] == 0)
    print(f"\ningest: {args.actors} synthetic actors, pieces of {args.unroll} lane-switch transitions, "
          f"{args.seconds:.0f} s, DQN training at {args.updates_per_step} updates per step\n")
    print(f"transitions/s ingested: {rate:,.0f} (goal ≥ 100,000); updates/s meanwhile: {updates:.0f}; "
          f"credit wait per actor: {statistics.mean(s['credit_wait_s'] for s in sent):.2f} s")
    print(f"nothing lost: {'yes' if nothing_lost else 'NO'} ({json.dumps(lost)})")
    return {"transitions_per_s": rate, "updates_per_s": updates, "nothing_lost": nothing_lost, **lost}


def main() -> int:
    from lanebus.common.config import DQNConfig

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("updates", "ingest", "both"), default="both",
                        help="which measurement (default: both)")
    parser.add_argument("--updates", type=int, default=2000, help="updates per measurement (default: 2000)")
    parser.add_argument("--batch", type=int, default=32, help="mini-batch size, both learners (default: 32)")
    parser.add_argument("--per-call", type=int, default=8,
                        help="updates: lanebus's updates per update_many call, as its loop makes them due (one "
                             "actor piece of dqn.unroll = 8 transitions at one update per env step; default: 8)")
    parser.add_argument("--repeats", type=int, default=5, help="alternated repeats of the updates (default: 5)")
    parser.add_argument("--actors", type=int, default=2, help="synthetic actor processes (default: 2)")
    parser.add_argument("--unroll", type=int, default=40,
                        help="transitions per Rollout piece, 1..40 (--dqn.unroll of the run; lane-switch episodes "
                             "are 40 steps and no piece may be longer; default: 40, a whole episode per piece)")
    parser.add_argument("--updates-per-step", type=float, default=0.001,
                        help="the learner's --dqn.updates-per-step while it ingests (default: 0.001)")
    parser.add_argument("--credit-slack", type=int, default=DQNConfig.credit_slack,
                        help="ingest: the learner's --dqn.credit-slack, the env steps actors may run ahead "
                             f"(default: the run default, {DQNConfig.credit_slack}); the actors wait on credits "
                             "most of the time, so this and the credit's round trip set the rate")
    parser.add_argument("--seconds", type=float, default=20.0, help="how long the actors publish (default: 20)")
    parser.add_argument("--out", type=Path, default=Path("/tmp/lanebus-bench/learner_throughput.json"),
                        help="where the figures go as JSON")
    args = parser.parse_args()
    for name in ("updates", "batch", "per_call", "repeats", "actors", "unroll"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)} is out of range: it must be >= 1")
    if args.unroll > 40:
        parser.error(f"--unroll {args.unroll} is out of range: at most 40 (a lane-switch episode)")
    if args.seconds < 2 or args.updates_per_step <= 0:
        parser.error("--seconds must be >= 2 and --updates-per-step > 0")
    if args.credit_slack < 0:
        parser.error(f"--credit-slack {args.credit_slack} is out of range: it must be >= 0")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    out = {}
    if args.part in ("updates", "both"):
        out["updates"] = part_updates(args)
    if args.part in ("ingest", "both"):
        out["ingest"] = part_ingest(args)
    args.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
