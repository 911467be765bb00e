"""The one front end: messages in (either stream, any arrival order), clean paired samples out, and every
count of the run in one place (:class:`Counts`).

The node and ``dov-align replay`` hand every IMU and turntable message to :class:`Ingest` (through
:class:`~dov_align_ros.core.stream.AlignmentStream`, which also decodes them: :mod:`.cdr`) as it comes:
arrival order in the node, bag order in replay. What comes out depends on the stamps only:

* **Stamps** (per stream). Time is ``header.stamp``. A zero stamp takes the receive time the adapter
  passes (the node's clock, the bag's record time; counted ``zero_stamps``) only in a stream that has
  never carried a stamp; in a stamped stream it is rejected (``zero_stamp``).
* **Sequence** (:class:`StampSequence`, per stream): a stamp equal to the last accepted one is a
  ``duplicate``; a stamp that steps back, or forward by more than ``max_gap_s``, is a candidate. One that
  the next normal stamp contradicts is an outlier (``out_of_order`` when it stepped back by less than
  :data:`BACKJUMP_S`, else ``stamp_outlier``), rejected. :data:`CONFIRM_SAMPLES` consecutive, mutually
  consistent candidates are confirmed: forward, a **gap** in the same epoch (the samples in between are
  ``lost``; the stream restarts the alignment after a gap longer than ``max_gap_s``); back, a new
  **epoch** (a bag loop or a restarted recorder: ``epochs``; the alignment restarts). A single jumped
  stamp never restarts anything, and only a stream whose stamps go back makes an epoch.
* **Period** (:class:`StampPeriod`): the median of the first :data:`NOMINAL_FROM_INTERVALS` steps;
  ``lost`` counts the samples a longer step skipped.
* **Joint selection** (:func:`pick_joint`): the position of ``turntable_joint`` by name, or the only
  joint's position of a one-joint message; anything else is rejected (``joint_name``, ``no_position``,
  ``nonfinite``).
* **Pairing in stamp time**, within matching epochs (IMU epoch k with turntable epoch k: both began where
  their stream's stamps went back). An IMU sample whose stamp the turntable samples bracket is given the
  interpolated angle; one in a turntable gap longer than ``turntable_timeout_s`` (a pause), after the
  last turntable sample (the stream stopped) or within ``turntable_timeout_s`` before the first one (it
  started late) has no angle: ``uncovered``, counted and not used. An epoch with no turntable sample
  within ``turntable_timeout_s`` of a sample is static for it (``no_encoder``, angle 0); when a turntable
  stream then starts, the alignment restarts after the static samples. A sample waits until its class
  is decided: covered, or the IMU stream has run ``turntable_timeout_s`` past it (live, also
  ``hold_wall_s`` of wall time), or end of data. So the outcome is a function of the stamps whenever the
  messages arrive within that margin of each other, whatever the interleaving, batching or lag.
* **Attribution**: every count about a sample (lost before it, rejected messages before it, its class,
  a frame_id change) travels with the sample (:class:`Released`) and is counted when the sample is
  pushed into the alignment, up to its end: the counts, like the numbers, do not depend on arrival.

Values (non-finite, saturated), single-sample outliers and gaps between the samples actually used are
judged downstream by :class:`~dov_align_ros.core.stream.AlignmentStream`, into the same :class:`Counts`.
"""

from __future__ import annotations

import bisect
import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from itertools import compress
from typing import Any

import numpy as np

from . import cdr
from .enums import StampAction
from .median import median

__all__ = [
    "BACKJUMP_S", "CONFIRM_SAMPLES", "COUNT_LABELS", "EPOCH_RESTART", "LOST_FACTOR", "NOMINAL_FROM_INTERVALS",
    "RUN_COUNTS", "TURNTABLE_STARTED", "Counts", "Ingest", "Released", "StampPeriod", "StampSequence",
    "pick_joint",
]

BACKJUMP_S = 0.5
"""A stamp stepping back by less than this is ``out_of_order``; by more, a ``stamp_outlier``."""
CONFIRM_SAMPLES = 20
"""Consecutive consistent jumped stamps that confirm a jump (a gap forward, a new epoch back)."""
NOMINAL_FROM_INTERVALS = 10
"""Steps whose median is the nominal sample period."""
LOST_FACTOR = 1.5
"""A step longer than this many nominal periods has lost ``round(step / nominal) - 1`` samples."""
EPOCH_RESTART = "IMU stamps jumped back (new epoch: bag loop or restarted stream)"
TURNTABLE_STARTED = "turntable stream started (the samples before it were taken as static)"


# ------------------------------------------------------------------------------------------------ counts
RUN_COUNTS = ("restarts", "epochs", "imu_messages", "joint_messages", "joint_rejected",
              "joint_rejected_by_reason", "zero_stamps")
"""Counts of the whole run (kept by a restart); the others belong to the current alignment."""

COUNT_LABELS = {
    "used": "samples used",
    "rejected": "samples rejected",
    "gaps": "gaps",
    "lost": "samples lost",
    "uncovered": "samples without turntable angle",
    "no_encoder": "samples without encoder",
    "frame_changes": "frame changes",
    "skipped": "samples skipped",
    "restarts": "restarts",
    "epochs": "stream epochs",
    "imu_messages": "imu messages",
    "joint_messages": "turntable messages",
    "joint_rejected": "turntable rejected",
    "zero_stamps": "zero stamps",
}
"""The /diagnostics key of each count (JSON: the field name); per reason: ``rejected <reason>`` and
``turntable rejected <reason>``."""


@dataclass
class Counts:
    """Every count of the front end and the pipeline, one object per run (:data:`COUNT_LABELS`).

    Per alignment (reset by a restart), each attributed to a sample up to the alignment's end:
    ``used``, ``skipped`` (before the site, during ``wait_s``, after ``done``), ``rejected`` and
    ``rejected_by_reason`` (IMU messages and samples: ``malformed``, ``zero_stamp``, ``duplicate``,
    ``out_of_order``, ``stamp_outlier``, ``nonfinite``, ``saturated``, ``outlier_accel``, ``outlier_gyro``),
    ``gaps`` (steps between used samples longer than ``gap_factor`` periods, bridged by the strapdown),
    ``lost`` (IMU samples missing from the stamp period), ``uncovered`` (samples without a turntable
    angle: not used), ``no_encoder`` (samples of an epoch without turntable samples: static),
    ``frame_changes``. Of the run (:data:`RUN_COUNTS`): ``restarts``, ``epochs``, ``imu_messages``,
    ``joint_messages``, ``joint_rejected`` with ``joint_rejected_by_reason``, ``zero_stamps``.
    """

    used: int = 0
    skipped: int = 0
    rejected: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    gaps: int = 0
    lost: int = 0
    uncovered: int = 0
    no_encoder: int = 0
    frame_changes: int = 0
    restarts: int = 0
    epochs: int = 0
    imu_messages: int = 0
    joint_messages: int = 0
    joint_rejected: int = 0
    joint_rejected_by_reason: dict[str, int] = field(default_factory=dict)
    zero_stamps: int = 0

    def reject(self, reason: str, n: int = 1) -> None:
        """IMU messages or samples refused (this alignment)."""
        self.rejected += n
        self.rejected_by_reason[reason] = self.rejected_by_reason.get(reason, 0) + n

    def reject_joint(self, reason: str, n: int = 1) -> None:
        """Turntable messages refused (the run)."""
        self.joint_rejected += n
        self.joint_rejected_by_reason[reason] = self.joint_rejected_by_reason.get(reason, 0) + n

    def absorb(self, other: Counts) -> None:
        """Add ``other``'s sample counts (``lost``, ``uncovered``, ``no_encoder``, ``frame_changes``,
        ``rejected``) to this alignment's."""
        for name in ("lost", "uncovered", "no_encoder", "frame_changes"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for reason, n in other.rejected_by_reason.items():
            self.reject(reason, n)

    def new_alignment(self) -> None:
        """A restart: the alignment's counts start over, the run's go on (``restarts`` + 1)."""
        fresh = Counts()
        for f in fields(self):
            if f.name not in RUN_COUNTS:
                setattr(self, f.name, getattr(fresh, f.name))
        self.restarts += 1

    def as_dict(self) -> dict[str, Any]:
        """The counts under their names (the replay JSON's ``samples``)."""
        return {f.name: dict(v) if isinstance(v := getattr(self, f.name), dict) else v for f in fields(self)}


# ------------------------------------------------------------------------------------------------ stamps
class StampPeriod:
    """The nominal sample period: the median of the first :data:`NOMINAL_FROM_INTERVALS` steps."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._steps: list[int] = []
        self._last: int | None = None
        self.ns: int | None = None

    @property
    def dt(self) -> float | None:
        return None if self.ns is None else self.ns * 1e-9

    def add(self, stamp_ns: np.ndarray) -> None:
        """Consecutive accepted stamps (continuing from the last stamp of the previous call)."""
        if not len(stamp_ns):
            return
        if self.ns is None:
            head = stamp_ns[: NOMINAL_FROM_INTERVALS + 1]
            steps = np.diff(head) if self._last is None else np.diff(np.concatenate([[self._last], head]))
            for step in steps.tolist():
                self.add_step(int(step))
                if self.ns is not None:
                    break
        self._last = int(stamp_ns[-1])

    def add_step(self, step: int) -> None:
        if self.ns is None:
            self._steps.append(step)
            if len(self._steps) >= NOMINAL_FROM_INTERVALS:
                self.ns = int(median(self._steps))


class StampSequence:
    """Per-stream sequence policy (see the module docstring). :meth:`offer` returns what to do."""

    ACCEPT, REJECT, GAP, EPOCH, PENDING = (StampAction.ACCEPT, StampAction.REJECT, StampAction.GAP,
                                           StampAction.EPOCH, StampAction.PENDING)

    def __init__(self, max_gap_ns: int, confirm: int = CONFIRM_SAMPLES):
        self.max_gap_ns = max_gap_ns
        self.confirm = confirm
        self.last: int | None = None
        self.cand: list[tuple[int, object]] = []

    def _normal(self, step: int) -> bool:
        return 0 < step <= self.max_gap_ns

    def offer(self, t: int, item: Any) -> tuple[str, list[Any], list[str]]:
        """(action, items, reasons): ``accept`` -> [item]; ``gap`` / ``epoch`` -> the confirmed
        candidates (a forward jump in the same epoch / a jump back: a new epoch); ``reject`` /
        ``pending`` -> []. ``reasons`` names every item rejected by this call."""
        rejected: list[str] = []
        if self.last is None:
            self.last = t
            return self.ACCEPT, [item], rejected
        step = t - self.last
        if self._normal(step):
            rejected = [self._why(c[0]) for c in self.cand]
            self.cand = []
            self.last = t
            return self.ACCEPT, [item], rejected
        if step == 0 and not self.cand:
            return self.REJECT, [], ["duplicate"]
        if self.cand and not self._normal(t - self.cand[-1][0]):
            if t == self.cand[-1][0]:
                return self.PENDING, [], ["duplicate"]
            rejected = [self._why(c[0]) for c in self.cand]
            self.cand = []
        self.cand.append((t, item))
        if len(self.cand) < self.confirm:
            return self.PENDING, [], rejected
        items = [c[1] for c in self.cand]
        assert self.last is not None  # set by the first offer
        forward = self.cand[0][0] > self.last
        self.last = self.cand[-1][0]
        self.cand = []
        return (self.GAP if forward else self.EPOCH), items, rejected

    def _why(self, t: int) -> str:
        assert self.last is not None
        back = self.last - t
        return "out_of_order" if 0 < back < BACKJUMP_S * 1e9 else "stamp_outlier"


def pick_joint(names: Sequence[str], positions: Sequence[float], joint: str) -> tuple[float | None, str]:
    """(angle, '') or (None, reason): the position of ``joint``, or that of a one-joint message."""
    names = list(names)
    if joint in names:
        i = names.index(joint)
    elif len(names) <= 1 and len(positions) == 1:
        i = 0
    elif not len(positions):
        return None, "no_position"
    else:
        return None, "joint_name"
    if i >= len(positions):
        return None, "no_position"
    theta = float(positions[i])
    if not math.isfinite(theta):
        return None, "nonfinite"
    return theta, ""


# ------------------------------------------------------------------------------------------------ output
@dataclass
class Released:
    """IMU samples in stamp order with their angle: stamps (N,) int64 ns, omega_p and f_p (N, 3), theta
    (N,) rad, and per sample what the front end saw: ``no_encoder`` (static: no turntable sample in its
    epoch near it), ``uncovered`` (no angle: not to be used), ``lost`` (samples missing just before it),
    ``frame_change`` (its frame_id differs from the previous sample's), ``rejected`` (reasons of the IMU
    messages rejected just before it), ``payload`` (what the adapter passed with it: the node's input
    bytes). ``restart`` (a reason, or ''): a new alignment begins with the first of these samples."""

    stamp_ns: np.ndarray
    omega_p: np.ndarray
    f_p: np.ndarray
    theta: np.ndarray
    no_encoder: np.ndarray
    uncovered: np.ndarray
    lost: np.ndarray
    frame_change: np.ndarray
    rejected: list[tuple[str, ...]]
    payload: list[Any]
    restart: str = ""

    def __len__(self) -> int:
        return len(self.stamp_ns)


class _JointTrack:
    """Turntable samples of one epoch, angles unwrapped: each raw angle takes the turn count that puts it
    nearest to the angle predicted from the last two samples (so a gap in the stream longer than half
    a turn at constant rate still unwraps right)."""

    def __init__(self) -> None:
        self.t: list[int] = []
        self.theta: list[float] = []
        self.first: int | None = None  # the epoch's first turntable stamp (kept by trim)

    def add(self, t: int, raw: float) -> None:
        if self.t:
            predicted = self.theta[-1]
            if len(self.t) > 1 and self.t[-1] > self.t[-2]:
                rate = (self.theta[-1] - self.theta[-2]) / (self.t[-1] - self.t[-2])
                predicted += rate * (t - self.t[-1])
            raw += 2.0 * math.pi * round((predicted - raw) / (2.0 * math.pi))
        else:
            self.first = t
        self.t.append(t)
        self.theta.append(raw)

    def extend(self, ts: list[int], raws: list[float]) -> None:
        """:meth:`add` of each ``(t, raw)`` in turn (the same arithmetic, without the call per sample)."""
        tl, thl = self.t, self.theta
        two_pi = 2.0 * math.pi
        k = 0
        if not tl and ts:
            self.add(ts[0], raws[0])
            k = 1
        if k < len(ts) and len(tl) == 1:
            self.add(ts[k], raws[k])
            k += 1
        if k >= len(ts):
            return
        if len(ts) - k > 8:
            k += self._extend_unwrapped(ts[k:], raws[k:])
            if k >= len(ts):
                return
        t1, t2 = tl[-2], tl[-1]
        th1, th2 = thl[-2], thl[-1]
        for t, raw in zip(ts[k:], raws[k:]):
            predicted = th2
            if t2 > t1:
                rate = (th2 - th1) / (t2 - t1)
                predicted += rate * (t - t2)
            raw += two_pi * round((predicted - raw) / two_pi)
            tl.append(t)
            thl.append(raw)
            t1, t2, th1, th2 = t2, t, th2, raw

    def _extend_unwrapped(self, ts: list[int], raws: list[float]) -> int:
        """The samples that :meth:`add` would unwrap by the same turns as ``np.unwrap`` does, appended at
        once (the same arithmetic over arrays: each angle's prediction from the two before it); returns
        how many (the rest, from the first where the two differ, go through the loop)."""
        t = np.array(self.t[-2:] + ts, dtype=np.int64)
        raw = np.array(raws, dtype=np.float64)
        two_pi = 2.0 * math.pi
        guess = np.unwrap(np.concatenate([[self.theta[-1]], raw]))[1:]
        u = np.concatenate([self.theta[-2:], raw + two_pi * np.round((guess - raw) / two_pi)])
        dt_prev = t[1:-1] - t[:-2]  # (t2 - t1) of each sample's two predecessors
        rate = (u[1:-1] - u[:-2]) / np.where(dt_prev > 0, dt_prev, 1)
        predicted = u[1:-1] + np.where(dt_prev > 0, rate * (t[2:] - t[1:-1]), 0.0)
        exact = raw + two_pi * np.round((predicted - raw) / two_pi)
        same = exact == u[2:]
        n = len(raw) if same.all() else int(np.argmin(same))
        # only the samples whose predecessors were right are right
        self.t.extend(ts[:n])
        self.theta.extend(exact[:n].tolist())
        return n

    def trim(self, before: int) -> None:
        """Forget samples no later release needs (keeps the bracket of ``before``)."""
        k = bisect.bisect_right(self.t, before) - 1
        if k > 256:
            del self.t[:k]
            del self.theta[:k]


class _Rows:
    """Buffered (x, y, z) rows, appended one at a time (tuples) or a block at a time (arrays) and taken
    from the front as one array: each value what ``np.array(rows, dtype=float)`` makes of it."""

    def __init__(self) -> None:
        self._blocks: list[np.ndarray] = []
        self._pending: list[tuple[float, ...]] = []

    def append(self, row: tuple[float, ...]) -> None:
        self._pending.append(row)

    def extend(self, rows: np.ndarray) -> None:
        self._settle()
        self._blocks.append(np.asarray(rows, dtype=float))  # (native byte order: the same values)

    def _settle(self) -> None:
        if self._pending:
            pending, self._pending = self._pending, []
            self._blocks.append(np.array(pending, dtype=float).reshape(len(pending), 3))

    def take(self, n: int) -> np.ndarray:
        """The first ``n`` rows (n, 3), a new array, removed from the buffer."""
        self._settle()
        got, k = 0, 0
        while got < n and k < len(self._blocks):
            got += len(self._blocks[k])
            k += 1
        head = np.concatenate(self._blocks[:k]) if k > 1 else \
            (self._blocks[0].copy() if k else np.zeros((0, 3)))
        rest = head[n:]
        self._blocks[:k] = [rest.copy()] if len(rest) else []
        return head[:n]


class Ingest:
    """See the module docstring. Feed :meth:`add_imu` / :meth:`add_joint` (and :meth:`reject_imu` /
    :meth:`reject_joint` for messages that do not decode); take :meth:`release`."""

    def __init__(self, counts: Counts | None = None, turntable_joint: str = "turntable",
                 turntable_timeout_s: float = 12.0, max_gap_s: float = 5.0, hold_wall_s: float = 0.0):
        self.counts = counts if counts is not None else Counts()
        self.joint = turntable_joint
        self.timeout_ns = int(round(turntable_timeout_s * 1e9))
        self.hold_wall_s = hold_wall_s
        max_gap_ns = int(round(max_gap_s * 1e9))
        self._imu_seq = StampSequence(max_gap_ns)
        self._joint_seq = StampSequence(max_gap_ns)
        self._stamped = [False, False]  # IMU, turntable: a non-zero stamp seen
        self._tracks: list[_JointTrack] = [_JointTrack()]
        self._imu_epoch = 0
        self._joint_epoch = 0
        self._released_epoch = 0
        self._static_epochs: set[int] = set()  # epochs that released static samples
        self._buf_ep: list[int] = []  # the IMU epoch of each buffered sample (non-decreasing)
        self._buf_t: list[int] = []
        self._buf_w = _Rows()
        self._buf_f = _Rows()
        self._buf_frame: list[bool] = []
        self._buf_wall: list[float] = []
        self._buf_rej: list[tuple[str, ...]] = []
        self._buf_payload: list[Any] = []
        self._rej_pending: list[str] = []
        self._last_released: int | None = None
        self._now_wall: float | None = None
        self._out: list[Released] = []
        self.frame: str | None = None  # frame_id of the last accepted IMU message
        self.last_malformed = ""  # why the last message that did not decode was refused
        self._last_imu: int | None = None
        self._period = StampPeriod()

    # ------------------------------------------------------------------ input
    def add_imu_cdr(self, data: bytes | memoryview, recv_ns: int = 0, wall_s: float = 0.0,
                    payload: object = None, receive_stamps: bool = False) -> bool:
        """One serialized ``sensor_msgs/Imu`` (:func:`.cdr.decode_imu`): the one decode path of the node
        and replay. A message that does not decode is counted (``malformed``) and dropped: returns False.
        ``receive_stamps``: time from ``recv_ns`` instead of the header (the node's ``stamp_source``)."""
        got = self._decode(cdr.decode_imu, data, "Imu", self.reject_imu)
        if got is not None:
            stamp, frame, w, f = got
            self.add_imu(recv_ns if receive_stamps else stamp, w, f, frame, recv_ns, wall_s, payload)
        return got is not None

    def add_joint_cdr(self, data: bytes | memoryview, recv_ns: int = 0, receive_stamps: bool = False) -> bool:
        """One serialized ``sensor_msgs/JointState``, as :meth:`add_imu_cdr`."""
        got = self._decode(cdr.decode_joint_state, data, "JointState", self.reject_joint)
        if got is not None:
            self.add_joint(recv_ns if receive_stamps else got[0], got[1], got[2], recv_ns)
        return got is not None

    def add_cdr_batch(self, datas: Sequence[bytes | memoryview], recv_ns: Sequence[int],
                      is_imu: Sequence[bool]) -> None:
        """Serialized messages of both streams in arrival order (``is_imu``: an Imu, else a JointState), as
        :meth:`add_imu_cdr` / :meth:`add_joint_cdr` one by one would take them, decoded a stream at a
        time (:func:`.cdr.decode_imu_batch`, :func:`.cdr.decode_joint_state_batch`); a message of another
        layout takes the per-message path (and is counted ``malformed`` there when it does not decode)."""
        imu_datas = list(compress(datas, is_imu))
        joint_datas = list(compress(datas, map(operator.not_, is_imu)))
        imu_got = cdr.decode_imu_batch(imu_datas) if imu_datas else None
        joint_got = cdr.decode_joint_state_batch(joint_datas) if joint_datas else None
        if self._batch_fast(imu_got, joint_got):
            return
        imu = [k for k, flag in enumerate(is_imu) if flag]
        joint = [k for k, flag in enumerate(is_imu) if not flag]
        decoded: list[Any] = [None] * len(datas)
        if imu_got is not None:
            fit, st, frame, w, f = imu_got
            rows = iter(zip(st.tolist(), w.tolist(), f.tolist()))
            for k, ok in zip(imu, fit.tolist()):
                if ok:
                    decoded[k] = (*next(rows), frame)
        if joint_got is not None:
            fit, st, names, pos, _ = joint_got
            joint_rows = iter(zip(st.tolist(), pos.tolist()))
            for k, ok in zip(joint, fit.tolist()):
                if ok:
                    decoded[k] = (*next(joint_rows), names)
        for k, got in enumerate(decoded):
            if got is None:
                (self.add_imu_cdr if is_imu[k] else self.add_joint_cdr)(datas[k], recv_ns[k])
            elif is_imu[k]:
                self.add_imu(got[0], got[1], got[2], got[3], recv_ns[k])
            else:
                self.add_joint(got[0], got[2], got[1], recv_ns[k])

    def _batch_fast(self, imu: tuple[Any, ...] | None, joint: tuple[Any, ...] | None) -> bool:
        """The batch at once, when it is plain: every message decoded, every stamp non-zero and one
        normal step (:meth:`StampSequence._normal`) after the last accepted one of its stream, with no
        candidate pending, and (turntable) the angle picked by name and finite. Then the state ends as
        :meth:`add_imu` / :meth:`add_joint` one by one would leave it (the two streams share nothing
        there, so their messages need not be taken in arrival order); returns False, having changed
        nothing, for anything else."""
        plan_imu = self._plain_stamps(self._imu_seq, imu[0], imu[1]) if imu is not None else True
        if plan_imu is False:
            return False
        if joint is not None:
            fit, st, names, pos, _ = joint
            if self._plain_stamps(self._joint_seq, fit, st) is False:
                return False
            names = list(names)
            n_pos = pos.shape[1] if pos.ndim == 2 else 0
            if self.joint in names:
                i = names.index(self.joint)
            elif len(names) <= 1 and n_pos == 1:
                i = 0
            else:
                return False
            if i >= n_pos:
                return False
            thetas = pos[:, i]
            if not np.isfinite(thetas).all():
                return False
        if imu is not None:
            self._imu_plain(imu[1], imu[2], imu[3], imu[4])
        if joint is not None:
            self._joint_plain(joint[1], thetas)
        return True

    @staticmethod
    def _plain_stamps(seq: StampSequence, fit: np.ndarray, st: np.ndarray) -> bool:
        if not len(fit) or not fit.all() or seq.cand or not st.all():
            return False
        steps = np.diff(st) if seq.last is None else np.diff(st, prepend=seq.last)
        return bool(((steps > 0) & (steps <= seq.max_gap_ns)).all())

    def _imu_plain(self, st: np.ndarray, frame: str, w: np.ndarray, f: np.ndarray) -> None:
        """:meth:`add_imu` of plain messages (see :meth:`_batch_fast`)."""
        n = len(st)
        ts: list[int] = st.tolist()
        self.counts.imu_messages += n
        self._stamped[0] = True
        self._imu_seq.last = ts[-1]
        period = self._period
        if period.ns is None:
            prev = self._last_imu
            for t in ts:
                if prev is not None:
                    period.add_step(t - prev)
                    if period.ns is not None:
                        break
                prev = t
        self._last_imu = ts[-1]
        changed = self.frame is not None and frame != self.frame
        self.frame = frame
        self._buf_ep.extend([self._imu_epoch] * n)
        self._buf_t.extend(ts)
        self._buf_w.extend(w)
        self._buf_f.extend(f)
        self._buf_frame.append(changed)
        self._buf_frame.extend([False] * (n - 1))
        self._buf_wall.extend([0.0] * n)
        self._buf_rej.append(tuple(self._rej_pending))
        self._buf_rej.extend([()] * (n - 1))
        self._buf_payload.extend([None] * n)
        self._rej_pending = []

    def _joint_plain(self, st: np.ndarray, thetas: np.ndarray) -> None:
        """:meth:`add_joint` of plain messages (see :meth:`_batch_fast`)."""
        ts: list[int] = st.tolist()
        self.counts.joint_messages += len(ts)
        self._stamped[1] = True
        self._joint_seq.last = ts[-1]
        self._tracks[self._joint_epoch].extend(ts, thetas.tolist())

    def _decode(self, decode: Callable[[bytes | memoryview], Any], data: bytes | memoryview, what: str,
                reject: Callable[[str], None]) -> Any:
        try:
            return decode(data)
        except cdr.CdrError as exc:
            self.last_malformed = f"{what}: {exc}"
            reject("malformed")
            return None

    def add_imu(self, stamp_ns: int, omega_p: Sequence[float], f_p: Sequence[float], frame_id: str = "",
                recv_ns: int = 0, wall_s: float = 0.0, payload: object = None) -> None:
        """One IMU message: stamp (0: see the module docstring), rate and specific force in p; ``wall_s``
        its arrival on a monotonic clock (used only with ``hold_wall_s``); ``payload`` comes back with
        the sample (:attr:`Released.payload`)."""
        self.counts.imu_messages += 1
        t = self._time(0, stamp_ns, recv_ns)
        if t is None:
            self._rej_pending.append("zero_stamp")
            return
        action, items, rejected = self._imu_seq.offer(t, (t, tuple(omega_p), tuple(f_p), frame_id, wall_s,
                                                         payload))
        self._rej_pending.extend(rejected)
        if action == StampSequence.EPOCH:
            self._new_imu_epoch()
        elif action == StampSequence.ACCEPT and self._last_imu is not None:
            self._period.add_step(t - self._last_imu)
        if items:
            self._last_imu = items[-1][0]
        for ti, w, f, frame, wall, pl in items:
            changed = self.frame is not None and frame != self.frame
            self.frame = frame
            self._buf_ep.append(self._imu_epoch)
            self._buf_t.append(ti)
            self._buf_w.append(w)
            self._buf_f.append(f)
            self._buf_frame.append(changed)
            self._buf_wall.append(wall)
            self._buf_rej.append(tuple(self._rej_pending))
            self._buf_payload.append(pl)
            self._rej_pending = []

    def reject_imu(self, reason: str) -> None:
        """An IMU message that gave no sample (e.g. ``malformed``): counted with the next sample."""
        self.counts.imu_messages += 1
        self._rej_pending.append(reason)

    def add_joint(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                  recv_ns: int = 0) -> None:
        """One JointState message; the turntable angle is picked by name (see :func:`pick_joint`)."""
        c = self.counts
        c.joint_messages += 1
        theta, why = pick_joint(names, positions, self.joint)
        if theta is None:
            c.reject_joint(why)
            return
        t = self._time(1, stamp_ns, recv_ns)
        if t is None:
            c.reject_joint("zero_stamp")
            return
        action, items, rejected = self._joint_seq.offer(t, (t, theta))
        for r in rejected:
            c.reject_joint(r)
        if action == StampSequence.EPOCH:
            self._joint_epoch += 1
            self._ensure_track(self._joint_epoch)
        track = self._tracks[self._joint_epoch]
        for ti, th in items:
            track.add(ti, th)

    def reject_joint(self, reason: str) -> None:
        """A turntable message that gave no angle (e.g. ``malformed``)."""
        self.counts.joint_messages += 1
        self.counts.reject_joint(reason)

    def _time(self, stream: int, stamp_ns: int, recv_ns: int) -> int | None:
        """The message's time: its stamp; for a zero stamp, the receive time in a stream that never had
        a stamp, else None (rejected)."""
        if stamp_ns != 0:
            self._stamped[stream] = True
            return int(stamp_ns)
        if self._stamped[stream]:
            return None
        self.counts.zero_stamps += 1
        return int(recv_ns)

    def _new_imu_epoch(self) -> None:
        """The IMU stream looped: its next samples pair with the next turntable epoch. What is left of the
        old epoch is still released by the usual rule (see :meth:`_decided`), not at once: the turntable
        samples of its end may still be on their way."""
        self.counts.epochs += 1
        self._imu_epoch += 1
        self._ensure_track(self._imu_epoch)

    def _ensure_track(self, epoch: int) -> None:
        while len(self._tracks) <= epoch:
            self._tracks.append(_JointTrack())

    # ------------------------------------------------------------------ output
    @property
    def nominal_dt(self) -> float | None:
        return self._period.dt

    @property
    def nominal_ns(self) -> int | None:
        return self._period.ns

    @property
    def waiting(self) -> int:
        """IMU samples buffered, waiting for their angle."""
        return len(self._buf_t)

    def release(self, flush: bool = False, now_wall_s: float | None = None) -> list[Released]:
        """Everything whose class is decided now, in order (``flush``: end of data, decide all).

        Live (``hold_wall_s`` > 0, ``now_wall_s`` given), a sample that no turntable sample covers also
        waits ``hold_wall_s`` of wall time before it is decided without one: an accelerated feed has
        little wall time in ``turntable_timeout_s`` of stamps, less than a loaded machine (or a driver
        started later) may take to deliver the other stream."""
        self._now_wall = now_wall_s
        self._pair(flush)
        out, self._out = self._out, []
        return out

    def _pair(self, flush: bool) -> None:
        """Release, epoch by epoch in order, the samples whose class is decided."""
        while self._buf_t and (self._period.ns is not None or flush):
            n, seg = self._decided(flush)
            if n == 0:
                return
            self._emit(n)
            if n < seg:
                return

    def _decided(self, flush: bool) -> tuple[int, int]:
        """(how many of the oldest epoch's buffered samples are decided, how many it has)."""
        t, ep = self._buf_t, self._buf_ep[0]
        seg = bisect.bisect_right(self._buf_ep, ep)
        if flush:
            return seg, seg
        jt = self._tracks[ep].t
        covered = bisect.bisect_right(t, jt[-1], 0, seg) if jt else 0
        if ep < self._imu_epoch:
            # The IMU stream has moved on: this epoch's turntable samples are complete once the turntable
            # stream moved on too, or once the new epoch has run the timeout without them.
            complete = self._joint_epoch > ep or t[-1] - t[seg] >= self.timeout_ns
            waited = seg if complete else 0
        else:
            waited = bisect.bisect_right(t, t[-1] - self.timeout_ns, 0, seg)
        if self.hold_wall_s > 0.0 and self._now_wall is not None:
            waited = min(waited, bisect.bisect_right(self._buf_wall, self._now_wall - self.hold_wall_s))
        return max(covered, waited), seg

    def _classify(self, track: _JointTrack, stamps: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(theta, no_encoder, uncovered) of consecutive stamps of one epoch (module docstring)."""
        n = len(stamps)
        jt, tmo = track.t, self.timeout_ns
        if not jt:
            return np.zeros(n), np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
        j0 = max(0, bisect.bisect_right(jt, int(stamps[0])) - 1)
        j1 = min(len(jt), bisect.bisect_left(jt, int(stamps[-1])) + 1)
        js = np.array(jt[j0:j1], dtype=np.int64)
        ref = int(js[0])  # interpolate in ns relative to a turntable stamp: exact in float64
        theta = np.interp((stamps - ref).astype(float), (js - ref).astype(float),
                          np.array(track.theta[j0:j1]))
        before = stamps < track.first
        after = stamps > jt[-1]
        idx = np.searchsorted(js, stamps, side="right")
        lo = js[np.clip(idx - 1, 0, len(js) - 1)]
        hi = js[np.clip(idx, 0, len(js) - 1)]
        paused = ~before & ~after & (lo != stamps) & (hi - lo > tmo)
        static = before & (track.first - stamps > tmo)
        uncovered = (before & ~static) | after | paused
        theta[static] = 0.0
        return theta, static, uncovered

    def _emit(self, n: int) -> None:
        """Release the oldest ``n`` buffered samples (one epoch), split where a restart begins."""
        ep = self._buf_ep[0]
        restart = ""
        if ep != self._released_epoch:
            restart = EPOCH_RESTART
            self._released_epoch = ep
            self._last_released = None
        track = self._tracks[ep]
        stamps = np.array(self._buf_t[:n], dtype=np.int64)
        theta, static, uncovered = self._classify(track, stamps)
        parts = [(0, n, restart)]
        if static.any():
            self._static_epochs.add(ep)
        if ep in self._static_epochs and track.first is not None and not static.all():
            k = int(np.argmax(~static))  # the turntable started: a new alignment after the static samples
            self._static_epochs.discard(ep)
            parts = [(0, k, restart), (k, n, TURNTABLE_STARTED)] if k else \
                [(0, n, restart or TURNTABLE_STARTED)]
        w, f = self._buf_w.take(n), self._buf_f.take(n)
        for a, b, why in parts:
            self._out.append(Released(
                stamps[a:b], w[a:b], f[a:b], theta[a:b], static[a:b],
                uncovered[a:b], self._lost(stamps[a:b]), np.array(self._buf_frame[a:b], dtype=bool),
                self._buf_rej[a:b], self._buf_payload[a:b], why))
        del self._buf_t[:n], self._buf_frame[:n], self._buf_rej[:n]
        del self._buf_wall[:n], self._buf_ep[:n], self._buf_payload[:n]
        if track.t:
            track.trim(int(stamps[-1]))

    def _lost(self, stamps: np.ndarray) -> np.ndarray:
        """Samples missing before each released one (a step over LOST_FACTOR nominal periods)."""
        prev = stamps[0] if self._last_released is None else self._last_released
        steps = np.diff(np.concatenate([[prev], stamps]))
        self._last_released = int(stamps[-1])
        nominal = self._period.ns
        if nominal is None:
            return np.zeros(len(stamps), dtype=np.int64)
        return np.where(steps > LOST_FACTOR * nominal, np.rint(steps / nominal).astype(np.int64) - 1, 0)
