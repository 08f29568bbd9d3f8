"""The typed, frozen, documented configs of a run; every hyperparameter lives here.

A run's resolved config is one :class:`RunConfig`; it is written to the run
folder and into the MCAP archive's metadata, and every role process reads it.

    >>> cfg = RunConfig()
    >>> cfg.algo, cfg.env.id, cfg.dqn.hidden
    ('dqn', 'lanebus/LaneSwitch-v0', (256, 256))
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from common.algorithms import ALGORITHMS, algo_help, algorithm
from common.options import ConfigError, check_ranges, option

__all__ = ["LANE_SWITCH_ID", "DEFAULT_TRAFFIC_SPEEDS", "DEFAULT_ENDPOINT", "EnvConfig", "DQNConfig", "ReinforceConfig", "PPOConfig",
           "OnPolicyConfig", "SearchConfig", "BusConfig", "EvalConfig", "RecordConfig", "OfflineConfig", "CollectConfig",
           "RunConfig", "HostConfig", "LOCAL_ROLES", "parse_cores", "format_cores", "auto_actor_count", "check_actor_count", "machine_actor_limit", "ConfigError"]

# lanebus's lane-switching env (registered with gymnasium by common/envs.py)
LANE_SWITCH_ID = "lanebus/LaneSwitch-v0"
# mixed traffic's preferred speeds [m/s], (weight, low, high) per band: trucks, ordinary traffic, fast cars
DEFAULT_TRAFFIC_SPEEDS = (0.40, 14.0, 18.0, 0.40, 20.0, 24.0, 0.20, 27.0, 31.0)
# A local run listens here, and every role connects here by default (zenohd uses 7447).
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7450"
_ENDPOINT = re.compile(r"^[A-Za-z][A-Za-z0-9+-]*/\S+$")  # Zenoh's <protocol>/<address>[?<metadata>][#<config>]


@dataclass(frozen=True)
class EnvConfig:
    """The env; every field after ``id`` is a lane-switching option (README: "The lane-switching task")."""

    id: str = option(LANE_SWITCH_ID, "gymnasium env id (any registered id, e.g. CartPole-v1)",
                     flag="--env")
    variant: str = option("mixed", "lane switching: 'mixed' traffic of slow, middle and fast cars with lanebus's "
                          "speed reward (the task); 'uniform' highway-env's stock traffic and reward with the "
                          "cruise-controlled ego; 'stock' highway-env's own ego without cruise control",
                          choices=("mixed", "uniform", "stock"))
    observation: str = option("kinematics", "lane switching observation: 'kinematics' of the K closest cars, an "
                              "'occupancy' grid, 'lanes': the nearest car ahead and behind in the ego's lane "
                              "and each lane beside it (gaps to 150 m, relative speeds), 'road': the same for "
                              "every lane of the road, leftmost first, with the ego's lane marked, or "
                              "'kinematics+road': the kinematics and the road side by side in one vector",
                              choices=("kinematics", "occupancy", "lanes", "road", "kinematics+road"))
    near_gap_m: float = option(0.0, "lane switching, the 'lanes', 'road' and 'kinematics+road' observations: 0 "
                               "reads each gap as g/150 m; M > 0 as g/(g+M), rescaled so 150 m reads 1, which "
                               "spreads the short gaps a lane change is decided on (e.g. 20: a car 2.5 m off "
                               "reads 0.13 instead of 0.02, a 15 m gap 0.49 instead of 0.10)", at_least=0, at_most=150)
    vehicles: int = option(5, "lane switching: K, how many closest cars the kinematics observation holds "
                              "(the ego included)", at_least=1)
    actions: str = option("lateral", "lane switching actions: 'lateral' = left, stay, right; 'primitives' = "
                          "the seed's seven: left aggressive/normal/slow, stay, right slow/normal/aggressive",
                          choices=("lateral", "primitives"))
    base: str = option("highway-fast-v0", "lane switching: the highway-env scenario underneath",
                       choices=("highway-fast-v0", "highway-v0"))
    sim: str = option("fast", "lane switching simulator: 'fast' (lanebus's sorted neighbour search, cheaper IDM/MOBIL "
                      "arithmetic, kinematics without pandas: about 5x the steps/s) or 'stock' (highway-env's own "
                      "code); both compute the same episodes, float for float", choices=("fast", "stock"))
    traffic_speeds: tuple[float, ...] = option(
        DEFAULT_TRAFFIC_SPEEDS,
        "mixed traffic: other cars' preferred speeds [m/s] as (weight, low, high) triples of a mixture of "
        "uniform bands")
    cars: int = option(30, "mixed traffic: how many other cars the road holds", at_least=1)
    duration: int = option(40, "mixed: episode length in seconds (the policy decides once a second)", at_least=1)
    density: float = option(0.6, "mixed traffic: highway-env's vehicles_density (1: its stock spacing)", above=0, at_most=5)
    set_speed: float = option(30.0, "mixed: the ego's comfortable cruise set speed v_set [m/s]", above=0, at_most=40)
    crash_penalty: float = option(5.0, "mixed: reward subtracted on the step the ego crashes (the episode ends)", at_least=0)
    lane_change_cost: float = option(0.0, "mixed: reward subtracted per lane change begun", at_least=0)
    guard_gap_m: float = option(2.0, "lane switching, lanebus's cruise-controlled ego (variants 'mixed' and "
                                "'uniform'): a blind-spot guard; a lane change is not started (the ego keeps "
                                "its lane for that step) while a car in the target lane, or in the lane beyond "
                                "it, is nearer than M m bumper to bumper plus 1 s per m/s of closing speed; 0 "
                                "lets every change start (the task until 2026-12-20); highway-env's own ego "
                                "(variant 'stock') and other envs have no guard and ignore it",
                                at_least=0, at_most=50)
    mask_no_ops: bool = option(False, "lane switching: the policy chooses only among actions that do something "
                                      "(no lane change toward a side with no lane, which is 'stay' under another "
                                      "name); the masks travel in the rollouts and PPO, REINFORCE, ES and "
                                      "hill-climbing apply them (not DQN)")

    def __post_init__(self):
        bands = self.traffic_speeds
        if len(bands) == 0 or len(bands) % 3 or any(w <= 0 or lo > hi or lo <= 0
                                                    for w, lo, hi in zip(bands[::3], bands[1::3], bands[2::3])):
            raise ConfigError(f"--env.traffic-speeds {' '.join(f'{b:g}' for b in bands)} (env.traffic_speeds): must be "
                              "(weight, low, high) triples with "
                              "weight > 0 and 0 < low <= high")
        check_ranges(self, "env.")
        if self.mask_no_ops and (self.id != LANE_SWITCH_ID or self.variant == "stock"):
            raise ConfigError(f"env.mask_no_ops is for lane switching with lanebus's ego ({LANE_SWITCH_ID}, env.variant "
                              f"'mixed' or 'uniform'); this env is {self.id!r}, variant {self.variant!r}")
        if self.variant == "stock" and self.actions == "primitives":
            raise ConfigError("env.actions='primitives' needs the cruise-controlled ego: env.variant "
                              "'mixed' or 'uniform', not 'stock'")


@dataclass(frozen=True)
class DQNConfig:
    hidden: tuple[int, ...] = option((256, 256), "hidden layer sizes of the Q-network MLP", at_least=1)
    lr: float = option(5e-4, "Adam learning rate", above=0)
    lr_end_fraction: float = option(1.0, "the learning rate decays linearly to lr*this at the end of the budget "
                                         "(1: constant)", at_least=0, at_most=1)
    gamma: float = option(0.8, "discount factor", at_least=0, at_most=1)
    batch_size: int = option(32, "mini-batch size of each SGD update", at_least=1)
    buffer_size: int = option(15000, "replay buffer capacity, in transitions", at_least=1)
    learning_starts: int = option(200, "transitions in the buffer before the first update", at_least=0)
    updates_per_step: float = option(1.0, "SGD updates per env step inserted (the samples-per-insert knob)", above=0)
    target_update_interval: int = option(50, "updates between target-network refreshes (tau=1: hard copy)", at_least=1)
    tau: float = option(1.0, "target refresh: theta_old <- tau*theta + (1-tau)*theta_old", above=0, at_most=1)
    n_step: int = option(1, "n-step returns: each target sums up to n rewards of its piece and bootstraps "
                            "from gamma^k * Q(x_{t+k}) (1: the seed's one-step target)", at_least=1)
    double: bool = option(False, "Double DQN: the online net picks a', the target net scores it")
    dueling: bool = option(False, "dueling Q-network: the last hidden layer feeds a value head V(x) and an "
                                  "advantage head A(x,a), Q = V + A - mean_a A")
    loss: str = option("huber", "TD loss", choices=("huber", "mse"))
    prioritized: bool = option(False, "prioritized replay (Schaul et al. 2016, proportional): draw transition i "
                                      "with probability ~ (|TD error_i| + 0.001)^priority_alpha, weighted by "
                                      "(N P(i))^-beta to undo the bias (false: uniform replay)")
    priority_alpha: float = option(0.6, "prioritized: how strongly priorities shape sampling (0: uniform)",
                                   at_least=0, at_most=1)
    priority_beta: float = option(0.4, "prioritized: the importance-weight exponent at the start; it anneals "
                                       "linearly to 1 at the end of the budget", at_least=0, at_most=1)
    max_grad_norm: float = option(10.0, "clip the gradient's global norm to this (0: no clipping)", at_least=0)
    exploration: str = option("auto", "epsilon schedule of the actors: 'decay' = every actor decays linearly "
                              "from epsilon_start to epsilon_final over exploration_fraction of its share of the "
                              "budget; 'apex' = Ape-X's fixed eps_i = apex_epsilon^(1 + apex_alpha*i/(N-1)); "
                              "'auto' = decay below apex_min_actors actors, else apex",
                              choices=("auto", "decay", "apex"))
    epsilon_start: float = option(1.0, "'decay': initial exploration epsilon", at_least=0, at_most=1)
    epsilon_final: float = option(0.05, "'decay': final exploration epsilon", at_least=0, at_most=1)
    exploration_fraction: float = option(0.1, "'decay': fraction of the budget over which epsilon decays", above=0, at_most=1)
    apex_epsilon: float = option(0.4, "'apex': base epsilon, eps_i = eps^(1 + alpha*i/(N-1))", at_least=0, at_most=1)
    apex_alpha: float = option(7.0, "'apex': alpha", at_least=0)
    apex_min_actors: int = option(8, "'auto': this many actors or more use the Ape-X spread", at_least=1)
    unroll: int = option(8, "transitions per rollout message (short pieces: low latency)", at_least=1)
    weights_every: int = option(50, "publish weights every this many updates", at_least=1)
    credit_slack: int = option(1000, "env steps actors may run ahead of the update ratio before they wait", at_least=0)

    def __post_init__(self):
        check_ranges(self, "dqn.")


@dataclass(frozen=True)
class OnPolicyConfig:
    """What REINFORCE and PPO share: data freshness and the acting side."""

    max_lag: int = option(0, "data more than this many policy versions behind the learner is stale", at_least=0)
    stale: str = option("correct", "stale data (judged when a piece arrives and again when REINFORCE uses an "
                        "episode that waited): 'drop' it and count it; 'correct' keep it, and REINFORCE weights "
                        "its steps by truncated importance ratios (V-trace style); PPO always takes its clipped "
                        "ratio against the behaviour log-probabilities, which is its correction, so for PPO "
                        "'correct' means keep", choices=("drop", "correct"))
    rho_clip: float = option(1.0, "REINFORCE, 'correct': importance ratios pi/mu are truncated at this value "
                                  "(PPO clips its ratio at ppo.clip instead)", above=0)
    unroll: int = option(0, "transitions per rollout message (0: whole episodes)", at_least=0)

    def __post_init__(self):
        check_ranges(self, "onpolicy.")


@dataclass(frozen=True)
class ReinforceConfig:
    hidden: tuple[int, ...] = option((64, 64), "hidden layer sizes of the policy (and value) MLP", at_least=1)
    lr: float = option(1e-3, "Adam learning rate of the policy", above=0)
    value_lr: float = option(1e-3, "Adam learning rate of the value baseline", above=0)
    gamma: float = option(0.9, "discount factor of the return-to-go (lane switching: 40-step episodes)", at_least=0, at_most=1)
    baseline: str = option("value", "what is subtracted from the return-to-go",
                           choices=("value", "mean", "none"))
    entropy_coef: float = option(0.0, "entropy bonus weight", at_least=0)
    episodes_per_update: int = option(8, "N trajectories per policy update (each update bumps the version)", at_least=1)
    value_epochs: int = option(4, "value-network passes over each batch", at_least=0)
    max_grad_norm: float = option(1.0, "clip the gradient's global norm to this (0: no clipping)", at_least=0)
    normalize_advantages: bool = option(True, "scale advantages to unit variance per batch")

    def __post_init__(self):
        check_ranges(self, "reinforce.")


@dataclass(frozen=True)
class PPOConfig:
    # highway-env's published PPO recipe: MLP 256-256, lr 5e-4, gamma 0.8, batch 64, 10 epochs
    hidden: tuple[int, ...] = option((256, 256), "hidden layer sizes of the policy and value MLPs", at_least=1)
    lr: float = option(5e-4, "Adam learning rate (policy and value)", above=0)
    gamma: float = option(0.8, "discount factor (lane switching: 40-step episodes)", at_least=0, at_most=1)
    gae_lambda: float = option(0.95, "GAE lambda", at_least=0, at_most=1)
    clip: float = option(0.2, "clipped surrogate: ratio kept in [1-clip, 1+clip]", above=0)
    epochs: int = option(10, "passes over each batch", at_least=1)
    minibatch_size: int = option(64, "transitions per SGD mini-batch", at_least=1)
    steps_per_update: int = option(512, "transitions per batch (whole pieces; each update bumps the version)", at_least=1)
    value_coef: float = option(0.5, "value loss weight", at_least=0)
    entropy_coef: float = option(0.0, "entropy bonus weight", at_least=0)
    max_grad_norm: float = option(0.5, "clip the gradient's global norm to this (0: no clipping)", at_least=0)
    lr_end_fraction: float = option(1.0, "the learning rate decays linearly, once per update, to lr*this at the "
                                         "end of the budget (0..1; 1: constant, 0: annealed to zero)",
                                    at_least=0, at_most=1)
    orthogonal_init: bool = option(False, "orthogonal weights, zero biases: hidden layers gain sqrt(2), the value "
                                          "head 1, the policy head ppo.policy-head-gain (false: torch's default)")
    policy_head_gain: float = option(0.01, "orthogonal_init: gain of the policy's last layer (> 0, e.g. 0.01: "
                                           "near-uniform initial policy; 1: as large as the hidden layers)",
                                     above=0, at_most=10)

    def __post_init__(self):
        check_ranges(self, "ppo.")


@dataclass(frozen=True)
class SearchConfig:
    """Gradient-free policy search: hill-climbing and evolution strategies."""

    hidden: tuple[int, ...] = option((16,), "hidden layer sizes of the policy MLP", at_least=1)
    sigma: float = option(0.1, "perturbation scale: candidates are theta +- sigma * eps", above=0)
    lr: float = option(0.05, "ES step size alpha: theta += alpha/(n*sigma) * sum_k w_k eps_k", above=0)
    population: int = option(16, "perturbations per generation (ES: each evaluated at +eps and -eps)", at_least=1)
    episodes_per_candidate: int = option(1, "episodes averaged into each candidate's score", at_least=1)
    weight_decay: float = option(0.0, "ES: theta shrinks by lr*weight_decay*theta per generation", at_least=0)
    antithetic: bool = option(True, "evaluate every perturbation at +eps and -eps (mirrored sampling)")
    generation_timeout: float = option(120.0, "seconds the learner waits for a generation's missing scores "
                                              "before it moves on without them (and logs who was missing)", above=0)

    def __post_init__(self):
        check_ranges(self, "search.")


@dataclass(frozen=True)
class BusConfig:
    connect: str = option(DEFAULT_ENDPOINT, "Zenoh endpoint of the run's router that roles connect to")
    listen: str = option(DEFAULT_ENDPOINT, "`train` only: endpoint its embedded router listens on (its roles "
                                           "connect there too, unless --bus.connect is given)")
    config_file: str = option("", "a Zenoh JSON5 config file applied first (TLS, auth, access control); with "
                                  "it, lanebus adds no credentials of its own")
    auth: bool = option(True, "`train`: its router admits only clients with the run's credentials, made per run "
                              "and readable only by you (roles and tools you start find them by endpoint); "
                              "false: anyone who can reach the endpoint may join the run")
    router: str = option("auto", "`train`: 'embed' its own router on --bus.listen; 'external': use the router "
                                 "already at --bus.connect (`lanebus router`, or any Zenoh router; its config "
                                 "decides auth); 'auto': external when --bus.connect is given and --bus.listen "
                                 "is not, else embed", choices=("auto", "embed", "external"))

    def __post_init__(self):
        for name in ("connect", "listen"):
            value = getattr(self, name)
            if not _ENDPOINT.match(value):
                raise ConfigError(f"--bus.{name} {value!r} is not a Zenoh endpoint: <protocol>/<address>, "
                                  f"e.g. {DEFAULT_ENDPOINT} or tls/host.example:7447")


@dataclass(frozen=True)
class EvalConfig:
    episodes: int = option(100, "evaluation episodes at the end of training (every reference plays the same seeds; "
                                "100 because a crash costs about 25 return points on its seed: without the lane-change "
                                "guard the default DQN crashed in up to 7 of 100 episodes, and on 30 one crash widens "
                                "the standard error enough to hide a real lead)", at_least=1)
    seed: int = option(10_000, "first evaluation seed; episode k uses seed+k", at_least=0)
    select_every: int = option(1000, "the learner scores its greedy policy every this many updates and the "
                                     "checkpoint keeps the best-scoring weights (0: the checkpoint is the last "
                                     "weights; DQN updates about once per env step, REINFORCE and PPO once per "
                                     "batch, so they need a small value such as 4)", at_least=0)
    select_episodes: int = option(5, "episodes per selection score (seeds 20000+k, apart from the final evaluation's)", at_least=1)
    select_by: str = option("auto", "who plays the selection episodes: 'learner' (inside its loop, as extra env "
                            "steps), 'actors' (one actor at a time plays them greedily with the exact weights; "
                            "DQN trains on them too and they count in --steps), 'auto': actors for DQN when a "
                            "scoring's longest episodes are at most half the env steps between two scorings, "
                            "else learner; the last weights are always scored by the learner",
                            choices=("auto", "actors", "learner"))

    def __post_init__(self):
        check_ranges(self, "eval.")


@dataclass(frozen=True)
class RecordConfig:
    """The recorder: archive pieces (README "The run folder") and how many weights broadcasts it keeps."""

    split_mb: float = option(0.0, "the recorder finishes the open archive piece (footer, summary, metadata) and "
                                  "starts the next one once the piece holds this many MB (0: no split by size)",
                             at_least=0)
    split_s: float = option(0.0, "the recorder finishes the open archive piece and starts the next one once the "
                                 "piece is this many seconds old (0: no split by age)", at_least=0)
    weights_every: int = option(1, "archive only every k-th weights broadcast of each piece (its first and its "
                                   "last are always kept; the others are counted as skipped in the recorder's "
                                   "summary and the piece's metadata); 1: every one", at_least=1)

    def __post_init__(self):
        check_ranges(self, "record.")


@dataclass(frozen=True)
class OfflineConfig:
    """`lanebus learn --from ARCHIVE`: DQN from archived rollouts, no actor running (batch RL)."""

    method: str = option("cql", "'dqn': plain DQN on the archived transitions; 'cql': DQN plus CQL(H)'s "
                                "regularizer alpha*(logsumexp_a Q(x,a) - Q(x,a_data)), which keeps the greedy "
                                "policy on actions the data took", choices=("dqn", "cql"))
    cql_alpha: float = option(1.0, "'cql': weight alpha of the regularizer", above=0)
    updates: int = option(20000, "SGD updates (mini-batches of dqn.batch-size) over the fixed data", at_least=1)
    log_every: int = option(500, "updates between metrics (and weights) written to the run's archive", at_least=1)

    def __post_init__(self):
        check_ranges(self, "offline.")


@dataclass(frozen=True)
class CollectConfig:
    """`lanebus collect`: actors drive a fixed policy only to record data; no learning."""

    policy: str = option("", "the fixed policy: a reference by its evaluation-table name (expert, random, "
                             "always-stay, ...) or 'trained' with --collect.checkpoint ('' : not collecting)")
    checkpoint: str = option("", "'trained': the checkpoint.safetensors whose greedy policy drives")
    epsilon: float = option(0.0, "with this probability an actor takes a uniformly random action instead "
                                 "(more varied data for offline learning)", at_least=0, at_most=1)

    def __post_init__(self):
        check_ranges(self, "collect.")
        if (self.policy == "trained") != bool(self.checkpoint):
            raise ConfigError("collect.policy 'trained' and collect.checkpoint go together: give both or neither")


@dataclass(frozen=True)
class RunConfig:
    run: str = option("local", "run name: the key prefix lanebus/<run>/ and the run folder name")
    algo: str = option("dqn", algo_help(), choices=tuple(ALGORITHMS))
    steps: int = option(16000, "env-step budget of the whole run (all actors together)", at_least=1)
    actors: int = option(0, "actor processes (0: one per core; the resolved number is written to config.json; "
                            "more than this machine holds needs --force-actors)", at_least=0, at_most=4096)
    actor_ids: int = option(0, "actor ids the learner accepts data from, 0..N-1 (0: N = --actors); raise it for "
                               "actors that join the run from elsewhere (rollouts from other ids are dropped)",
                            at_least=0, at_most=65536)
    actor_restarts: int = option(5, "`train`: restarts the launcher allows each crashed actor, waiting 1, 2, 4 "
                                    "... up to 30 s between them (0: an actor's crash ends the run)",
                                 at_least=0, at_most=1000)
    learner_restarts: int = option(3, "`train`: restarts the launcher allows a crashed learner; it comes back from "
                                      "its last resume state and catches up from the archive (0: its crash ends "
                                      "the run)", at_least=0, at_most=100)
    resume_every: float = option(30.0, "seconds between the learner's resume states (resume.safetensors: networks, "
                                       "optimizer, counters, RNG), which a restarted learner and `train --resume` "
                                       "start from (0: only at start and at the budget)", at_least=0)
    force_actors: bool = option(False, "start --actors processes even if that is more than this machine holds "
                                       "(4 per core, and ACTOR_MEMORY_MB of available memory each)")
    seed: int = option(0, "base random seed; actor i uses seed + 1000*(i+1)", at_least=0)
    out: str = option("runs", "folder that holds run folders")
    env: EnvConfig = option(EnvConfig(), "environment")
    dqn: DQNConfig = option(DQNConfig(), "DQN hyperparameters")
    reinforce: ReinforceConfig = option(ReinforceConfig(), "REINFORCE hyperparameters")
    ppo: PPOConfig = option(PPOConfig(), "PPO hyperparameters")
    offline: OfflineConfig = option(OfflineConfig(), "`learn --from`: offline DQN / CQL from archives")
    collect: CollectConfig = option(CollectConfig(), "`collect`: a fixed policy only records data")
    onpolicy: OnPolicyConfig = option(OnPolicyConfig(), "REINFORCE and PPO: staleness and unrolls")
    search: SearchConfig = option(SearchConfig(), "hill-climbing and ES hyperparameters")
    bus: BusConfig = option(BusConfig(), "Zenoh wiring")
    eval: EvalConfig = option(EvalConfig(), "final evaluation")
    record: RecordConfig = option(RecordConfig(), "the recorder: archive pieces, weights kept")

    def __post_init__(self):
        check_ranges(self)
        if self.env.mask_no_ops and algorithm(self.algo).acting == "epsilon-greedy":
            raise ConfigError(f"env.mask_no_ops is for the policy learners (ppo, reinforce, hillclimb, es): "
                              f"{self.algo}'s targets take the max over every action, masked ones included")
        if self.eval.select_by == "actors" and algorithm(self.algo).acting != "epsilon-greedy":
            raise ConfigError(f"eval.select_by='actors' is for DQN (its actors can act greedily and its replay "
                              f"takes their episodes); algo={self.algo!r}: choose 'learner' or 'auto'")


LOCAL_ROLES = ("learner", "recorder", "actors")  # what `train --roles` may start on its own host


def format_cores(cores) -> str:
    """(0, 1, 2, 5) -> '0-2,5'."""
    out, run = [], []
    for c in sorted(set(cores)):
        if run and c == run[-1] + 1:
            run.append(c)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
        run = [c]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(out)


def parse_cores(text: str) -> tuple[int, ...]:
    """'0-3,6' -> (0, 1, 2, 3, 6), in the order given, each once; ConfigError naming --cores for anything
    else, or for a core this process may not run on (``os.sched_getaffinity``)."""
    cores: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        lo, dash, hi = part.partition("-")
        if not (lo.isdigit() and (not dash or hi.isdigit())) or (dash and int(hi) < int(lo)):
            raise ConfigError(f"--cores {text!r}: {part!r} is not a core or a range; write cores as 0-7 or "
                              "0,2,4-6")
        cores += [c for c in range(int(lo), int(hi if dash else lo) + 1) if c not in cores]
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set(range(os.cpu_count() or 1))
    missing = [c for c in cores if c not in allowed]
    if missing:
        raise ConfigError(f"--cores {text!r}: core(s) {format_cores(missing)} are not available to this process; "
                          f"it may run on {format_cores(allowed)}")
    return tuple(cores)


@dataclass(frozen=True)
class HostConfig:
    """Where this process (and the roles `train` starts) runs: it belongs to a host, not to the run, so it
    is never written to config.json nor served to other hosts."""

    cores: str = option("", "pin to these CPU cores, e.g. 0-7 or 0,2,4-6 (checked against the cores this "
                            "process may use). `train`: each local actor gets a core of its own among all but the "
                            "list's last core, and the learner and recorder share that last core; with as "
                            "many actors as cores or more, an actor on each core round-robin and the learner and "
                            "recorder on all of them (a one-core list: all share it; no local actors: learner and "
                            "recorder get the whole list); with --actors 0, one actor per core but the last. actor, learner, record: "
                            "this process runs on the list. Empty: no pinning")
    roles: str = option(",".join(LOCAL_ROLES), "`train`: the roles started on this host, comma-separated, from "
                                               f"{', '.join(LOCAL_ROLES)} (learner is required: the coordinator "
                                               "evaluates its checkpoint); the others are started by hand on any "
                                               "host (`lanebus actor|record --bus.connect ... --run NAME`)")
    wait_s: float = option(120.0, "actor, learner, record without --config: how long to wait for the run's "
                                  "coordinator (`lanebus train --run NAME`) to answer with the config (and an "
                                  "actor id), trying again every 2 s; `train` without recorder in --roles: how "
                                  "long to wait for a recorder started elsewhere", above=0)

    def __post_init__(self):
        check_ranges(self)
        self.core_list  # noqa: B018 -- a bad list is named now, before anything starts
        self.role_set  # noqa: B018

    @property
    def core_list(self) -> tuple[int, ...]:
        return parse_cores(self.cores) if self.cores else ()

    @property
    def role_set(self) -> frozenset[str]:
        given = [r.strip() for r in self.roles.split(",") if r.strip()]
        unknown = [r for r in given if r not in LOCAL_ROLES]
        if unknown or not given:
            raise ConfigError(f"--roles {self.roles!r}: {unknown[0] if unknown else 'nothing'} is not a role; "
                              f"choose from {list(LOCAL_ROLES)}, comma-separated")
        if "learner" not in given:
            raise ConfigError(f"--roles {self.roles!r} must include learner: the coordinator runs the learner "
                              f"and evaluates its checkpoint (choose from {list(LOCAL_ROLES)})")
        return frozenset(given)


ACTOR_MEMORY_MB = 400  # one actor process with torch and highway-env holds about 275 MB


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def machine_actor_limit() -> int:
    """How many actor processes this machine holds: 4 per core, and ACTOR_MEMORY_MB of available memory each."""
    limit = 4 * _cores()
    try:
        with open("/proc/meminfo") as f:
            available_kb = next(int(line.split()[1]) for line in f if line.startswith("MemAvailable:"))
        limit = min(limit, max(1, available_kb // 1024 // ACTOR_MEMORY_MB))
    except (OSError, StopIteration, ValueError):
        pass
    return limit


def check_actor_count(cfg: "RunConfig") -> None:
    """ConfigError if ``cfg.actors`` is more than this machine holds, unless ``cfg.force_actors``."""
    limit = machine_actor_limit()
    if cfg.actors > limit and not cfg.force_actors:
        raise ConfigError(f"--actors {cfg.actors} is more than this machine holds: at most {limit} here "
                          f"({_cores()} cores, {ACTOR_MEMORY_MB} MB of available memory per actor); "
                          "pass --force-actors true to start them anyway")


def auto_actor_count(requested: int = 0) -> int:
    """Actors for ``requested``; 0 means one per core this process may run on (at least one).

    It depends on the machine, not on how busy it is at start, and `train` writes the resolved number
    into the run's config.json, so ``--config runs/<run>/config.json`` repeats a run exactly. The
    learner gets no core of its own: for DQN on lane switching it needs about a tenth of one.
    """
    if requested > 0:
        return requested
    return max(1, _cores())
