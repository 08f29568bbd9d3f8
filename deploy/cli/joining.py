"""A role started by hand joining a run: actor, learner and record without --config fetch the run's config
(and an actor without --id a free id) from the run's coordinator, and are refused before they start where
the router would silently drop what they publish."""

from __future__ import annotations

import argparse
import sys

from lanebus.common.bus import keys
from lanebus.common.config import BusConfig, HostConfig, RunConfig
from lanebus.common.config.options import from_dict, overrides_from_args

__all__ = ["JOINING_ROLES", "JoinFailed", "join_coordinator", "refuse_read_only_session"]

JOINING_ROLES = ("actor", "learner", "record")  # without --config they fetch it from the run's coordinator


class JoinFailed(RuntimeError):
    """No coordinator answered for the run, or it had no actor id left (exit code 1)."""


def join_coordinator(args: argparse.Namespace, host: HostConfig) -> None:
    """actor, learner, record: without --config, the run's config from its coordinator (``args.fetched``); an
    actor without --id also gets a free id from it. JoinFailed if that fails."""
    from lanebus.deploy.launch.coordinator import JoinRefused, NoCoordinator, join_run

    wants_id = args.role == "actor" and args.id is None
    if args.config and not wants_id:
        return
    overrides = overrides_from_args(args)
    bus, run = from_dict(BusConfig, overrides.get("bus", {})), overrides.get("run", RunConfig().run)
    keys.validate_run_name(run)  # named here, not as a coordinator that cannot be found
    if not args.config:
        refuse_read_only_session(args.role, bus)  # before an id is handed out to a process that cannot use it
    try:
        data, ident = join_run(bus, run, host.wait_s, actor=wants_id, who=f"lanebus {args.role}")
    except (NoCoordinator, JoinRefused) as exc:
        raise JoinFailed(str(exc)) from None
    if not args.config:
        data.pop("bus", None)  # how this host reaches the router is its own: its flags and defaults
        args.fetched = data
    if ident is not None:
        args.id = ident
    print(f"lanebus {args.role}: joined run {run} at {bus.connect}"
          + (f" as actor {args.id}" if args.role == "actor" else "")
          + ("" if args.config else " (config from its coordinator)"), file=sys.stderr, flush=True)


def refuse_read_only_session(role: str, bus: BusConfig) -> None:
    """A role started by hand against `train`'s own router would present the run's read-only monitor user (all
    this host has): the router would drop everything it published, silently. JoinFailed saying so instead."""
    from lanebus.common.bus.credentials import RunCredentials

    if not bus.auth or bus.config_file:
        return
    monitor = RunCredentials.find_monitor(bus.connect)
    if monitor is not None and RunCredentials.find(bus.connect) == monitor[0]:
        raise JoinFailed(f"the router at {bus.connect} is the one `lanebus train` embeds for run {monitor[1]}: it "
                         "admits the roles train starts and, from here, read-only tools only; for roles such as "
                         f"`lanebus {role}` started by hand run `lanebus router` and `lanebus train --bus.connect` "
                         "(docs/multi-host.md)")
