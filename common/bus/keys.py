"""Every Zenoh key expression of lanebus, and the message type each one carries.

No other module writes a key string. A run's keys all live under
``lanebus/<run>/``, so ``lanebus/<run>/**`` is everything a run said.

    >>> rollout("demo", 3)
    'lanebus/demo/rollout/3'
    >>> message_type("lanebus/demo/metrics/actor/0")
    'Metrics'
"""

from __future__ import annotations

import re

__all__ = [
    "ROOT", "run_prefix", "everything", "rollout", "rollouts", "weights", "metrics",
    "all_metrics", "credit", "control", "status", "generation", "fitness", "all_fitness", "alive", "all_alive", "message_type", "alive_role",
    "validate_run_name", "FAMILIES", "family", "with_run", "every_run", "every_run_alive", "run_of",
    "metrics_source", "is_metrics", "is_concrete", "role_metrics", "role_alive", "run_config", "join",
]

ROOT = "lanebus"
_RUN_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")

# The second path segment under the run names the message type.
_TYPE_OF_SEGMENT = {
    "rollout": "Rollout",
    "weights": "Weights",
    "metrics": "Metrics",
    "credit": "Credit",
    "control": "Control",
    "status": "Control",
    "generation": "Generation",
    "fitness": "Fitness",
}


def validate_run_name(run: str) -> str:
    """Return ``run`` if it can be a key segment, else raise ValueError naming the rule."""
    if not _RUN_NAME.match(run):
        raise ValueError(
            f"run name {run!r} must be non-empty and use only letters, digits, '_', '.', '-'"
        )
    return run


def run_prefix(run: str) -> str:
    return f"{ROOT}/{validate_run_name(run)}"


def everything(run: str) -> str:
    """Every message of a run (what the recorder and the monitor subscribe to)."""
    return f"{run_prefix(run)}/**"


def every_run() -> str:
    """Every message of every run on the bus (``lanebus monitor`` follows whichever run is there)."""
    return f"{ROOT}/*/**"


def every_run_alive() -> str:
    """The liveliness tokens of every run."""
    return f"{ROOT}/*/alive/**"


def run_of(key: str) -> str:
    """The run segment of a lanebus data or liveliness key; ValueError if it has none or it is not a run name."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"not a lanebus key: {key!r}")
    return validate_run_name(parts[1])


def rollout(run: str, actor_id: int) -> str:
    return f"{run_prefix(run)}/rollout/{int(actor_id)}"


def rollouts(run: str) -> str:
    return f"{run_prefix(run)}/rollout/*"


def weights(run: str) -> str:
    """Weights broadcasts; the learner's queryable answers on the same key."""
    return f"{run_prefix(run)}/weights"


def metrics(run: str, role: str, ident: int) -> str:
    return f"{run_prefix(run)}/metrics/{role}/{int(ident)}"


def metrics_source(key: str) -> tuple[str, int]:
    """(role, id) of a key made by :func:`metrics`; ValueError for any other key."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "metrics" or not parts[4].isdigit() or not parts[3]:
        raise ValueError(f"not a lanebus metrics key: {key!r}")
    return parts[3], int(parts[4])


def is_metrics(key: str, run: str | None = None) -> bool:
    """Whether ``key`` is a metrics key made by :func:`metrics` (of run ``run``, if given: None or "" is any run), not its rejected
    channel's."""
    parts = str(key).split("/")
    return (len(parts) == 5 and parts[0] == ROOT and parts[2] == "metrics" and parts[3] != "" and parts[4].isdigit()
            and (not run or parts[1] == run))


def all_metrics(run: str) -> str:
    return f"{run_prefix(run)}/metrics/**"


def role_metrics(run: str, role: str) -> str:
    """Every metrics key of one role (``metrics/<role>/**``): only that role may publish there."""
    return f"{run_prefix(run)}/metrics/{role}/**"


def credit(run: str) -> str:
    return f"{run_prefix(run)}/credit"


def control(run: str) -> str:
    return f"{run_prefix(run)}/control"


def status(run: str) -> str:
    """The learner's FINISHED (a Control): on its own key, since only the launcher may publish on control."""
    return f"{run_prefix(run)}/status"


def run_config(run: str) -> str:
    """The coordinator's queryable (``lanebus train``): the reply is the run's config.json, as JSON text.
    Roles started by hand on any host fetch their config here; only the coordinator declares it."""
    return f"{run_prefix(run)}/config"


def join(run: str) -> str:
    """The coordinator's queryable that hands out a free actor id: the reply is JSON, ``{"actor_id": K}``
    or ``{"refused": "why"}`` when every id the run accepts is taken."""
    return f"{run_prefix(run)}/join"


def generation(run: str) -> str:
    """Gradient-free search: the learner's generation announcements (seeds and scalars)."""
    return f"{run_prefix(run)}/generation"


def fitness(run: str, actor_id: int) -> str:
    return f"{run_prefix(run)}/fitness/{int(actor_id)}"


def all_fitness(run: str) -> str:
    return f"{run_prefix(run)}/fitness/*"


def alive(run: str, role: str, ident: int) -> str:
    """A liveliness token key: held by a process for as long as it lives.

    Liveliness tokens live apart from data: a plain subscriber on the run never sees them.
    """
    return f"{run_prefix(run)}/alive/{role}/{int(ident)}"


def role_alive(run: str, role: str) -> str:
    """Every liveliness token key of one role (``alive/<role>/**``)."""
    return f"{run_prefix(run)}/alive/{role}/**"


def all_alive(run: str) -> str:
    return f"{run_prefix(run)}/alive/**"


def alive_role(key: str) -> tuple[str, int]:
    """(role, id) of a liveliness key made by :func:`alive`."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "alive":
        raise ValueError(f"not a lanebus liveliness key: {key!r}")
    return parts[3], int(parts[4])


def message_type(key: str) -> str:
    """Name of the protobuf message carried on ``key``; ValueError if it is not a lanebus key."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT or parts[2] not in _TYPE_OF_SEGMENT:
        raise ValueError(f"not a lanebus data key: {key!r}")
    return _TYPE_OF_SEGMENT[parts[2]]


# The channel families: the segment after the run (``lanebus replay --topics`` picks among them).
FAMILIES = tuple(_TYPE_OF_SEGMENT)


def family(key: str) -> str:
    """The family segment of a data key or of a rejected channel ('lanebus/r/rollout/3' and
    'lanebus/r/rollout#rejected' -> 'rollout'); ValueError if it has none."""
    parts = str(key).removesuffix(REJECTED_SUFFIX).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"not a lanebus key: {key!r}")
    return parts[2]


def with_run(key: str, run: str) -> str:
    """``key`` under another run: ('lanebus/a/rollout/3', 'b') -> 'lanebus/b/rollout/3'."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"not a lanebus key: {key!r}")
    return "/".join([ROOT, validate_run_name(run), *parts[2:]])


REJECTED_SUFFIX = "#rejected"


def rejected_channel(key: str) -> str:
    """The archive channel (not a bus key) for payloads on ``key`` that were refused: raw bytes, no schema,
    one channel per message family (``lanebus/<run>/rollout#rejected``), so a flood of made-up ids or
    keys cannot make an archive of thousands of channels."""
    parts = str(key).split("/")
    family = "/".join(parts[:3]) if len(parts) >= 3 and parts[0] == ROOT else f"{ROOT}/unknown"
    return family + REJECTED_SUFFIX


def is_concrete(key: str) -> bool:
    """True for a key with no wildcard (``*``, ``**``, ``$*``): every key lanebus publishes on is one.

    >>> is_concrete("lanebus/demo/weights"), is_concrete("lanebus/demo/*")
    (True, False)
    """
    return "*" not in str(key)


def key_actor_id(key: str) -> int | None:
    """The actor id at the end of a rollout or fitness key, else None."""
    parts = str(key).split("/")
    if len(parts) == 4 and parts[2] in ("rollout", "fitness") and parts[3].isdigit():
        return int(parts[3])
    return None
