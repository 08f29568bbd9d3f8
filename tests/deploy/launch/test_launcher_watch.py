"""The launcher does arithmetic on the metrics it watches: a huge value or a message whose key and role
disagree is refused (a WireError the Bus counts), never kept; NaN or inf ("not measured yet") is left out."""

import pytest

from lanebus.common.bus import wire
from lanebus.deploy.launch.supervision import _Watch


def test_the_launcher_keeps_only_metrics_it_can_use():
    watch = _Watch()
    watch.on_metrics("lanebus/r/metrics/learner/0", wire.Metrics(role="learner", id=0, values={"learner/env_steps": 5.0}))
    assert watch.learner == {"learner/env_steps": 5.0}
    for key, msg, kind in [
        ("lanebus/r/metrics/learner/0", wire.Metrics(role="learner", id=0, values={"learner/updates": 1e17}),
         "too_large"),
        ("lanebus/r/metrics/learner/0", wire.Metrics(role="learner", id=0, values={"learner/updates": -1e300}),
         "too_large"),
        ("lanebus/r/metrics/actor/3", wire.Metrics(role="learner", id=0, values={}), "role_mismatch"),
    ]:
        with pytest.raises(wire.WireError) as err:
            watch.on_metrics(key, msg)
        assert err.value.kind == kind
    assert watch.learner == {"learner/env_steps": 5.0} and watch.others == {}


def test_nan_means_not_measured_yet_and_is_left_out():
    """A learner publishes NaN before its first episode: kept without that key, not refused (and no warning)."""
    watch = _Watch()
    watch.on_metrics("lanebus/r/metrics/learner/0",
                     wire.Metrics(role="learner", id=0, values={"learner/env_steps": 7.0, "learner/mean_return": float("nan"),
                                                           "select/best_score": float("-inf")}))
    assert watch.learner == {"learner/env_steps": 7.0}
