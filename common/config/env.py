"""The env section of a run: which env, its traffic, observation, rewards and lane-change guard."""

from __future__ import annotations

from dataclasses import dataclass

from lanebus.common.config.options import ConfigError, check_ranges, option

__all__ = ["LANE_SWITCH_ID", "DEFAULT_TRAFFIC_SPEEDS", "EnvConfig"]

# lanebus's lane-switching env (registered with gymnasium by common/envs/factory.py)
LANE_SWITCH_ID = "lanebus/LaneSwitch-v0"
# mixed traffic's preferred speeds [m/s], (weight, low, high) per band: trucks, ordinary traffic, fast cars
DEFAULT_TRAFFIC_SPEEDS = (0.40, 14.0, 18.0, 0.40, 20.0, 24.0, 0.20, 27.0, 31.0)


@dataclass(frozen=True)
class EnvConfig:
    """The env; every field after ``id`` is a lane-switching option (docs/task.md).

    >>> EnvConfig(guard_gap_m=0.0, lane_change_cost=0.05).observation    # the task without the guard
    'kinematics'
    >>> EnvConfig(id="CartPole-v1").id
    'CartPole-v1'
    """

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
                      "arithmetic, kinematics without pandas: several times the steps/s, docs/results.md) or "
                      "'stock' (highway-env's own code); both compute the same episodes, float for float",
                      choices=("fast", "stock"))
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
                                "lets every change start (the task the unguarded recipes in deploy/configs/ "
                                "keep); highway-env's own ego (variant 'stock') and other envs have no guard and "
                                "ignore it",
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

