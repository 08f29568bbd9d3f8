"""`lanebus monitor`'s model from hand-made wire messages, no bus and no terminal: a role appearing, leaving
and coming back; restarts from tokens, actor epochs and counters; the running mean of the last 20 episodes;
rejected counts by reason; malformed messages counted and dropped; which run is shown; a frame drawn."""

import math

from rich.console import Console

from lanebus.common.bus import keys, wire
from lanebus.common.bus.credentials import ROLE_CREDENTIALS_ENV, RunCredentials
from lanebus.common.config import BusConfig
from lanebus.deploy.observe.monitor import QUIET_S, MonitorState, monitor_credential
from lanebus.deploy.observe.monitor_view import plot_curve, render

RUN = "mon"


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _state(**kw):
    clock = Clock()
    return MonitorState(clock=clock, **kw), clock


def _metrics(state, role, ident, values, wall=1000.0, run=RUN, now=None):
    state.on_message(keys.metrics(run, role, ident), wire.Metrics(role=role, id=ident, wall_time=wall, values=values),
                     now=now)


def _rollout(state, actor, epoch, version=0, run=RUN):
    state.on_sample(keys.rollout(run, actor), wire.encode(wire.Rollout(actor_id=actor, actor_epoch=epoch,
                                                                        policy_version=version)))


def test_a_role_appearing_leaving_and_coming_back():
    state, clock = _state()
    state.on_alive(keys.alive(RUN, "launcher", 0), True)  # there when the monitor started
    clock.t += 5
    state.on_alive(keys.alive(RUN, "actor", 0), True)
    run = state.current()
    actor, launcher = run.processes[("actor", 0)], run.processes[("launcher", 0)]
    assert launcher.alive and launcher.before_monitor and not actor.before_monitor
    assert actor.alive and actor.since == 105.0 and actor.restarts == 0
    clock.t += 3
    state.on_alive(keys.alive(RUN, "actor", 0), False)
    assert not actor.alive and actor.left_at == 108.0 and actor.restarts == 0
    clock.t += 2
    state.on_alive(keys.alive(RUN, "actor", 0), True)
    assert actor.alive and actor.since == 110.0 and actor.comebacks == 1 and actor.restarts == 1
    assert [p.name for p in run.shown_processes()] == ["launcher/0", "actor/0"]
    state.session_closed()  # the monitor's own session went (a new run's credentials): nothing known up
    assert not actor.alive and not launcher.alive
    state.on_alive(keys.alive(RUN, "actor", 0), True)  # still there, seen by the next session: no restart
    assert actor.alive and actor.restarts == 1


def test_restarts_from_actor_epochs_and_counters_without_tokens():
    """A replayed archive has no tokens: a new process under an id shows as a new Rollout.actor_epoch and as
    its counters starting from 0 again; the same restart counts once, and env steps add up across processes."""
    state, clock = _state()
    _rollout(state, 1, epoch=111)
    _metrics(state, "actor", 1, {"actor/env_steps": 500.0, "actor/episodes": 4.0}, wall=1000.0)
    _rollout(state, 1, epoch=111)
    _rollout(state, 1, epoch=222, version=7)  # the restarted process
    _rollout(state, 1, epoch=111)  # a late piece of the old one is no new restart
    _metrics(state, "actor", 1, {"actor/env_steps": 30.0, "actor/episodes": 1.0}, wall=1010.0)
    actor = state.current().processes[("actor", 1)]
    assert actor.epochs == [111, 222] and actor.counter_resets == 1 and actor.restarts == 1
    assert actor.env_steps == 530.0 and actor.episodes == 5.0 and actor.rollout_version == 7
    assert actor.rollouts == 4 and not actor.token_seen and actor.has_metrics
    # the learner says how often it was restarted itself
    _metrics(state, "learner", 0, {"learner/restarts": 2.0, "learner/updates": 10.0})
    assert state.current().processes[("learner", 0)].restarts == 2


def test_running_mean_of_the_last_20_episodes_and_rates():
    state, clock = _state()
    for i in range(25):
        clock.t += 1
        values = {"actor/env_steps": 100.0 * (i + 1), "actor/episodes": float(i + 1),
                  "charts/episodic_return": float(i), "charts/crashed": float(i % 4 == 0)}
        _metrics(state, "actor", 0, values, wall=1000.0 + i)
        _metrics(state, "actor", 0, {"actor/env_steps": 100.0 * (i + 1) + 50}, wall=1000.5 + i)  # a tick: no episode
    run = state.current()
    actor = run.processes[("actor", 0)]
    assert actor.episodes_seen == 25 and run.episodes == 25
    assert actor.mean_return == sum(range(5, 25)) / 20  # 14.5: the last 20 only
    assert math.isclose(actor.crash_rate, sum(i % 4 == 0 for i in range(5, 25)) / 20)
    assert run.mean_return == actor.mean_return
    assert len(run.curve) == 25 and run.curve[-1] == (2500.0, 24.0)
    assert math.isclose(actor.steps_per_s, 100.0)  # 100 steps per second of the messages' wall time
    window = MonitorState(window=5, clock=clock)
    for r in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        _metrics(window, "actor", 0, {"charts/episodic_return": r})
    assert window.current().processes[("actor", 0)].mean_return == 4.0


def test_rejected_counts_by_reason_from_every_role():
    state, _ = _state()
    _metrics(state, "learner", 0, {"bus/dropped": 5.0, "bus/dropped/bad_action": 3.0, "bus/dropped/not_finite": 2.0})
    _metrics(state, "actor", 1, {"bus/dropped": 4.0, "bus/dropped/undecodable": 4.0})
    _metrics(state, "recorder", 0, {"bus/dropped": 1.0, "bus/dropped/unknown_key": 1.0, "bus/dropped/x": 0.0})
    assert state.current().rejected() == {"bad_action": {"learner/0": 3.0}, "not_finite": {"learner/0": 2.0},
                                          "undecodable": {"actor/1": 4.0}, "unknown_key": {"recorder/0": 1.0}}


def test_malformed_messages_are_counted_and_dropped_never_raised():
    state, _ = _state()
    _metrics(state, "actor", 0, {"actor/env_steps": 10.0})
    state.on_sample(keys.metrics(RUN, "actor", 0), b"\xff\xff\xff not protobuf")  # undecodable
    state.on_sample("lanebus/mon/nonsense/1", b"x")  # no such family
    state.on_sample("elsewhere/key", b"x")
    state.on_sample("lanebus/bad run!/metrics/actor/0", b"")  # not a run name
    state.on_message(keys.metrics(RUN, "actor", 0), wire.Metrics(role="learner", id=0))  # disagrees with its key
    state.on_message(keys.metrics(RUN, "actor", "0") + "/extra", wire.Metrics(role="actor", id=0))
    state.on_sample(keys.rollout(RUN, 3), wire.encode(wire.Rollout(actor_id=4)))  # another actor's key
    state.on_message(keys.rollout(RUN, 3), wire.Metrics())  # the wrong type for its key
    state.on_alive("lanebus/mon/alive/actor/notanumber", True)
    _metrics(state, "actor", 0, {"actor/env_steps": 20.0, "charts/episodic_return": float("nan")})  # NaN: left out
    assert dict(state.drops.counts) == {"undecodable": 1, "bad_key": 4, "role_mismatch": 1,
                                        "bad_key_or_value": 1, "actor_mismatch": 1, "wrong_type": 1}
    run = state.current()
    assert run.dropped == {"undecodable": 1, "role_mismatch": 1, "bad_key_or_value": 1, "actor_mismatch": 1,
                           "wrong_type": 1}
    actor = run.processes[("actor", 0)]
    assert actor.values == {"actor/env_steps": 20.0} and actor.episodes_seen == 0
    assert run.unconfirmed_actor_ids() == 0  # actor 3's key carried no valid rollout


def test_a_flood_of_made_up_ids_is_counted_not_kept():
    state, _ = _state()
    for i in range(300):
        _rollout(state, i, epoch=1)
    run = state.current()
    assert len(run.processes) == 256 and state.drops.counts["too_many_processes"] == 44
    assert run.actors() == [] and run.unconfirmed_actor_ids() == 256  # no metrics, no token: not shown


def test_follows_the_newest_run_and_keeps_the_last_state_of_an_ended_one():
    state, clock = _state()
    state.on_alive(keys.alive("old", "learner", 0), True)
    _metrics(state, "learner", 0, {"policy/version": 3.0}, run="old")
    assert state.current().name == "old" and state.current().phase(clock.t) == "running"
    clock.t += 5
    _metrics(state, "actor", 0, {"actor/env_steps": 1.0}, run="new")  # a replay: messages, no tokens
    assert state.current().name == "new"
    clock.t += 2
    _metrics(state, "learner", 0, {"policy/version": 4.0}, run="old")  # the older run speaking again: no switch
    assert state.current().name == "new"
    clock.t += QUIET_S + 1  # the replay went quiet; the old run's token is still up
    assert state.current().name == "old"
    assert state.runs["new"].phase(clock.t) == "ended"
    state.on_message(keys.status("old"), wire.Control(command=wire.Control.FINISHED, reason="budget reached"))
    assert state.current().phase(clock.t) == "finished"
    state.on_message(keys.control("old"), wire.Control(command=wire.Control.STOP, reason="done"))
    assert state.current().phase(clock.t) == "stopping"
    state.on_alive(keys.alive("old", "learner", 0), False)
    old = state.current()
    assert old.name == "old" and old.phase(clock.t) == "ended"  # the last run heard stays on screen
    assert old.processes[("learner", 0)].values == {"policy/version": 4.0}
    pinned, _ = _state(run="new")
    _metrics(pinned, "actor", 0, {"actor/env_steps": 1.0}, run="old")
    assert pinned.current() is None and pinned.other_runs == 1


def test_a_frame_has_every_panel():
    state, clock = _state()
    for role in ("launcher", "recorder", "learner"):
        state.on_alive(keys.alive(RUN, role, 0), True)
    for i in range(30):
        clock.t += 1
        for a in range(2):
            _metrics(state, "actor", a, {"actor/env_steps": 100.0 * i, "actor/episodes": float(i),
                                         "policy/version": float(i), "actor/epsilon": 0.5,
                                         "charts/episodic_return": float(i)}, wall=1000.0 + i)
        _metrics(state, "learner", 0, {"learner/updates": 50.0 * i, "losses/td_loss": 0.25, "replay/size": 200.0 * i,
                                       "policy/version": float(i + 2), "policy/lag_mean": 1.5,
                                       "bus/dropped/bad_action": 2.0}, wall=1000.0 + i)
        _metrics(state, "recorder", 0, {"recorder/messages": 10.0 * i, "recorder/bytes": 1e6,
                                        "recorder/seq_gaps": 0.0}, wall=1000.0 + i)
    assert state.current().newest_version() == 31.0  # actors' lag counts from the newest version reported
    console = Console(width=120, record=True)
    console.print(render(state, "tcp/127.0.0.1:7450", width=120))
    screen = console.export_text()
    for text in ("run mon (newest on the bus)", "running", "processes", "actors", "learner", "recorder",
                 "rejected messages", "bad_action", "episode return against env steps", "loss (td_loss)",
                 "0.2500", "1.0 MB", "5,800 env steps"):
        assert text in screen, text
    assert "█" in str(plot_curve([(0.0, 0.0), (10.0, 5.0)], width=10, height=2))
    empty = Console(width=80, record=True)
    empty.print(render(MonitorState(), "tcp/127.0.0.1:7450"))
    assert "waiting for a run" in empty.export_text()


def test_the_monitor_presents_the_read_only_user_only(tmp_path, monkeypatch):
    monkeypatch.setenv("LANEBUS_CREDENTIALS_DIR", str(tmp_path))
    endpoint = "tcp/127.0.0.1:7999"
    bus = BusConfig(connect=endpoint)
    assert monitor_credential(bus) == (BusConfig(connect=endpoint, auth=False), None)  # nothing: nobody's
    creds = RunCredentials.create(endpoint, "sealed")
    monkeypatch.setenv(ROLE_CREDENTIALS_ENV, str(creds.file("actor")))  # even in a role's environment
    assert monitor_credential(bus) == (bus, creds.monitor)
    assert monitor_credential(BusConfig(connect=endpoint, auth=False)) == (BusConfig(connect=endpoint, auth=False),
                                                                            None)


def test_names_from_the_bus_are_shown_as_text_never_as_markup():
    state, _ = _state()
    _metrics(state, "[red]x[bold", 0, {"bus/dropped/[/]": 1.0, "charts/episodic_return": 1.0})
    state.on_message(keys.status(RUN), wire.Control(command=wire.Control.FINISHED, reason="[/oops]"))
    console = Console(width=120, record=True)
    console.print(render(state, "tcp/127.0.0.1:7450", width=120))
    screen = console.export_text()
    assert "[red]x[bold/0" in screen and "[/oops]" in screen and "[/]" in screen
