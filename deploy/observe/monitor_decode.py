"""How the monitor takes in each kind of message: what a Metrics, Rollout, Fitness, Control, Generation or
Credit message changes in its run's :class:`~lanebus.deploy.observe.monitor_model.RunView`.

:func:`take_sample` decodes a raw payload (or checks a decoded message's type) for the families in
DECODED and hands it to the function for its family; the others (weights: ~0.3 MB each) are only counted,
by the caller. A message that does not agree with its key raises WireError, which the caller counts by
kind and never uses.

    take_sample(view, key, keys.family(key), keys.message_type(key), payload, None, now)
"""

from __future__ import annotations

import math

from lanebus.common.bus import keys, wire
from lanebus.deploy.observe.monitor_model import RunView

__all__ = ["DECODED", "MAX_CURVE", "take_sample", "take", "take_metrics"]

MAX_CURVE = 4096      # points of the return curve; past it every other point goes
# the families the monitor decodes; the others (weights: ~0.3 MB each) are only counted
DECODED = frozenset({"metrics", "rollout", "fitness", "status", "control", "generation", "credit"})


def take_sample(view: RunView, key: str, family: str, type_name: str, payload: bytes | None, msg,
                now: float) -> None:
    """``msg``, or ``payload`` decoded as ``type_name``, taken into ``view`` if the monitor uses ``family``;
    WireError if it does not decode, is not a ``type_name`` or does not agree with ``key``."""
    if family not in DECODED:
        return
    if msg is None:
        msg = wire.decode(type_name, payload)
    elif type(msg).DESCRIPTOR.name != type_name:
        raise wire.WireError("wrong_type", f"a {type(msg).DESCRIPTOR.name} on {key}")
    take(view, key, family, msg, now)


def take(view: RunView, key: str, family: str, msg, now: float) -> None:
    """A decoded message of ``family`` on ``key``, into ``view``."""
    if family == "metrics":
        take_metrics(view, key, msg, now)
    elif family in ("rollout", "fitness"):
        _take_piece(view, key, family, msg, now)
    elif family == "status":
        if msg.command == wire.Control.FINISHED:
            view.finished = msg.reason or "FINISHED"
    elif family == "control":
        if msg.command == wire.Control.STOP:
            view.stopped = f"{msg.role or 'all'}: {msg.reason}" if msg.reason else (msg.role or "all")
    elif family == "generation":
        view.generation = int(msg.generation)
    elif family == "credit":
        view.credit = (int(msg.insert_limit), int(msg.inserted))


def _take_piece(view: RunView, key: str, family: str, msg, now: float) -> None:
    """An actor's Rollout or Fitness: counted for it; a rollout's epoch and policy version kept."""
    ident = keys.key_actor_id(key)
    if ident is None or ident != msg.actor_id:
        raise wire.WireError("actor_mismatch", f"actor {msg.actor_id}'s {family} on {key}")
    p = view.process("actor", ident)
    p.heard_at, p.messages = now, p.messages + 1
    if family == "fitness":
        p.fitness += 1
        return
    p.rollouts += 1
    epoch = int(msg.actor_epoch)
    if epoch and epoch not in p.epochs:  # a late piece of an earlier process is not a restart
        p.epochs.append(epoch)
    if not p.epochs or epoch == p.epochs[-1]:
        p.rollout_version = int(msg.policy_version)


def take_metrics(view: RunView, key: str, msg, now: float) -> None:
    """A role's Metrics: its newest values, rates, restarts seen in its counters, and an episode's return."""
    role, ident = keys.metrics_source(key)
    if msg.role != role or msg.id != ident:
        raise wire.WireError("role_mismatch", f"metrics of {msg.role}/{msg.id} published on {key}")
    values = {k: float(v) for k, v in msg.values.items() if math.isfinite(v)}  # NaN: not measured yet
    p = view.process(role, ident)
    p.heard_at, p.messages, p.has_metrics = now, p.messages + 1, True
    before, after = p.values.get("actor/env_steps"), values.get("actor/env_steps")
    if before is not None and after is not None and after < before:  # a new process under this id
        p.counter_resets += 1
        p.steps_base += before
        p.episodes_base += p.values.get("actor/episodes", 0.0)
    p.values = values
    t = float(msg.wall_time) if msg.wall_time else now
    if "actor/env_steps" in values:
        p.steps.add(t, p.env_steps)
    if "learner/updates" in values:
        p.updates.add(t, values["learner/updates"])
    if values.get(f"{role}/final"):
        p.final = True
    ret = values.get("charts/episodic_return")
    if ret is not None:
        _take_episode(view, p, ret, values.get("charts/crashed"))


def _take_episode(view: RunView, p, ret: float, crashed: float | None) -> None:
    """One episode's return (and crash) into its process's and its run's running means, and the curve."""
    p.returns.append(ret)
    view.returns.append(ret)
    p.episodes_seen += 1
    view.episodes += 1
    if crashed is not None:
        p.crashes.append(crashed)
        view.crashes.append(crashed)
    view.curve.append((view.env_steps, ret))
    if len(view.curve) > MAX_CURVE:
        view.curve[:] = view.curve[::2]
