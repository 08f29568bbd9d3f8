"""The monitor given crafted arrays: it decodes no array, so a rollout or weights message whose arrays numpy cannot
take is counted as what it is, garbage as undecodable, and nothing raises."""

import numpy as np

from lanebus.common.bus import keys, wire
from lanebus.deploy.observe.monitor import MonitorState
from tests.helpers import crafted_arrays

RUN = "crafted"


def _crafted_rollout(array: dict) -> bytes:
    return wire.encode(wire.Rollout(actor_id=0, actor_epoch=1, observations=wire.Array(**array),
                                    rewards=wire.from_numpy(np.ones(1, np.float32))))


def test_the_monitor_counts_crafted_rollouts_and_weights_and_never_raises():
    state = MonitorState()
    for array in crafted_arrays().values():
        state.on_sample(keys.rollout(RUN, 0), _crafted_rollout(array))
        state.on_sample(keys.weights(RUN), wire.encode(wire.Weights(
            version=1, tensors=[wire.Tensor(name="w", array=wire.Array(**array))])))
    state.on_sample(keys.rollout(RUN, 0), b"\xff\xfe garbage")
    run = state.runs[RUN]
    assert run.messages["rollout"] == len(crafted_arrays()) + 1 and run.messages["weights"] == len(crafted_arrays())
    assert dict(state.drops.counts) == {"undecodable": 1}

