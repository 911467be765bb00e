"""What ``alignment_node`` publishes for a result, as numbers (ROS-free): the one place of the rules
"NaN while invalid" and "final values only" that the node (``ros/outputs.py``) and
``dov-align replay --out-bag`` (``offline/result_bag.py``) turn into messages.

=========================  ==================================  =========================================
topic                      content                             NaN when
=========================  ==================================  =========================================
alignment/attitude         q b -> n (x, y, z, w)               the attitude is invalid (attitude_valid)
alignment/misalignment     phi_E, phi_N, phi_U (rad)           the attitude is invalid
alignment/dov              eta, xi, 0 (rad)                    the result is invalid
alignment/gyro_bias        Kalman eps in p (rad/s)             (not published before the fine alignment)
alignment/accel_bias       Kalman nabla in p (m/s^2)           (not published before the fine alignment)
alignment/gravity_         dg^n = [-eta g, -xi g, 0] (m/s^2)   not final (phase != done) or invalid
disturbance                with its covariance (:mod:`.gravity_disturbance`)
alignment/pose             q b -> n with its covariance        not final or the attitude invalid
=========================  ==================================  =========================================

The first five carry the running estimate (as before this module); the last two carry only the final
result, so that one message answers "the DOV, its covariance, once valid": finite means final and valid.
After a restart every topic gets :func:`restart_values` (all NaN) before the new run publishes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .gravity_disturbance import gravity_disturbance, nan_gravity_disturbance, nan_pose, pose_with_covariance
from .result import AlignmentResult

__all__ = [
    "NAN3", "NAN4", "OUTPUT_TOPICS", "Published", "PublishedValue", "published_values", "restart_values",
]

NAN3 = (math.nan, math.nan, math.nan)
NAN4 = (math.nan, math.nan, math.nan, math.nan)
OUTPUT_TOPICS = ("alignment/attitude", "alignment/misalignment", "alignment/dov", "alignment/gyro_bias",
                 "alignment/accel_bias", "alignment/gravity_disturbance", "alignment/pose")
PublishedValue = tuple[float, ...] | tuple[tuple[float, ...], NDArray[np.float64]]
"""What one topic carries: its numbers, or (its numbers, its row-major covariance (36,))."""


@dataclass
class Published:
    """The numbers of each output topic (None: nothing to publish on it yet)."""

    attitude: tuple[float, ...] | None = None
    misalignment: tuple[float, ...] | None = None
    dov: tuple[float, ...] | None = None
    gyro_bias: tuple[float, ...] | None = None
    accel_bias: tuple[float, ...] | None = None
    # (linear (3,), covariance (36,))
    gravity_disturbance: tuple[tuple[float, float, float], NDArray[np.float64]] | None = None
    pose: tuple[tuple[float, float, float, float], NDArray[np.float64]] | None = None  # (q, covariance (36,))

    def items(self) -> list[tuple[str, PublishedValue]]:
        """(topic, value) in :data:`OUTPUT_TOPICS` order, the topics with something to publish."""
        vals = (self.attitude, self.misalignment, self.dov, self.gyro_bias, self.accel_bias,
                self.gravity_disturbance, self.pose)
        return [(t, v) for t, v in zip(OUTPUT_TOPICS, vals) if v is not None]


def _floats(values: Iterable[float]) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def published_values(res: AlignmentResult, g: float | None) -> Published:
    """The outputs for ``res``; ``g`` (normal gravity at the site, m/s^2) scales the gravity disturbance
    (None: no site, no gravity disturbance)."""
    out = Published()
    if res.q_bn_xyzw is None:
        return out
    att_ok = res.attitude_valid
    out.attitude = _floats(res.q_bn_xyzw) if att_ok else NAN4
    if res.misalignment_rad is not None:
        out.misalignment = _floats(res.misalignment_rad) if att_ok else NAN3
    prim = res.primary_dov
    if res.dov:
        out.dov = (float(prim.eta_rad), float(prim.xi_rad), 0.0) if res.valid and prim is not None else NAN3
    if res.phase in ("fine", "done"):  # sensor errors are Kalman states: none before the fine alignment
        out.gyro_bias = _floats(res.gyro_bias_rps)
        out.accel_bias = _floats(res.accel_bias_mps2)
    final = res.phase == "done"
    if g is not None:
        out.gravity_disturbance = gravity_disturbance(prim, g) if final and res.valid and prim is not None \
            else nan_gravity_disturbance()
    out.pose = pose_with_covariance(res) if final and att_ok else nan_pose()
    return out


def restart_values() -> Published:
    """Every output NaN: what a restart publishes before the new run (the latched topics would otherwise
    hand the previous run's values to a late subscriber)."""
    return Published(attitude=NAN4, misalignment=NAN3, dov=NAN3, gyro_bias=NAN3, accel_bias=NAN3,
                     gravity_disturbance=nan_gravity_disturbance(), pose=nan_pose())
