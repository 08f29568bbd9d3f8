"""The fast simulator: highway-env's highway on common/envs/fast_road.py, fast_vehicles.py and fast_observation.py.

``config["sim"] == "fast"`` (``--env.sim fast``, the default) swaps in the faster road, the
faster IDM cars (through ``other_vehicles_type``, set by ``lane_switch_config``) and the
pandas-free kinematics observation; every episode is the stock one, float for float
(tests/common/envs/test_fast_sim.py compares whole episodes). ``"stock"`` leaves highway-env's code alone.

    class LaneSwitchFastEnv(FastSimulation, _LaneSwitch, HighwayEnvFast): ...
"""

from __future__ import annotations

from highway_env.envs.common.observation import KinematicObservation

from lanebus.common.envs.fast_observation import FastKinematicObservation
from lanebus.common.envs.fast_road import FastRoad

__all__ = ["SIMS", "FastSimulation", "kinematics_type"]

SIMS = ("fast", "stock")


def kinematics_type(config: dict) -> type[KinematicObservation]:
    """The kinematics observation class of an env config: the pandas-free one under ``sim == 'fast'``."""
    return FastKinematicObservation if config.get("sim", "stock") == "fast" else KinematicObservation


class FastSimulation:
    """An AbstractEnv mixin: the fast road and observation when ``config['sim'] == 'fast'``."""

    def _fast_sim(self) -> bool:
        return self.config.get("sim", "stock") == "fast"

    def _create_road(self) -> None:
        super()._create_road()
        if self._fast_sim():
            self.road = FastRoad.from_road(self.road)

    def define_spaces(self) -> None:
        super().define_spaces()
        if self._fast_sim() and type(self.observation_type) is KinematicObservation:
            options = {k: v for k, v in self.config["observation"].items() if k != "type"}
            self.observation_type = kinematics_type(self.config)(self, **options)
            self.observation_space = self.observation_type.space()
