"""Validation helpers of the simulator configuration: every error names its dotted key."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any


class ConfigError(ValueError):
    """An invalid simulator configuration value; the message names the (dotted) key."""



def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else repr(v) if isinstance(v, str) else str(v)


def _section(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    sec = data.get(name)
    if sec is None:
        sec = {}
    if not isinstance(sec, Mapping):
        raise ConfigError(f"{name} must be a mapping, got {type(sec).__name__}")
    return dict(sec)


def _check_keys(sec: Mapping[str, Any], allowed: Sequence[str], prefix: str) -> None:
    for k in sec:
        if k not in allowed:
            raise ConfigError(f"{prefix}.{k} is not a known key (allowed: {', '.join(allowed)})")


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} must be a number, got {_fmt(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{key} must be finite, got {_fmt(v)}")
    return v


def _in_range(
    v: float, key: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False
) -> float:
    bad = (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi)
    if bad:
        if lo is not None and hi is not None:
            raise ConfigError(f"{key} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {v:g}")
        if lo is not None:
            raise ConfigError(f"{key} must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
        raise ConfigError(f"{key} must be <= {hi:g}, got {v:g}")
    return v


def _get_float(
    sec: Mapping[str, Any],
    name: str,
    prefix: str,
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> float:
    key = f"{prefix}.{name}"
    return _in_range(_number(sec.get(name, default), key), key, lo, hi, lo_open)


def _get_vec(
    sec: Mapping[str, Any], name: str, prefix: str, n: int, default: Any, nonneg: bool = False
) -> tuple[float, ...]:
    key = f"{prefix}.{name}"
    raw = sec.get(name, default)
    if isinstance(raw, (int, float)) and not isinstance(raw, bool) and n == 3:
        raw = [raw] * 3
    if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence) or len(raw) != n:
        raise ConfigError(f"{key} must be a list of {n} numbers, got {_fmt(raw)}")
    vals = tuple(_number(v, f"{key}[{i}]") for i, v in enumerate(raw))
    if nonneg:
        for i, v in enumerate(vals):
            _in_range(v, f"{key}[{i}]", lo=0.0)
    return vals


def _row3(row: Any, key: str) -> tuple[float, ...]:
    if isinstance(row, (str, bytes)) or not isinstance(row, Sequence) or len(row) != 3:
        raise ConfigError(f"{key} must be a list of 3 numbers, got {_fmt(row)}")
    return tuple(_number(v, f"{key}[{j}]") for j, v in enumerate(row))
