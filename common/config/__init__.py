"""A run's configuration: typed, frozen, documented dataclasses; every hyperparameter lives here.

    env         EnvConfig: the env and the lane-switching task
    learning    DQNConfig, ReinforceConfig, PPOConfig, OnPolicyConfig, SearchConfig
    run         RunConfig (the whole run) and its sections: bus, eval, record, limits, offline, collect
    host        HostConfig: cores and roles on one host, how many actors a machine holds
    options     dataclass configs <-> TOML files and command-line flags, with their checks
    algorithms  the algorithm registry: --algo's choices, what each acts and versions by
    seeds       the three seed sets: training, development (selection, defaults), test (reports)

    >>> cfg = RunConfig()
    >>> cfg.algo, cfg.env.id, cfg.dqn.hidden
    ('dqn', 'lanebus/LaneSwitch-v0', (256, 256))
"""

from lanebus.common.config.env import DEFAULT_TRAFFIC_SPEEDS, LANE_SWITCH_ID, EnvConfig
from lanebus.common.config.host import (
                                        LOCAL_ROLES,
                                        HostConfig,
                                        auto_actor_count,
                                        check_actor_count,
                                        format_cores,
                                        machine_actor_limit,
                                        parse_cores,
)
from lanebus.common.config.learning import DQNConfig, OnPolicyConfig, PPOConfig, ReinforceConfig, SearchConfig
from lanebus.common.config.options import ConfigError
from lanebus.common.config.run import (
                                        DEFAULT_ENDPOINT,
                                        BusConfig,
                                        CollectConfig,
                                        EvalConfig,
                                        LimitsConfig,
                                        OfflineConfig,
                                        RecordConfig,
                                        RunConfig,
)

__all__ = ["LANE_SWITCH_ID", "DEFAULT_TRAFFIC_SPEEDS", "DEFAULT_ENDPOINT", "EnvConfig", "DQNConfig", "ReinforceConfig",
           "PPOConfig", "OnPolicyConfig", "SearchConfig", "BusConfig", "EvalConfig", "RecordConfig", "LimitsConfig", "OfflineConfig",
           "CollectConfig", "RunConfig", "HostConfig", "LOCAL_ROLES", "parse_cores", "format_cores", "auto_actor_count",
           "check_actor_count", "machine_actor_limit", "ConfigError"]
