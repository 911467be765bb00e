"""The alignment node's ROS process plumbing (no physics): start-up errors, QoS profiles, the main loop.

The part both nodes share (the main loop, parameter error text, integer overrides of doubles, the
publisher QoS) is :mod:`imu_sim_ros.ros.runtime`: it lives beside the simulator's node because the
simulator imports nothing of the alignment. Here it refuses with the alignment's own
:class:`~dov_align_ros.core.errors.StartupError`; the subscriber QoS is the alignment's alone.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from imu_sim_ros.ros import runtime as _shared
from imu_sim_ros.ros.runtime import latched_qos, param_error_text, reliable_qos, widen_int_overrides

from ..core.errors import StartupError

__all__ = [
    "StartupError", "latched_qos", "param_error_text", "reliable_qos", "run_node", "sensor_qos",
    "widen_int_overrides",
]


def run_node(name: str, make_node: Callable[[], Any], args: list[str] | None = None,
             spin: Callable[[Any, Any], None] | None = None) -> int:
    """:func:`imu_sim_ros.ros.runtime.run_node`; a ``StartupError`` while building the node: status 2."""
    return _shared.run_node(name, make_node, args, spin, refusals=(StartupError,))


def sensor_qos(depth: int):
    """Best effort, volatile, keep-last ``depth``: hears reliable and best-effort publishers alike."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
