"""argparse types of the ``dov-align`` subcommands: numbers with their range, refused in one line."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["finite", "fraction", "non_negative", "non_negative_int", "positive", "positive_int"]


def _number(text: str, convert: Callable[[str], float], ok: Callable[[float], bool], what: str):
    try:
        value = convert(text)
    except ValueError as exc:
        kind = "an integer" if convert is int else "a number"
        raise argparse.ArgumentTypeError(f"not {kind}: {text!r}") from exc
    if not ok(value):
        raise argparse.ArgumentTypeError(f"{what}: {text!r}")
    return value


def finite(text: str) -> float:
    return _number(text, float, math.isfinite, "not a finite number")


def positive(text: str) -> float:
    return _number(text, float, lambda v: math.isfinite(v) and v > 0.0, "must be > 0")


def non_negative(text: str) -> float:
    return _number(text, float, lambda v: math.isfinite(v) and v >= 0.0, "must be >= 0")


def fraction(text: str) -> float:
    return _number(text, float, lambda v: 0.0 < v < 1.0, "must be in (0, 1)")


def non_negative_int(text: str) -> int:
    return _number(text, int, lambda v: v >= 0, "must be >= 0")


def positive_int(text: str) -> int:
    return _number(text, int, lambda v: v >= 1, "must be >= 1")
