"""RunConfig, the whole run: its budget, actors, seeds, and one section per part (env, algorithms, bus, eval, record).

A run's resolved config is one :class:`RunConfig`; it is written to the run
folder and into the MCAP archive's metadata, and every role process reads it.

    >>> cfg = RunConfig()
    >>> cfg.algo, cfg.env.id, cfg.dqn.hidden
    ('dqn', 'lanebus/LaneSwitch-v0', (256, 256))
"""


from __future__ import annotations

import re
from dataclasses import dataclass

from lanebus.common.config.algorithms import ALGORITHMS, algo_help, algorithm
from lanebus.common.config.env import EnvConfig
from lanebus.common.config.learning import DQNConfig, OnPolicyConfig, PPOConfig, ReinforceConfig, SearchConfig
from lanebus.common.config.options import ConfigError, check_ranges, option
from lanebus.common.config.seeds import DEV_SEED, TEST_SEED

__all__ = ["DEFAULT_ENDPOINT", "BusConfig", "EvalConfig", "RecordConfig", "LimitsConfig", "OfflineConfig", "CollectConfig",
           "RunConfig"]

# A local run listens here, and every role connects here by default (zenohd uses 7447).
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7450"
_ENDPOINT = re.compile(r"^[A-Za-z][A-Za-z0-9+-]*/\S+$")  # Zenoh's <protocol>/<address>[?<metadata>][#<config>]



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
    max_message_mb: float = option(64.0, "the largest message every lanebus session and router takes (Zenoh's "
                                         "transport/link/rx/max_message_size, 1 GiB by default): a larger one is "
                                         "dropped by the router and counted and dropped by every receiver, so no "
                                         "one message makes a process hold a gigabyte; it must exceed the weights "
                                         "broadcast (4 bytes per network parameter: the learner refuses to start "
                                         "otherwise), and every process of a run needs the same value",
                                   at_least=0.1, at_most=1024)

    def __post_init__(self):
        check_ranges(self, "bus.")
        for name in ("connect", "listen"):
            value = getattr(self, name)
            if not _ENDPOINT.match(value):
                raise ConfigError(f"--bus.{name} {value!r} is not a Zenoh endpoint: <protocol>/<address>, "
                                  f"e.g. {DEFAULT_ENDPOINT} or tls/host.example:7447")


@dataclass(frozen=True)
class EvalConfig:
    """The evaluation and checkpoint selection (``--eval.*``; docs/evaluation.md).

    >>> RunConfig(eval=EvalConfig(episodes=20, planner=False)).eval.seed   # the test set's first seed
    10000
    """
    episodes: int = option(100, "evaluation episodes at the end of training (every reference plays the same seeds; "
                                "a crash ends its episode early and costs its seed many return points, so on few "
                                "episodes one crash widens the standard error enough to hide a real lead; "
                                "docs/evaluation.md)", at_least=1)
    seed: int = option(TEST_SEED, f"first evaluation seed; episode k uses seed+k ({TEST_SEED}: the test set, "
                                  f"which reports and on which nothing is chosen; {DEV_SEED}: the development "
                                  "set, checkpoint selection's and every default's; docs/evaluation.md)", at_least=0)
    select_every: int = option(1000, "the learner scores its greedy policy every this many updates and the "
                                     "checkpoint keeps the best-scoring weights (0: the checkpoint is the last "
                                     "weights; DQN updates about once per env step, REINFORCE and PPO once per "
                                     "batch, so they need a small value such as 4)", at_least=0)
    select_episodes: int = option(5, f"episodes per selection score (seeds {DEV_SEED}+k of the development set: played "
                                           "greedily, never trained on, not counted in --steps)", at_least=1)
    planner: bool = option(True, "lane switching: the lookahead planner plays too, the ceiling of the table (each "
                                 "decision tries every action on copies of the true simulator, so an episode "
                                 "costs about 40 of a rule's; its episodes are kept like every reference's, and "
                                 "the default task's test seeds ship with lanebus); false leaves it out")
    select_by: str = option("auto", "who plays the selection episodes: 'learner' (inside its loop, as extra env "
                            "steps), 'actors' (one actor at a time plays them greedily with the exact weights "
                            "between its own episodes), 'auto': actors for DQN when a "
                            "scoring's longest episodes are at most half the env steps between two scorings, "
                            "else learner; the last weights are always scored by the learner",
                            choices=("auto", "actors", "learner"))

    def __post_init__(self):
        check_ranges(self, "eval.")


@dataclass(frozen=True)
class RecordConfig:
    """The recorder: archive pieces (docs/archives.md) and how many weights broadcasts it keeps."""

    split_mb: float = option(0.0, "the recorder finishes the open archive piece (footer, summary, metadata) and "
                                  "starts the next one once the piece holds this many MB (0: no split by size)",
                             at_least=0)
    split_s: float = option(0.0, "the recorder finishes the open archive piece and starts the next one once the "
                                 "piece is this many seconds old (0: no split by age)", at_least=0)
    weights_every: int = option(1, "archive only every k-th weights broadcast of each piece (its first and its "
                                   "last are always kept; the others are counted as skipped in the recorder's "
                                   "summary and the piece's metadata); 1: every one", at_least=1)
    rejected_per_min: int = option(1000, "refused payloads the recorder archives per #rejected channel per minute; "
                                         "the rest are counted (rejected_skipped in its summary) but not stored, "
                                         "so a flood of bad messages cannot fill the disk (0: none stored)",
                                   at_least=0)
    rejected_mb_per_min: float = option(16.0, "MB of refused payloads the recorder archives per #rejected channel "
                                              "per minute; the rest are counted as with --record.rejected-per-min",
                                        at_least=0)
    min_free_mb: float = option(256.0, "the recorder finishes its archive and stops (exit code 1, the reason on "
                                       "stderr) once the archive's filesystem has less than this many MB free "
                                       "(checked every second), so a full disk never tears the archive or "
                                       "starves the host (0: no check)", at_least=0)

    def __post_init__(self):
        check_ranges(self, "record.")


@dataclass(frozen=True)
class LimitsConfig:
    """What a received rollout may hold beyond being well-formed and finite (docs/runs.md, "Who may join, and what
    is refused"); a piece outside them is refused and counted by reason, never trained on.

    >>> LimitsConfig(max_reward=1e3).max_observation
    1000000.0
    """

    max_reward: float = option(1e6, "a piece with a reward (or an episode return over its steps) larger in "
                                    "magnitude is refused as reward_out_of_range: a finite but huge reward (1e30) "
                                    "from a buggy or forged actor would poison every later Q target or return; "
                                    "raise it for an env whose rewards are that large", above=0)
    max_observation: float = option(1e6, "a piece with an observation value larger in magnitude is refused as "
                                         "obs_out_of_range: one huge input saturates the network for every later "
                                         "update; raise it for an env whose observations are that large", above=0)

    def __post_init__(self):
        check_ranges(self, "limits.")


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
    seed: int = option(0, "the training seed: the learner's torch and sampling RNGs; actor i's env and policy "
                          "RNG from seed + 1000*(i+1), mapped into the training seeds (>= 1000000, apart from "
                          "the test and development sets)", at_least=0)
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
    limits: LimitsConfig = option(LimitsConfig(), "bounds on what a received rollout may hold")

    def __post_init__(self):
        check_ranges(self)
        if self.env.mask_no_ops and algorithm(self.algo).acting == "epsilon-greedy":
            raise ConfigError(f"env.mask_no_ops is for the policy learners (ppo, reinforce, hillclimb, es): "
                              f"{self.algo}'s targets take the max over every action, masked ones included")
        if self.eval.select_by == "actors" and algorithm(self.algo).acting != "epsilon-greedy":
            raise ConfigError(f"eval.select_by='actors' is for DQN (its actors can act greedily and its replay "
                              f"takes their episodes); algo={self.algo!r}: choose 'learner' or 'auto'")
