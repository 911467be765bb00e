"""The node's ``/diagnostics`` status: one ``DiagnosticStatus`` named after the node's fully qualified
name (``/alignment_node``, ``/robot1/alignment_node``: unique per node), hardware_id the same.

Level, message and keys come from :func:`dov_align_ros.core.status.status_report`, which
``dov-align replay --out-bag`` uses too; ``docs/diagnostics.md`` is the contract (every key, its unit
and values, the phases and what ``valid`` means in each). In rclpy the level is bytes
(``DiagnosticStatus.OK`` is ``b'\\x00'``); :func:`level_name` turns it into text.
"""

from __future__ import annotations

from ..core.result import AlignmentResult
from ..core.status import StatusFacts, count_values, status_report

__all__ = [
    "LEVEL_NAMES", "STATUS_NAME", "NodeFacts", "build_status", "count_values", "level_name", "level_value",
    "status_values",
]

LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
STATUS_NAME = "/alignment_node"
"""The status name of a node started without namespace or renaming (its fully qualified name)."""


def level_value(level) -> int:
    """bytes (rclpy) or int (rosbags) -> int."""
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


def level_name(level) -> str:
    return LEVEL_NAMES.get(level_value(level), str(level))


NodeFacts = StatusFacts
"""What the node knows beyond the stream (:class:`dov_align_ros.core.status.StatusFacts`)."""


def build_status(result: AlignmentResult, facts: NodeFacts):
    """A ``diagnostic_msgs/DiagnosticStatus`` for the current result (:func:`status_report`)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    level, msg, kv = status_report(result, facts)
    st = DiagnosticStatus(level=bytes([level]), name=facts.name, message=msg, hardware_id=facts.name)
    st.values = [KeyValue(key=k, value=v) for k, v in kv]
    return st


def status_values(status) -> dict[str, str]:
    """``{key: value}`` of a DiagnosticStatus (rclpy or rosbags message)."""
    return {kv.key: kv.value for kv in status.values}
