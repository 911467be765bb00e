"""Alignment of a single-axis rotating SINS and deflection-of-the-vertical estimation (Hao et al. 2022).

The public API, imported on first use (``import dov_align_ros`` loads nothing else; ``replay_bag`` brings
rosbags in only when it is asked for):

- :class:`AlignmentConfig`, :class:`AlignmentPipeline` (``core``): samples in, :class:`AlignmentResult` out;
- :func:`replay_bag` with :class:`ReplayOptions` (``offline``): the same pipeline over a rosbag2;
- :class:`DovAlignError`: the root of every error raised on purpose.

Layers: ``core`` (ROS-free), ``ros`` (node adapters) and ``offline`` (bags, CLI, experiments) above it;
see ``docs/architecture.md``.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_API = {
    "AlignmentConfig": "dov_align_ros.core.config",
    "AlignmentPipeline": "dov_align_ros.core.pipeline",
    "AlignmentResult": "dov_align_ros.core.result",
    "DovEstimate": "dov_align_ros.core.result",
    "DovAlignError": "dov_align_ros.core.errors",
    "ReplayOptions": "dov_align_ros.offline.replay",
    "ReplayOutcome": "dov_align_ros.offline.replay",
    "replay_bag": "dov_align_ros.offline.replay",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value  # the next access is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
