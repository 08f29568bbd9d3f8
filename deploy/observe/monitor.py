"""``lanebus monitor``'s model: what a run looks like, built only from the messages it puts on the bus.

This module is the model's one import point (the view, the Foxglove bridge, the command line and the tests
import from here); its parts live beside it:

    monitor_model    :class:`RunView` (one run) and :class:`Process` (one role and id in it)
    monitor_state    :class:`MonitorState`: every run heard, fed sample by sample, and which one is shown
    monitor_decode   what each kind of message (Metrics, Rollout, Fitness, Control, ...) changes in a run
    monitor_feed     :class:`MonitorConfig`, :func:`monitor_credential` and :class:`MonitorFeed`, the bus side

:class:`MonitorState` is fed raw samples (``on_sample(key, payload)``: it decodes them itself), decoded
messages (``on_message(key, msg)``) and liveliness events (``on_alive(key, alive)``), and keeps, per run
(:class:`RunView`) and per process (:class:`Process`, one per role and id): whether its liveliness token is
there and since when, how often it left and came back, its newest metrics, windowed rates, a running mean of
the last ``window`` episode returns and crashes, its rollouts' policy version and process epochs
(``Rollout.actor_epoch``), and for the run the messages and bytes per family, the learner's FINISHED, a STOP,
and the curve of episode return against the run's env steps. It does no I/O and needs no terminal
(``deploy/observe/monitor_view.py`` draws it); a message that does not decode, sits on a key that is not a lanebus
key, or does not agree with its key is counted by kind (``dropped``) and never used.

:class:`MonitorFeed` is the monitor's only contact with the bus: a Zenoh session that declares no liveliness
token, no publisher and no queryable, under an observer's Zenoh id (common/bus/observers.py: a monitor that falls
behind loses its own copies and never holds up the run), presenting the run's read-only monitor user (or nothing), with one
subscriber on ``lanebus/*/**`` and one liveliness subscriber on ``lanebus/*/alive/**`` (one run's, with
``--run``). A replay (``lanebus replay``) publishes archived bytes on the same keys, so the monitor shows it as
it showed the live run, minus the liveliness tokens, which are not archived.

    state = MonitorState()
    state.on_alive("lanebus/demo/alive/actor/0", True)
    state.on_sample("lanebus/demo/metrics/actor/0", payload)
    state.current().actors()[0].mean_return
"""

from __future__ import annotations

from lanebus.deploy.observe.monitor_decode import DECODED as DECODED
from lanebus.deploy.observe.monitor_decode import MAX_CURVE as MAX_CURVE
from lanebus.deploy.observe.monitor_feed import (
    RETRY_S,
    MonitorConfig,
    MonitorFeed,
    monitor_config,
    monitor_credential,
)
from lanebus.deploy.observe.monitor_feed import check_run_flag as check_run_flag
from lanebus.deploy.observe.monitor_model import MAX_PROCESSES as MAX_PROCESSES
from lanebus.deploy.observe.monitor_model import QUIET_S, Process, RunView
from lanebus.deploy.observe.monitor_model import RATE_WINDOW_S as RATE_WINDOW_S
from lanebus.deploy.observe.monitor_state import INITIAL_S as INITIAL_S
from lanebus.deploy.observe.monitor_state import MAX_RUNS as MAX_RUNS
from lanebus.deploy.observe.monitor_state import MonitorState

__all__ = ["MonitorConfig", "MonitorState", "RunView", "Process", "MonitorFeed", "monitor_config", "RETRY_S",
           "monitor_credential", "QUIET_S"]
