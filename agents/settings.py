"""Settings sections of a training config (``eval:``, ``checkpoint:``, ``imitate:``): each a
frozen dataclass, read from its YAML mapping with clear errors for unknown keys and bad values."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any


def settings_from(cls: type, data: Mapping[str, Any] | None, where: str) -> Any:
    """``cls(**data)``, refusing keys that ``cls`` has no field for (named after ``where``)."""
    data = dict(data or {})
    allowed = {f.name: f.type for f in fields(cls)}
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    return cls(**data)


def check_int(value: Any, name: str, low: int, high: int) -> None:
    """Raise unless ``value`` is an int (not a bool) in ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name}={value!r}: expected an int in [{low}, {high}]")
