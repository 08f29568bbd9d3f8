"""Frozen dataclass configs <-> TOML files and command-line flags.

A config is a frozen dataclass whose fields carry a one-line ``help`` in their
metadata (see :func:`option`); nested dataclasses are TOML tables and dotted
flags (``--dqn.lr 1e-3``). Precedence: defaults < TOML file < flags.

    >>> @dataclass(frozen=True)
    ... class Demo:
    ...     lr: float = option(1e-3, "learning rate")
    >>> from_dict(Demo, {"lr": 0.5}).lr
    0.5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tomllib
import typing
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

__all__ = ["ConfigError", "option", "check_ranges", "flag_name", "from_dict", "to_dict", "load_toml", "add_arguments",
           "overrides_from_args", "merge", "dumps_json"]


class ConfigError(ValueError):
    """A config key or value that is not valid; the message names it and the valid choices."""


def option(default: Any, help: str, choices: typing.Sequence[Any] | None = None, flag: str | None = None,
           at_least: float | None = None, above: float | None = None, at_most: float | None = None):
    """A config field with its help text, optional allowed values, an optional short flag, and the
    range a number must lie in (``at_least`` <= x, ``above`` < x, x <= ``at_most``; checked by
    :func:`check_ranges`, shown in ``--help``)."""
    bounds = [f">= {at_least:g}" if at_least is not None else "", f"> {above:g}" if above is not None else "",
              f"<= {at_most:g}" if at_most is not None else ""]
    meta = {"help": help, "choices": tuple(choices) if choices else None, "flag": flag,
            "at_least": at_least, "above": above, "at_most": at_most, "range": " and ".join(b for b in bounds if b)}
    if isinstance(default, (list, dict, set)):
        raise TypeError("use a tuple default for sequences: configs are frozen")
    if is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def flag_name(path: str) -> str:
    """The command-line flag of a dotted config path: 'dqn.batch_size' -> '--dqn.batch-size'."""
    return "--" + path.replace("_", "-")


def _in_range(value, meta) -> bool:
    if value != value:  # NaN is in no range
        return False
    return not ((meta["at_least"] is not None and value < meta["at_least"])
                or (meta["above"] is not None and value <= meta["above"])
                or (meta["at_most"] is not None and value > meta["at_most"]))


def check_ranges(config, where: str = "") -> None:
    """ConfigError naming the first field (nested ones included) whose number is outside its range."""
    for f in fields(config):
        value, path = getattr(config, f.name), f"{where}{f.name}"
        if is_dataclass(value):
            check_ranges(value, path + ".")
        elif f.metadata.get("range") and isinstance(value, (int, float)) and not isinstance(value, bool):
            if not _in_range(value, f.metadata):
                raise ConfigError(f"{flag_name(path)} {value!r} is out of range: it must be {f.metadata['range']}")
        elif f.metadata.get("range") and isinstance(value, tuple):  # a list of numbers: the range is each one's
            for item in value:
                if not _in_range(item, f.metadata):
                    raise ConfigError(f"{flag_name(path)} {' '.join(map(str, value))}: {item!r} is out of range: "
                                      f"each must be {f.metadata['range']}")


def _hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(value: Any, hint: Any, where: str, allow_inf: bool = False) -> Any:
    """``value`` as ``hint`` (ConfigError saying what was expected); NaN is never a float option's value, and
    inf only where ``allow_inf`` (an option whose default is inf, such as replay's --end)."""
    origin = typing.get_origin(hint)
    if hint is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "false", "0", "no"):
            return value.lower() in ("true", "1", "yes")
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if hint in (int, float, str):
        if hint is not str and isinstance(value, bool):  # TOML's `steps = true` would read as 1
            raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
        if hint is int and isinstance(value, float) and not value.is_integer():
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        try:
            out = hint(value)
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}") from None
        if hint is float and not math.isfinite(out) and not (allow_inf and math.isinf(out)):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return out
    if origin is tuple:
        (item, *_rest) = typing.get_args(hint)
        if isinstance(value, str):
            value = [value]
        if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):  # "256,256" or 256 256
            value = [v for part in value for v in part.replace(",", " ").split()]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        return tuple(_coerce(v, item, where) for v in value)
    return value


def from_dict(cls, data: dict[str, Any], where: str = ""):
    """Build ``cls`` from a nested dict, checking every key and value."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a table, got {data!r}")
    hints = _hints(cls)
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"unknown config key {where + unknown[0]!r}; valid keys here: {sorted(known)}")
    kwargs = {}
    for name, value in data.items():
        f, hint, path = known[name], hints[name], f"{where}{name}"
        if is_dataclass(hint):
            kwargs[name] = from_dict(hint, value, path + ".")
            continue
        try:  # named by its flag, as range errors are, with the range where there is one
            value = _coerce(value, hint, flag_name(path),
                            allow_inf=isinstance(f.default, float) and math.isinf(f.default))
        except ConfigError as exc:
            raise ConfigError(f"{exc}; it must be {f.metadata['range']}" if f.metadata.get("range") else str(exc)) \
                from None
        choices = f.metadata.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{path}={value!r} is not valid; choose one of {list(choices)}")
        kwargs[name] = value
    return cls(**kwargs)


def to_dict(config) -> dict[str, Any]:
    out = {}
    for f in fields(config):
        v = getattr(config, f.name)
        out[f.name] = to_dict(v) if is_dataclass(v) else (list(v) if isinstance(v, tuple) else v)
    return out


def merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for k, v in override.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {exc}") from None


def _walk(cls, prefix=""):
    hints = _hints(cls)
    for f in fields(cls):
        hint = hints[f.name]
        if is_dataclass(hint):
            yield from _walk(hint, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", f, hint


def add_arguments(parser: argparse.ArgumentParser, cls, defaults=None, prefix: str = "cfg:",
                  only: typing.Collection[str] | None = None) -> None:
    """One flag per leaf field of ``cls``, with its help, type and choices; default: unset.

    ``prefix`` tells this config's flags apart from another's on the same parser (read them back with
    :func:`overrides_from_args` and the same prefix); ``only``: just these fields."""
    defaults = defaults if defaults is not None else cls()
    groups: dict[str, argparse._ArgumentGroup] = {}
    for path, f, hint in _walk(cls):
        if only is not None and path not in only:
            continue
        section = path.rpartition(".")[0]
        group = groups.setdefault(section, parser.add_argument_group(section or "run") if section else parser)
        value = defaults
        for part in path.split("."):
            value = getattr(value, part)
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else value
        names = [flag_name(path)]
        if f.metadata.get("flag"):
            names.insert(0, f.metadata["flag"])
        kwargs: dict[str, Any] = dict(dest=prefix + path, default=argparse.SUPPRESS,
                                      help=f"{f.metadata.get('help', '')} (default: {shown}"
                                           + (f"; {f.metadata['range']})" if f.metadata.get("range") else ")"))
        if f.metadata.get("choices"):
            kwargs["choices"] = f.metadata["choices"]
        if typing.get_origin(hint) is tuple:
            kwargs["nargs"] = "+"
            kwargs["metavar"] = typing.get_args(hint)[0].__name__.upper()
        elif hint is bool:
            kwargs["metavar"] = "true|false"
        else:
            kwargs["metavar"] = hint.__name__.upper()
        group.add_argument(*names, **kwargs)


def overrides_from_args(args: argparse.Namespace, prefix: str = "cfg:") -> dict[str, Any]:
    """The nested dict of config flags the user actually gave (those added with ``prefix``)."""
    out: dict[str, Any] = {}
    for dest, value in vars(args).items():
        if not dest.startswith(prefix):
            continue
        node = out
        *parents, leaf = dest[len(prefix):].split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def dumps_json(config) -> str:
    return json.dumps(to_dict(config), indent=2, sort_keys=True)
