"""The state of one alignment of :class:`~dov_align_ros.core.pipeline.AlignmentPipeline`, as data.

:class:`AlignmentState` holds everything one alignment accumulates (reset by a restart); the stages
(:mod:`.pipeline_stages`) are functions of it, and the result (:mod:`.pipeline_output`) is read from it
through :class:`~.pipeline_output.Estimates` without changing it. :class:`SiteFrame` is the Earth model
of the site, fixed at the coarse start; :class:`Chunk` one pre-integrated filter step.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .base_motion import MovingBaseLsq
from .base_reference import MotionFigures
from .coarse import CoarseAligner
from .config import AlignmentConfig
from .dov_lsq import BATCH_COLS
from .earth import EarthFrameRotation, normal_gravity, omega_ie_n, specific_force_n
from .encoder_calib import EncoderCompensation
from .enums import Phase
from .heading_lsq import GyroLsq
from .kalman import FineAlignmentFilter
from .mean_attitude import FrameHistory
from .result import AlignmentResult
from .revolution import RevolutionAverage
from .step_mean_zupt import StepMeanObservation
from .strapdown import InertialAttitude
from .tapered_sums import TaperedSums
from .units import ARCSEC, DPSH, MGAL

__all__ = ["AlignmentState", "Block", "Chunk", "LastSample", "MotionMemo", "SiteFrame"]

Vec = NDArray[np.float64]
Block = tuple[NDArray[np.int64], Vec, Vec, Vec]
"""Samples waiting for their filter step: (stamps ns, omega_p, f_p, theta)."""


@dataclass(slots=True)
class Chunk:
    """One filter step, pre-integrated: everything the coarse and fine stages need from its samples.

    Times are seconds since the coarse start; ``S = int C_p^{i_p0} f^p dt`` over ``[t_prev, t_end]``
    (trapezoid, the interval from the previous step's last sample included), ``C_mean`` the mean
    ``C_p^{i_p0}`` of its samples, ``C_last`` that of its last sample; ``tau`` and the ``lag`` and
    ``lever_rate`` in ``in_ip0`` the means of :mod:`.step_mean_zupt`.
    """

    t_prev: float
    t_end: float
    S: Vec
    C_mean: Vec
    C_last: Vec
    theta_end: float
    Q_sum: Vec  # sum of the base attitudes C_b^{i_p0} of its samples
    Qthd_sum: Vec  # the same weighted by the encoder rate (encoder-offset compensation)
    n: int  # its samples
    tau: float  # mean time from its samples to its end, s
    E_mid: Vec  # C_{i_n0}^n at mid-step
    C_n_in0_end: Vec  # C_n^{i_n0} at its end
    C_last_rz: Vec  # C_last Rz(theta_end)^T: C_b^{i_p0} of its last sample
    in_ip0: Vec  # [S | lag | C_mean | lever_rate] (3, 8), what the fine stage turns into n at once: lag
    # is S minus the mean over its samples of the integral up to each (step-mean velocity), lever_rate the
    # mean C_b^{i_p0} [omega_b x] of its samples (lever-arm velocity), both of .step_mean_zupt


class StepFrames(NamedTuple):
    """Per step of a block, what the fine stage needs of time alone (:class:`Chunk`'s last three)."""

    E_mid: Vec
    C_n_in0_end: Vec
    C_last_rz: Vec


class LastSample(NamedTuple):
    """The last sample processed: time since the coarse start (s), ``C_p^{i_p0}``, ``f`` in ``i_p0`` and
    the encoder angle (rad)."""

    t: float
    C_ip0: Vec
    f_ip0: Vec
    theta: float


@dataclass(frozen=True)
class SiteFrame:
    """The Earth model of the site, fixed at the coarse start: latitude (rad), the ``i_n0 -> n``
    rotation, the Earth rate in n and the modelled specific force in n (normal gravity, and with
    ``compensate_dov`` the configured anomaly and DOV)."""

    lat_rad: float
    earth: EarthFrameRotation
    omega_ie_n: Vec
    f_n_model: Vec

    @classmethod
    def at(cls, cfg: AlignmentConfig, latitude_deg: float, height_m: float) -> SiteFrame:
        lat = math.radians(latitude_deg)
        g0 = normal_gravity(cfg.gravity_model, lat, height_m)
        if cfg.compensate_dov:
            f_n = specific_force_n(g0 + cfg.dg_mgal * MGAL, cfg.eta_arcsec * ARCSEC, cfg.xi_arcsec * ARCSEC)
        else:
            f_n = specific_force_n(g0)
        return cls(lat, EarthFrameRotation(lat), omega_ie_n(lat), f_n)


class MotionMemo:
    """A cache, not state: the (base model, motion figures) last found, by the key they were found for
    (:meth:`~.pipeline_output.Estimates.motion`). Whatever it holds, the figures are the same function of
    the key; keeping them only saves finding them again."""

    def __init__(self) -> None:
        self._key: tuple[int, float] | None = None
        self._value: tuple[str, MotionFigures] = ("still", MotionFigures())

    def get(self, key: tuple[int, float]) -> tuple[str, MotionFigures] | None:
        return self._value if self._key == key else None

    def put(self, key: tuple[int, float], value: tuple[str, MotionFigures]) -> None:
        self._key, self._value = key, value


@dataclass
class AlignmentState:
    """Everything one alignment holds, from its first sample to ``done`` (a restart makes a new one).

    Before the coarse start ``site``, ``t0_ns``, ``att``, ``coarse`` and ``last`` are None; ``A`` and
    ``kf`` are None until the fine alignment starts; ``final`` is the frozen result once ``done``.
    """

    phase: Phase
    lsq: TaperedSums  # EncoderLsq.terms of every sample, ends tapered
    lsq_turning: TaperedSums | None  # the same of the turning samples (lsq_turning_only)
    comp: EncoderCompensation | None  # the gyro/encoder pair (encoder_calibration)
    gyro_lsq: GyroLsq = field(default_factory=GyroLsq)
    moving: MovingBaseLsq = field(default_factory=MovingBaseLsq)
    motion_memo: MotionMemo = field(default_factory=MotionMemo)
    frames: FrameHistory = field(default_factory=FrameHistory)
    revolution: RevolutionAverage = field(default_factory=RevolutionAverage)
    start_ns: int | None = None  # first stamp accepted; waiting ends wait_s after it
    t0_ns: int | None = None  # coarse start: i_p0 / i_n0 epoch and chunk grid origin
    site: SiteFrame | None = None
    pending: list[Block] = field(default_factory=list)
    att: InertialAttitude | None = None
    coarse: CoarseAligner | None = None
    coarse_chunks: list[Chunk] = field(default_factory=list)  # for the mean attitude before the filter
    reuse: deque[Chunk] = field(default_factory=deque)  # the coarse data replayed into the filter
    lever_m: Vec | None = None  # lever arm the zero-velocity update takes out (None: none found)
    A: Vec | None = None  # C_{i_p0}^{i_n0}, from the coarse alignment, corrected by every feedback
    kf: FineAlignmentFilter | None = None
    observation: StepMeanObservation | None = None  # the filter's H (step_mean_zupt)
    v: tuple[float, float, float] = (0.0, 0.0, 0.0)  # velocity error in n
    last: LastSample | None = None
    fine_t0: float = 0.0
    fine_mark: tuple[float, float] | None = None  # (t, theta) where the fine window starts
    theta_lead: float = 0.0  # encoder offset compensation of the latest angle, rad
    time_to_target: float | None = None
    final: AlignmentResult | None = None

    @classmethod
    def new(cls, cfg: AlignmentConfig) -> AlignmentState:
        """The state before the first sample of an alignment configured by ``cfg``."""
        return cls(
            phase=Phase.WAITING,
            lsq=TaperedSums(9, BATCH_COLS),
            lsq_turning=TaperedSums(9, BATCH_COLS) if cfg.lsq_turning_only else None,
            comp=EncoderCompensation(cfg.gyro_arw_dpsh * DPSH) if cfg.encoder_calibration else None,
        )
