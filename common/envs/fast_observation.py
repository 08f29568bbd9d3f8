"""highway-env's Kinematics observation without pandas: the same array, bit for bit.

The stock observation builds a pandas DataFrame from each observed car's ``to_dict()``
(thirteen features, three of them lane lookups, for the five it keeps), normalises column
by column through pandas and copies the values out: about a quarter of a lane-switch step.
This one takes the same cars (``road.close_objects_to``, the same order), reads only the
features asked for, and applies the same ``utils.lmap`` and ``np.clip`` to numpy columns,
which are the float64 operations pandas delegates to numpy.

Features other than presence/x/y/vx/vy, obstacles on the road, or a features_range left to
highway-env's default fall back to the stock code.

    >>> env.observation_type = FastKinematicObservation(env, **kinematics_config)
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.common.observation import KinematicObservation

__all__ = ["FastKinematicObservation"]

_FEATURES = ("presence", "x", "y", "vx", "vy")


class FastKinematicObservation(KinematicObservation):
    """KinematicObservation for the presence/x/y/vx/vy features, computed with numpy."""

    def _fast(self) -> bool:
        road = self.env.road
        return (bool(road) and not road.objects and bool(self.features_range)
                and "presence" not in self.features_range and all(f in _FEATURES for f in self.features))

    def _row(self, vehicle, origin: dict | None) -> list[float]:
        velocity = vehicle.velocity
        d = {"presence": 1, "x": vehicle.position[0], "y": vehicle.position[1], "vx": velocity[0], "vy": velocity[1]}
        if origin:
            for key in ("x", "y", "vx", "vy"):
                d[key] -= origin[key]
        return [d[f] for f in self.features]

    def observe(self) -> np.ndarray:
        if not self._fast():
            return super().observe()
        ego = self.observer_vehicle
        close = self.env.road.close_objects_to(ego, self.env.PERCEPTION_DISTANCE, count=self.vehicles_count - 1,
                                               see_behind=self.see_behind, sort=self.order == "sorted",
                                               vehicles_only=not self.include_obstacles)
        rows = [self._row(ego, None)]
        if close:
            origin = None
            if not self.absolute:
                velocity = ego.velocity
                origin = {"x": ego.position[0], "y": ego.position[1], "vx": velocity[0], "vy": velocity[1]}
            rows += [self._row(v, origin) for v in close[-self.vehicles_count + 1:]]
        obs = np.array(rows, dtype=np.float64)
        if self.normalize:
            for feature, f_range in self.features_range.items():
                for j in [i for i, f in enumerate(self.features) if f == feature]:
                    column = utils.lmap(obs[:, j], [f_range[0], f_range[1]], [-1, 1])
                    obs[:, j] = np.clip(column, -1, 1) if self.clip else column
        if obs.shape[0] < self.vehicles_count:
            obs = np.concatenate([obs, np.zeros((self.vehicles_count - obs.shape[0], len(self.features)))])
        if self.order == "shuffled":
            self.env.np_random.shuffle(obs[1:])
        return obs.astype(self.space().dtype)
