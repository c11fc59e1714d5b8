"""The one way a value read from a user's file is checked: a key of a mapping, a vector of
numbers, an exact key set, or a whole options dataclass.  Every error is a ``ConfigError``
that names where the value came from (``where``: the file and section) and what is wrong.

Used by the setup files (``twin.config``), the paper-table configs (``experiments.tables``) and
the drivers' options (``twin.drivers``).
"""
from __future__ import annotations

import collections.abc
import dataclasses
import math
import types
import typing
from typing import Any, Mapping, Sequence

import numpy as np

MISSING = dataclasses.MISSING


class ConfigError(ValueError):
    """A configuration file is missing, unreadable or holds an invalid value."""


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


#: Kinds ``value`` checks with isinstance, and how a message names them.
_PLAIN_KINDS = {bool: "true or false", str: "a string", list: "a list", dict: "a mapping"}


def value(d: Mapping, key: str, where: str, kind: type | None = None, default: Any = MISSING, *,
          lo: float | None = None, hi: float | None = None, none_ok: bool = False):
    """``d[key]`` checked to be of ``kind`` (float: a finite number; int; str; bool; list; dict)
    and, for numbers, within ``[lo, hi]``.

    Returns ``default`` when the key is absent (a missing key without a default is an error),
    and None for an explicit null when ``none_ok``.

    Raises:
        ConfigError: ``where: 'key' ...`` saying what was expected and what was found.
    """
    if key not in d:
        if default is MISSING:
            raise ConfigError(f"{where}: missing key {key!r}")
        return default
    v = d[key]
    if v is None and none_ok:
        return None
    if kind is float:
        if not _is_number(v) or not math.isfinite(v):
            raise ConfigError(f"{where}: {key!r} must be a finite number, got {v!r}")
        v = float(v)
    elif kind is int:
        if not isinstance(v, (int, np.integer)) or isinstance(v, (bool, np.bool_)):
            raise ConfigError(f"{where}: {key!r} must be an integer, got {v!r}")
        v = int(v)
    elif kind in _PLAIN_KINDS and not isinstance(v, kind):
        raise ConfigError(f"{where}: {key!r} must be {_PLAIN_KINDS[kind]}, got {v!r}")
    if (lo is not None or hi is not None) and _is_number(v):
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise ConfigError(f"{where}: {key!r} = {v!r} is out of range [{lo}, {hi}]")
    return v


def vector(d: Mapping, key: str, where: str, n: int, default: Any = MISSING) -> tuple:
    """``d[key]`` as a tuple of ``n`` finite floats.

    Raises:
        ConfigError: the key is missing (without a default) or not ``n`` finite numbers.
    """
    v = value(d, key, where, default=default)
    if v is default and key not in d:
        return v
    try:
        arr = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {key!r} must be {n} numbers, got {v!r}") from exc
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: {key!r} must be {n} finite numbers, got {v!r}")
    return tuple(float(x) for x in arr)


def exact_keys(d: Mapping, keys: Sequence[str], where: str, optional: Sequence[str] = ()) -> None:
    """``d`` holds every one of ``keys``, and nothing but those and ``optional``.

    Raises:
        ConfigError: naming the unknown or the missing keys.
    """
    unknown = sorted(set(d) - set(keys) - set(optional))
    missing = [k for k in keys if k not in d]
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; expected {list(keys)}")
    if missing:
        raise ConfigError(f"{where}: missing key(s) {missing}")


def _field_kind(annotation) -> tuple[type | None, bool]:
    """(kind for ``value``, whether None is allowed) of a dataclass field's annotation."""
    if isinstance(annotation, str):       # from __future__ import annotations
        annotation = eval(annotation, {"Any": Any, "Mapping": Mapping, "typing": typing})  # noqa: S307
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    none_ok = False
    if origin in (typing.Union, types.UnionType):
        none_ok = type(None) in args
        rest = [a for a in args if a is not type(None)]
        annotation = rest[0] if len(rest) == 1 else None
        origin = typing.get_origin(annotation)
    if annotation in (float, int, str, bool):
        return annotation, none_ok
    if annotation is dict or origin in (dict, collections.abc.Mapping) or annotation is Mapping:
        return dict, none_ok
    return None, none_ok


def from_mapping(cls, d: Mapping[str, Any], where: str, *, what: str = "options", owner: str = "",
                 positive: Sequence[str] = ()):
    """Build the dataclass ``cls`` from ``d``: unknown keys are refused (the known ones listed),
    each given value is checked against its field's annotation (float, int, str, bool, a
    mapping; ``X | None`` accepts null), and the fields named in ``positive`` must be > 0.
    ``what`` and ``owner`` word the messages ("unknown options [...] for the baxter driver").
    Fields left out keep their defaults; ``cls.__post_init__`` may check more.

    Raises:
        ConfigError: naming ``where``, the key and the problem.
    """
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: {what} must be a mapping, got {d!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(d) - set(fields)
    if unknown:
        raise ConfigError(f"{where}: unknown {what} {sorted(unknown)}{' for ' + owner if owner else ''}; "
                          f"known are {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kw = {}
    for k in d:
        kind, none_ok = _field_kind(hints.get(k, fields[k].type))
        v = value(d, k, where, kind, none_ok=none_ok)
        if k in positive and v is not None and not v > 0:
            raise ConfigError(f"{where}: {k!r} must be a positive number, got {d[k]!r}")
        kw[k] = v
    try:
        return cls(**kw)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None
