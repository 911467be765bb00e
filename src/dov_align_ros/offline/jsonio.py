"""Atomic JSON output: a reader sees the old file, no file, or the whole new file, never half of one.

Values are made JSON-safe on the way: numpy scalars and arrays become numbers and lists, non-finite
floats become ``null`` (strict JSON has no NaN), dataclasses become objects.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..core.atomic_file import write_text_atomic

__all__ = ["to_jsonable", "write_json_atomic"]


def to_jsonable(value: Any) -> Any:
    """A copy of ``value`` that :func:`json.dumps` accepts with ``allow_nan=False``."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [to_jsonable(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(dataclasses.asdict(value))
    if value is None or isinstance(value, str):
        return value
    return str(value)


def write_json_atomic(path: str | Path, data: Any, indent: int = 2) -> Path:
    """Write ``data`` as JSON to ``path`` through a temporary file in the same folder and os.replace."""
    path = Path(path)
    write_text_atomic(path, json.dumps(to_jsonable(data), indent=indent, allow_nan=False) + "\n")
    return path
