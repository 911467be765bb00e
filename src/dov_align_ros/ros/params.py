"""Parameters of ``alignment_node``: every :class:`~dov_align_ros.core.config.AlignmentConfig` field plus the
node-only ones, declared with descriptors (description, range) and checked in one place.

The alignment parameters take their descriptions and ranges from :data:`dov_align_ros.core.config.PARAM_SPECS`
and are validated with :meth:`AlignmentConfig.replace` (so the node refuses exactly what ``dov-align
replay`` refuses). ``latitude_deg`` / ``longitude_deg`` may be NaN (site from ``fix``): their range is
checked by the callback, not by a ``FloatingPointRange`` (which would refuse NaN).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import numpy as np

from ..core.config import PARAM_SPECS, AlignmentConfig
from ..core.errors import StartupError
from ..core.node_params import NODE_PARAM_NAMES, NODE_PARAMS, NodeParam, unknown_parameters_text
from .conversions import unit_quaternion

__all__ = [
    "ALIGNMENT_FIELD_TYPES", "ALIGNMENT_PARAM_NAMES", "NODE_PARAM_NAMES", "NODE_PARAMS",
    "alignment_descriptor", "changed_values", "check_node_param", "declare_parameters", "double_param_names",
    "node_descriptor", "NodeParam",
    "reference_from_param", "split_changes", "unknown_overrides", "validate_changes",
]

ALIGNMENT_PARAM_NAMES = tuple(f.name for f in fields(AlignmentConfig))
ALIGNMENT_FIELD_TYPES = {f.name: str(f.type) for f in fields(AlignmentConfig)}


def alignment_descriptor(name: str):
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

    spec = PARAM_SPECS[name]
    desc = spec.description
    d = ParameterDescriptor(description=desc)
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    elif spec.low is not None and spec.high is not None and ALIGNMENT_FIELD_TYPES[name] == "float" \
            and math.isfinite(spec.high):  # fine_s may be .inf (auto): checked by the callback
        if name in ("latitude_deg", "longitude_deg"):  # NaN allowed: range checked by the callback
            d.additional_constraints = f"NaN or in [{spec.low:g}, {spec.high:g}]"
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                         to_value=float(spec.high), step=0.0)]
    return d


def node_descriptor(p: NodeParam):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    d = ParameterDescriptor(description=p.description, read_only=p.read_only)
    if p.choices:
        d.additional_constraints = "one of: " + ", ".join(p.choices)
    elif p.low is not None and p.high is not None and not isinstance(p.default, bool):
        if isinstance(p.default, int):
            d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
        elif isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(p.low), to_value=float(p.high),
                                                         step=0.0)]
    if p.name == "reference_q_xyzw":
        d.additional_constraints = "4 values, a unit quaternion (x, y, z, w), or all zeros"
    return d


def double_param_names() -> list[str]:
    names = [n for n in ALIGNMENT_PARAM_NAMES if ALIGNMENT_FIELD_TYPES[n] == "float"]
    names += [p.name for p in NODE_PARAMS if isinstance(p.default, float)
              or (isinstance(p.default, list) and all(isinstance(v, float) for v in p.default))]
    return names


def check_node_param(name: str, value: Any) -> str | None:
    """Why ``value`` is refused for node parameter ``name`` (None: accepted)."""
    spec = next((p for p in NODE_PARAMS if p.name == name), None)
    if spec is None:
        return None
    if spec.choices is not None:
        return None if value in spec.choices else \
            f"{name} must be one of {', '.join(spec.choices)}, got {value!r}"
    if name == "reference_q_xyzw":
        vals = list(value)
        if len(vals) == 4 and all(v == 0.0 for v in vals):
            return None
        if unit_quaternion(vals) is None:
            return f"reference_q_xyzw must be 4 values of a unit quaternion (x, y, z, w) or all zeros, " \
                   f"got {vals!r}"
        return None
    if name == "turntable_joint" and not str(value):
        return "turntable_joint must not be empty"
    if isinstance(spec.default, float) and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            return f"{name} must be a finite number, got {value!r}"
    if spec.low is not None and spec.high is not None and isinstance(value, (int, float)) \
            and not isinstance(value, bool):
        if not (spec.low <= value <= spec.high):
            return f"{name} must be in [{spec.low:g}, {spec.high:g}], got {value!r}"
    return None


def reference_from_param(value) -> np.ndarray | None:
    """The quaternion of ``reference_q_xyzw`` (None: all zeros, or not a unit quaternion)."""
    vals = list(value)
    if len(vals) == 4 and all(v == 0.0 for v in vals):
        return None
    return unit_quaternion(vals)


def split_changes(params) -> tuple[dict[str, Any], dict[str, Any]]:
    """(alignment changes, node changes) of a list of rclpy Parameters; other names are ignored."""
    align: dict[str, Any] = {}
    node: dict[str, Any] = {}
    for p in params:
        if p.name in PARAM_SPECS:
            align[p.name] = p.value
        elif p.name in NODE_PARAM_NAMES:
            node[p.name] = p.value
    return align, node


def validate_changes(cfg: AlignmentConfig, align: dict[str, Any], node: dict[str, Any]) -> tuple[
        AlignmentConfig | None, str | None]:
    """(new config, None) or (None, reason naming the parameter and the refused value)."""
    new_cfg = cfg
    if align:
        try:
            new_cfg = cfg.replace(**align)
        except (TypeError, ValueError) as exc:
            return None, str(exc)
    for name, value in node.items():
        why = check_node_param(name, value)
        if why:
            return None, why
    return new_cfg, None


def changed_values(cfg: AlignmentConfig, align: dict[str, Any]) -> dict[str, Any]:
    """The alignment parameters of ``align`` whose value differs from ``cfg``'s (NaN equals NaN)."""
    def same(a, b) -> bool:
        return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))
    return {k: v for k, v in align.items() if not same(getattr(cfg, k), v)}


def unknown_overrides(node) -> list[str]:
    """Names given to the node (parameters file sections ``/**`` and the node's own, ``-p``) that it does
    not declare: rclpy keeps them silently; the node refuses them (rclpy's ``qos_overrides.*`` pass)."""
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        return []
    return sorted(n for n in overrides if not n.startswith("qos_overrides.") and not node.has_parameter(n))


def declare_parameters(node) -> tuple[AlignmentConfig, dict[str, Any]]:
    """Declare every parameter on ``node`` (descriptors, ranges) and read them back: the alignment
    configuration and the node-only values. A bad value raises ``StartupError`` naming it."""
    from .runtime import param_error_text, widen_int_overrides

    widen_int_overrides(node, double_param_names())
    defaults = AlignmentConfig().to_params()
    try:
        for name in ALIGNMENT_PARAM_NAMES:
            node.declare_parameter(name, defaults[name], alignment_descriptor(name))
        for p in NODE_PARAMS:
            node.declare_parameter(p.name, p.default, node_descriptor(p))
        cfg = AlignmentConfig.from_params({n: node.get_parameter(n).value for n in ALIGNMENT_PARAM_NAMES})
    except Exception as exc:
        raise StartupError(param_error_text(exc)) from exc
    unknown = unknown_overrides(node)
    if unknown:
        raise StartupError(unknown_parameters_text(unknown, ALIGNMENT_PARAM_NAMES + tuple(NODE_PARAM_NAMES),
                                                   "parameters (--params-file / -p)"))
    values: dict[str, Any] = {}
    for p in NODE_PARAMS:
        value = node.get_parameter(p.name).value
        why = check_node_param(p.name, value)
        if why:
            raise StartupError(why)
        values[p.name] = value
    return cfg, values
