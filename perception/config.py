"""Configuration checks shared by the perception dataclasses.

Every perception config is a frozen dataclass that validates itself in
`__post_init__`; a bad value raises `PerceptionError` naming the key, so the
command line reports it on one line and exits 2.
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
from typing import Any, Mapping, TypeVar


class PerceptionError(ValueError):
    """Bad perception input: a configuration value, a footprint, a map."""

    input_error = True


def require_finite(key: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PerceptionError(f"{key}: must be a finite number, got {value!r}")
    return float(value)


def require_range(key: str, value: float, lo: float | None = None, hi: float | None = None,
                  lo_open: bool = False) -> float:
    """`value` within [lo, hi] (or (lo, hi] with `lo_open`), else an error naming `key`."""
    value = require_finite(key, value)
    if lo is not None and (value < lo or (lo_open and value == lo)):
        bound = f"> {lo}" if lo_open else f">= {lo}"
        raise PerceptionError(f"{key}: must be {bound}, got {value}")
    if hi is not None and value > hi:
        raise PerceptionError(f"{key}: must be <= {hi}, got {value}")
    return value


def require_int(key: str, value: int, lo: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise PerceptionError(f"{key}: must be an integer, got {value!r}")
    if lo is not None and value < lo:
        raise PerceptionError(f"{key}: must be >= {lo}, got {value}")
    return value


C = TypeVar("C")


def config_from_mapping(cls: type[C], mapping: Mapping[str, Any], source: str) -> C:
    """Build config dataclass `cls` from a mapping (a TOML table, a JSON object).

    Unknown keys and bad values raise `PerceptionError` prefixed by `source`
    (for example "scenario.toml [lidar]").
    """
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - names)
    if unknown:
        key = unknown[0] if re.fullmatch(r"[A-Za-z0-9_-]+", str(unknown[0])) else json.dumps(str(unknown[0]))
        raise PerceptionError(f"{source}: {key}: unknown key (known: {', '.join(sorted(names))})")
    try:
        return cls(**dict(mapping))
    except PerceptionError as exc:
        raise PerceptionError(f"{source}: {exc}") from None
