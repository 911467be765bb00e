"""The node-only parameters of ``alignment_node`` (beside the :class:`~.config.AlignmentConfig` fields),
as plain data: names, defaults, descriptions and ranges.

ROS-free, so that ``dov-align replay --params-file`` can tell the node's own parameters from unknown
keys without importing the ROS adapter; :mod:`dov_align_ros.ros.params` builds the descriptors and
checks values from this table.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

__all__ = ["NODE_PARAMS", "NODE_PARAM_NAMES", "ROS_PARAM_NAMES", "STAMP_SOURCES", "NodeParam",
           "unknown_parameters_text"]

STAMP_SOURCES = ("header", "receive")


@dataclass(frozen=True)
class NodeParam:
    """One node parameter: default (its type is the parameter's), description, range or choices."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False


NODE_PARAMS: tuple[NodeParam, ...] = (
    NodeParam("reference_from_topic", True,
              "take the reference attitude b->n from reference/attitude (transient-local); "
              "reference_q_xyzw is used until a message arrives"),
    NodeParam("reference_q_xyzw", [0.0, 0.0, 0.0, 0.0],
              "reference attitude b->n (x, y, z, w) for misalignment and DOV; all zeros: none"),
    NodeParam("site_from_fix", True,
              "take the site from the fix topic when latitude_deg / longitude_deg are NaN"),
    NodeParam("turntable_joint", "turntable", "name of the turntable joint in turntable/joint_states"),
    NodeParam("publish_rate_hz", 10.0, "rate of the alignment/* outputs, Hz (wall clock)", 0.1, 100.0),
    NodeParam("stamp_source", "header",
              "time of a sample: header (header.stamp, works under use_sim_time and accelerated "
              "simulation) or receive (the node clock at reception)", choices=STAMP_SOURCES),
    NodeParam("finish_timeout_s", 0.0,
              "fallback end of data: after this long (wall clock) without IMU samples a running alignment "
              "is finished as replay does at the end of a bag; 0: off (end of data is the IMU publishers "
              "leaving, so a CPU stall never ends an alignment)", 0.0, 3600.0),
    NodeParam("survey_log", "",
              "folder of a survey (as dov-align survey --out): each final result is appended as a run and "
              "survey.csv, survey.geojson, stations.csv are rebuilt; empty: off"),
    NodeParam("imu_qos_depth", 10000,
              "history depth of the imu/data_raw and turntable/joint_states subscriptions "
              "(10000: 10 s at 1 kHz, what a stalled or loaded node may fall behind); start-up only",
              10, 100000, read_only=True),
)
NODE_PARAM_NAMES = frozenset(p.name for p in NODE_PARAMS)
ROS_PARAM_NAMES = frozenset({"use_sim_time", "start_type_description_service"})
"""Parameters rclpy declares on every node (a parameters file may set them)."""


def unknown_parameters_text(unknown: Iterable[str], known: Iterable[str], where: str) -> str:
    """One line refusing parameters nothing declares, each with the nearest known name: a misspelt key
    (``coarse_sec``) must not pass silently, in the node (start-up) as in ``dov-align replay``."""
    import difflib  # (only to word a refusal: not imported by every start)

    known = sorted(set(known))
    parts = []
    for name in sorted(set(unknown)):
        near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        parts.append(f"'{name}'" + (f" (did you mean '{near[0]}'?)" if near else ""))
    s = "s" if len(parts) > 1 else ""
    return f"{where}: unknown parameter{s} " + ", ".join(parts) + " (the parameters are those of " \
        "config/alignment.yaml)"
