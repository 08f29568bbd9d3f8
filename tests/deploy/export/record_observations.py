"""Writes tests/data/lane_switch_observations.npz: 1,000 observations of lane switching's default task (the
kinematics observation) and the env's action masks at each, from a uniform random policy's episodes. The export
tests run graphs on them; recording them there would cost those tests most of their time.

    python -m tests.deploy.export.record_observations
"""

from __future__ import annotations

import numpy as np

from lanebus.common.config import EnvConfig
from lanebus.common.envs.factory import make_env
from lanebus.deploy.export.onnx_policy import record_observations
from tests.helpers import ROOT

PATH = ROOT / "tests" / "data" / "lane_switch_observations.npz"
STEPS, SEED = 1000, 0


def main() -> None:
    env = make_env(EnvConfig())
    observations, masks = record_observations(env, STEPS, seed=SEED)
    env.close()
    np.savez_compressed(PATH, observations=observations, masks=masks)
    print(f"wrote {PATH.relative_to(ROOT)}: observations {observations.shape}, masks {masks.shape}")


if __name__ == "__main__":
    main()
