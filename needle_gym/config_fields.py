"""Validated config fields: their allowed range, and building a dataclass from a mapping.

The generic half of :mod:`needle_gym.config` (which holds the stage dataclasses and the files):
:func:`bounded` declares a field with its range or choices, :func:`build_section` builds and
validates one dataclass (any, the PD gains too) from a mapping, with one clear ``ValueError``
naming the key, the value and what is allowed; :func:`to_dict` and :func:`merge` go back and
forth between dataclasses and nested mappings.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Mapping
from dataclasses import field
from typing import Any


def bounded(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with an allowed range (closed unless ``*_open``) or a set of choices."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "choices": choices}
    return field(default=default, metadata={**meta, "doc": doc})



def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _describe_range(meta: Mapping[str, Any]) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if meta.get("lo_open") else "["
    right = ")" if meta.get("hi_open") else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{left}{lo_s}, {hi_s}{right}"


def _in_range(x: float, meta: Mapping[str, Any]) -> bool:
    lo, hi = meta.get("lo"), meta.get("hi")
    if not math.isfinite(x):
        return False
    if lo is not None and (x < lo or (meta.get("lo_open") and x == lo)):
        return False
    return not (hi is not None and (x > hi or (meta.get("hi_open") and x == hi)))


def _coerce_scalar(key: str, value: Any, tp: type, meta: Mapping[str, Any]) -> Any:
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{key}={value!r}: expected a bool")
        return value
    if tp is str:
        if not isinstance(value, str) or (meta.get("choices") and value not in meta["choices"]):
            raise ValueError(f"{key}={value!r}: expected {_describe_range(meta)}")
        return value
    numeric = isinstance(value, int | float) and not isinstance(value, bool)
    if tp is int and not (numeric and float(value).is_integer()):
        raise ValueError(f"{key}={value!r}: expected an integer in {_describe_range(meta)}")
    if tp is float and not numeric:
        raise ValueError(f"{key}={value!r}: expected a number in {_describe_range(meta)}")
    if not _in_range(float(value), meta):
        allowed = _describe_range(meta)  # only when it is needed: most values are fine
        raise ValueError(f"{key}={value!r} is out of range: allowed {allowed}")
    return tp(value)


def _coerce(key: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ValueError(f"{key}={value!r}: expected a sequence of {len(args)} numbers")
        return tuple(
            _coerce_scalar(f"{key}[{i}]", v, a, meta)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    return _coerce_scalar(key, value, tp, meta)


def _is_range_field(name: str, tp: Any) -> bool:
    # a [low, high] interval: a tuple field named *_range or *_range_<unit> (duration_range_s);
    # the type tells dynamic_range_db, a scalar, apart
    return typing.get_origin(tp) is tuple and (name.endswith("_range") or "_range_" in name)


def _check_range(key: str, value: Any) -> None:
    """The one rule of every ``*_range`` field: two finite numbers with low <= high."""
    rule = "expected [low, high], two finite numbers with low <= high"
    pair = isinstance(value, list | tuple) and len(value) == 2
    numbers = pair and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
    )
    if not numbers or value[0] > value[1]:
        raise ValueError(f"{key}={value!r}: {rule}")


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    # resolving string annotations is most of the cost of building a config: do it once
    return typing.get_type_hints(cls)


def build_section(cls: type, values: Mapping[str, Any], prefix: str = "") -> Any:
    """Build and validate one stage dataclass from a mapping of its fields."""
    return cls(**_checked_fields(cls, values, prefix))


def replace_fields(obj: Any, values: Mapping[str, Any], prefix: str = "") -> Any:
    """``build_section(type(obj), merge(to_dict(obj), values), prefix)`` for an ``obj`` that is
    valid already (built by :func:`build_section`): only the fields in ``values`` are checked
    again, the others are kept as they are."""
    cls = type(obj)
    hints = _type_hints(cls)
    if isinstance(values, Mapping) and any(
        dataclasses.is_dataclass(hints.get(name)) for name in values
    ):  # a nested section merges into the current one: the full rebuild does that
        return build_section(cls, merge(to_dict(obj), values), prefix)
    return dataclasses.replace(obj, **_checked_fields(cls, values, prefix))


def _checked_fields(cls: type, values: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """The fields in ``values``, each validated (and coerced) for ``cls``."""
    if not isinstance(values, Mapping):
        where = prefix.rstrip(".") or cls.__name__
        raise ValueError(f"{where}: expected a mapping, got {values!r}")
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown key {prefix}{unknown[0]!s} (value {values[unknown[0]]!r}); "
            f"allowed keys: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in values.items():
        f = fields[name]
        if dataclasses.is_dataclass(hints[name]):
            kwargs[name] = build_section(hints[name], value, f"{prefix}{name}.")
        else:
            kwargs[name] = _coerce(f"{prefix}{name}", value, hints[name], f.metadata)
            if _is_range_field(name, hints[name]):
                _check_range(f"{prefix}{name}", value)
    return kwargs


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain nested dict (tuples as lists) of a config dataclass."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def merge(base: Mapping[str, Any], *overlays: Mapping[str, Any] | None) -> dict[str, Any]:
    """Deep-merge mappings left to right; later values win, nested mappings merge."""
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in base.items()}
    for overlay in overlays:
        for key, value in (overlay or {}).items():
            if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
                out[key] = merge(out[key], value)
            elif dataclasses.is_dataclass(value):
                out[key] = to_dict(value)
            else:
                out[key] = value
    return out
