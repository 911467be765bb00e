"""The one ingest front end: messages in (either stream, any arrival order), paired samples out.

The node and ``dov-align replay`` hand every IMU and turntable message to :class:`Ingest` as it comes
(arrival order in the node, bag order in replay). What comes out depends on the stamps only:

* **Stamp policy.** Time is ``header.stamp``; a zero stamp takes the receive time the adapter passes
  (the node's clock, the bag's record time) and is counted.
* **Sequence policy, per stream** (:class:`StampSequence`): a stamp equal to the last accepted one is a
  ``duplicate``; a stamp that steps back, or forward by more than ``max_gap_s``, is a candidate. One
  that the next normal stamp contradicts is an outlier (``out_of_order`` when it stepped back by less
  than :data:`BACKJUMP_S`, else ``stamp_outlier``) and is rejected; only :data:`CONFIRM_SAMPLES`
  consecutive, mutually consistent candidates make a new epoch (a bag loop, a restarted driver): a
  single jumped stamp never restarts anything.
* **Joint selection**: the position of ``turntable_joint`` by name, or the only joint's position of a
  one-joint message (named or not); anything else is rejected (``joint_name``, ``no_position``,
  ``nonfinite``). A wrong choice cannot pass unnoticed: the gyro/encoder check (:mod:`.checks`) sees it.
* **Pairing in stamp time.** An IMU sample is released when the turntable stream of its epoch covers
  its stamp (a joint sample at or after it exists: the angle is interpolated), or when the IMU stream
  has run ``turntable_timeout_s`` past it without one: then the last angle is held (``held``) or, with no
  joint sample in the epoch at all, the base is taken as static (``no_encoder``). Which messages came
  first never matters, as long as one stream does not lag the other by more than the timeout.
* **Epochs.** Each stream counts its own epochs; IMU epoch k pairs with joint epoch k, so a looping bag
  whose two streams loop one after the other pairs the right loops. A new IMU epoch restarts the
  alignment (after releasing what is left of the old one).
* **Lost samples** are counted from the stamp period (nominal = median of the first intervals).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "BACKJUMP_S", "CONFIRM_SAMPLES", "Ingest", "IngestStats", "LOST_FACTOR", "NOMINAL_FROM_INTERVALS",
    "Released", "StampSequence", "WAIT_MAX_S", "pick_joint"
]

BACKJUMP_S = 0.5
"""A stamp stepping back by less than this is ``out_of_order``; by more, a ``stamp_outlier``."""
CONFIRM_SAMPLES = 20
"""Consecutive consistent jumped stamps that make a new epoch (a loop or a restarted stream)."""
NOMINAL_FROM_INTERVALS = 20
LOST_FACTOR = 1.5
WAIT_MAX_S = 60.0
"""Live: IMU stamp time after which a sample is decided even while the turntable stream still delivers
(one lagging more and more behind must not hold the IMU stream back without bound)."""
"""A step longer than this many nominal periods has lost ``round(step / nominal) - 1`` samples."""


@dataclass
class IngestStats:
    """Counters of the front end (reported on /diagnostics and in the replay JSON)."""

    imu_messages: int = 0
    joint_messages: int = 0
    imu_rejected: dict[str, int] = field(default_factory=dict)
    joint_rejected: dict[str, int] = field(default_factory=dict)
    zero_stamps: int = 0
    frame_changes: int = 0
    epochs: int = 0  # new epochs after the first (loops, restarted streams)
    held: int = 0  # samples released with a held angle (joint stream stale or not yet started)
    no_encoder: int = 0  # samples released as static: no joint sample in their epoch
    lost: int = 0  # IMU samples missing from the stamp period
    released: int = 0

    def reject(self, stream: str, reason: str) -> None:
        d = self.imu_rejected if stream == "imu" else self.joint_rejected
        d[reason] = d.get(reason, 0) + 1


class StampSequence:
    """Per-stream sequence policy (see the module docstring). :meth:`offer` returns what to do."""

    ACCEPT, REJECT, EPOCH, PENDING = "accept", "reject", "epoch", "pending"

    def __init__(self, max_gap_ns: int, confirm: int = CONFIRM_SAMPLES):
        self.max_gap_ns = max_gap_ns
        self.confirm = confirm
        self.last: int | None = None
        self.cand: list[tuple[int, object]] = []

    def _normal(self, step: int) -> bool:
        return 0 < step <= self.max_gap_ns

    def offer(self, t: int, item: object) -> tuple[str, list, list[str]]:
        """(action, items, reasons): ``accept`` -> [item]; ``epoch`` -> the new epoch's first items;
        ``reject``/``pending`` -> []. ``reasons`` names every item rejected by this call."""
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
        self.last = self.cand[-1][0]
        self.cand = []
        return self.EPOCH, items, rejected

    def _why(self, t: int) -> str:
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


@dataclass
class Released:
    """IMU samples with their angle, in stamp order: stamps (N,) int64 ns, omega_p and f_p (N, 3), theta
    (N,) rad, and per sample what the front end saw: ``held`` (no encoder sample covered the stamp),
    ``no_encoder`` (no encoder sample in the epoch: static), ``lost`` (samples missing just before it,
    from the stamp period), ``frame_change`` (its frame_id differs from the previous sample's),
    ``rejected`` (reasons of the IMU messages rejected just before it). ``restart`` comes before them.
    Attributing everything to samples makes every count a function of the stamps, not of arrival."""

    stamp_ns: np.ndarray
    omega_p: np.ndarray
    f_p: np.ndarray
    theta: np.ndarray
    held: np.ndarray
    no_encoder: np.ndarray
    lost: np.ndarray
    frame_change: np.ndarray
    rejected: list[tuple[str, ...]]
    restart: str = ""

    def __len__(self) -> int:
        return len(self.stamp_ns)


class _JointTrack:
    """Encoder samples of one epoch, angles unwrapped: each raw angle takes the turn count that puts it
    nearest to the angle predicted from the last two samples (so a gap in the stream longer than half
    a turn at constant rate still unwraps right)."""

    def __init__(self) -> None:
        self.t: list[int] = []
        self.theta: list[float] = []

    def add(self, t: int, raw: float) -> None:
        if self.t:
            predicted = self.theta[-1]
            if len(self.t) > 1 and self.t[-1] > self.t[-2]:
                rate = (self.theta[-1] - self.theta[-2]) / (self.t[-1] - self.t[-2])
                predicted += rate * (t - self.t[-1])
            raw += 2.0 * math.pi * round((predicted - raw) / (2.0 * math.pi))
        self.t.append(t)
        self.theta.append(raw)

    def trim(self, before: int) -> None:
        """Forget samples no later release needs (keeps the bracket of ``before``)."""
        k = bisect.bisect_right(self.t, before) - 1
        if k > 256:
            del self.t[:k]
            del self.theta[:k]


class Ingest:
    """See the module docstring. Feed :meth:`add_imu` / :meth:`add_joint`; take :meth:`release`."""

    def __init__(self, turntable_joint: str = "turntable", turntable_timeout_s: float = 2.0,
                 max_gap_s: float = 5.0, hold_wall_s: float = 0.0):
        self.joint = turntable_joint
        self.timeout_ns = int(round(turntable_timeout_s * 1e9))
        self.hold_wall_s = hold_wall_s
        self.stats = IngestStats()
        max_gap_ns = int(round(max_gap_s * 1e9))
        self._imu_seq = StampSequence(max_gap_ns)
        self._joint_seq = StampSequence(max_gap_ns)
        self._tracks: list[_JointTrack] = [_JointTrack()]
        self._imu_epoch = 0
        self._joint_epoch = 0
        self._released_epoch = 0
        self._buf_ep: list[int] = []  # the IMU epoch of each buffered sample (non-decreasing)
        self._buf_t: list[int] = []
        self._buf_w: list[tuple[float, float, float]] = []
        self._buf_f: list[tuple[float, float, float]] = []
        self._buf_frame: list[bool] = []
        self._buf_rej: list[tuple[str, ...]] = []
        self._rej_pending: list[str] = []
        self._last_released: int | None = None
        self._now_wall: float | None = None
        self._joint_heard: float | None = None  # wall time the turntable stream last gave an angle (live)
        self._out: list[Released] = []
        self._frame: str | None = None
        self._intervals: list[int] = []
        self._last_imu: int | None = None
        self.nominal_ns: int | None = None

    # ------------------------------------------------------------------ input
    def add_imu(self, stamp_ns: int, omega_p: Sequence[float], f_p: Sequence[float], frame_id: str = "",
                recv_ns: int = 0) -> None:
        """One IMU message: stamp (0: use ``recv_ns``), rate and specific force in p."""
        st = self.stats
        st.imu_messages += 1
        t = self._stamp(stamp_ns, recv_ns)
        action, items, rejected = self._imu_seq.offer(t, (t, tuple(omega_p), tuple(f_p), frame_id))
        for why in rejected:
            st.reject("imu", why)
        self._rej_pending.extend(rejected)
        if action == StampSequence.EPOCH:
            self._new_imu_epoch()
        elif action == StampSequence.ACCEPT and self._last_imu is not None:
            self._learn_period(t - self._last_imu)
        if items:
            self._last_imu = items[-1][0]
        for ti, w, f, frame in items:
            changed = self._frame is not None and frame != self._frame
            st.frame_changes += changed
            self._frame = frame
            self._buf_ep.append(self._imu_epoch)
            self._buf_t.append(ti)
            self._buf_w.append(w)
            self._buf_f.append(f)
            self._buf_frame.append(changed)
            self._buf_rej.append(tuple(self._rej_pending))
            self._rej_pending = []

    def add_joint(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                  recv_ns: int = 0, wall_s: float | None = None) -> None:
        """One JointState message; the turntable angle is picked by name (see :func:`pick_joint`).
        ``wall_s``: when it arrived (monotonic clock; live only, see :meth:`release`)."""
        st = self.stats
        st.joint_messages += 1
        theta, why = pick_joint(names, positions, self.joint)
        if theta is None:
            st.reject("joint", why)
            return
        t = self._stamp(stamp_ns, recv_ns)
        action, items, rejected = self._joint_seq.offer(t, (t, theta))
        for r in rejected:
            st.reject("joint", r)
        if action == StampSequence.EPOCH:
            self._joint_epoch += 1
            self._ensure_track(self._joint_epoch)
        track = self._tracks[self._joint_epoch]
        for ti, th in items:
            track.add(ti, th)
        if wall_s is not None:  # the turntable stream is alive
            self._joint_heard = wall_s if self._joint_heard is None else max(self._joint_heard, wall_s)

    def _stamp(self, stamp_ns: int, recv_ns: int) -> int:
        if stamp_ns == 0:
            self.stats.zero_stamps += 1
            return int(recv_ns)
        return int(stamp_ns)

    def _learn_period(self, step: int) -> None:
        if self.nominal_ns is None:
            self._intervals.append(step)
            if len(self._intervals) >= NOMINAL_FROM_INTERVALS:
                self.nominal_ns = int(np.median(self._intervals))

    def _new_imu_epoch(self) -> None:
        """The IMU stream looped: its next samples pair with the next encoder epoch. What is left of the
        old epoch is still released by the usual rule (see :meth:`_pair`), not at once: the encoder
        samples of its end may still be on their way."""
        self.stats.epochs += 1
        self._imu_epoch += 1
        self._ensure_track(self._imu_epoch)

    def _ensure_track(self, epoch: int) -> None:
        while len(self._tracks) <= epoch:
            self._tracks.append(_JointTrack())

    # ------------------------------------------------------------------ output
    @property
    def nominal_dt(self) -> float | None:
        return None if self.nominal_ns is None else self.nominal_ns * 1e-9

    @property
    def waiting(self) -> int:
        """IMU samples buffered, waiting for their angle."""
        return len(self._buf_t)

    def release(self, flush: bool = False, now_wall_s: float | None = None) -> list[Released]:
        """Everything whose angle is decided now, in order (``flush``: end of data, decide all).

        Live (``hold_wall_s`` > 0, ``now_wall_s`` given), a sample no turntable sample covers is decided
        without one only once the turntable stream has given no angle for ``hold_wall_s`` of wall time
        (it stopped, or never started), or once the IMU stream has run :data:`WAIT_MAX_S` past it: a
        stream accelerated 20x has only 0.1 s of wall time in a 2 s stamp timeout, and the turntable
        messages of a loaded machine, or of a driver that lags, may come seconds after the IMU's; while
        they keep coming the samples wait for them, so the pairing is the replay's."""
        self._now_wall = now_wall_s
        self._pair(flush)
        out, self._out = self._out, []
        return out

    def _pair(self, flush: bool) -> None:
        """Release, epoch by epoch in order, the samples whose angle is decided."""
        while self._buf_t and (self.nominal_ns is not None or flush):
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
            # The IMU stream has moved on: this epoch's encoder samples are complete once the encoder
            # stream moved on too, or once the new epoch has run the timeout without them.
            complete = self._joint_epoch > ep or t[-1] - t[seg] >= self.timeout_ns
            waited = seg if complete else 0
        else:
            waited = bisect.bisect_right(t, t[-1] - self.timeout_ns, 0, seg)
        if self.hold_wall_s > 0.0 and self._now_wall is not None:
            if self._joint_heard is None:  # silent since the first look: the hold runs from now
                self._joint_heard = self._now_wall
            if self._now_wall - self._joint_heard < self.hold_wall_s:  # the turntable stream is alive
                waited = min(waited, bisect.bisect_right(t, t[-1] - int(WAIT_MAX_S * 1e9), 0, seg))
        return max(covered, waited), seg

    def _emit(self, n: int) -> None:
        t, ep = self._buf_t, self._buf_ep[0]
        restart = ""
        if ep != self._released_epoch:
            restart = "IMU stamps jumped (new epoch: bag loop or restarted stream)"
            self._released_epoch = ep
            self._last_released = None
        track = self._tracks[ep]
        jt = track.t
        stamps = np.array(t[:n], dtype=np.int64)
        if jt:
            j0 = max(0, bisect.bisect_right(jt, t[0]) - 1)
            j1 = min(len(jt), bisect.bisect_left(jt, t[n - 1]) + 1)
            js = np.array(jt[j0:j1], dtype=np.int64)
            ref = int(js[0])  # interpolate in ns relative to a joint stamp: exact in float64
            theta = np.interp((stamps - ref).astype(float), (js - ref).astype(float),
                              np.array(track.theta[j0:j1]))
            held = (stamps > jt[-1]) | (stamps < jt[0])
            no_enc = np.zeros(n, dtype=bool)
            self.stats.held += int(np.count_nonzero(held))
            track.trim(int(stamps[-1]))
        else:
            theta = np.zeros(n)
            held = np.zeros(n, dtype=bool)
            no_enc = np.ones(n, dtype=bool)
            self.stats.no_encoder += n
        lost = self._lost(stamps)
        rel = Released(stamps, np.array(self._buf_w[:n], dtype=float).reshape(n, 3),
                       np.array(self._buf_f[:n], dtype=float).reshape(n, 3), theta, held, no_enc, lost,
                       np.array(self._buf_frame[:n], dtype=bool), self._buf_rej[:n], restart)
        del self._buf_t[:n], self._buf_w[:n], self._buf_f[:n], self._buf_frame[:n], self._buf_rej[:n]
        del self._buf_ep[:n]
        self.stats.released += n
        self._out.append(rel)

    def _lost(self, stamps: np.ndarray) -> np.ndarray:
        """Samples missing before each released one (a step over LOST_FACTOR nominal periods)."""
        prev = stamps[0] if self._last_released is None else self._last_released
        steps = np.diff(np.concatenate([[prev], stamps]))
        self._last_released = int(stamps[-1])
        if self.nominal_ns is None:
            return np.zeros(len(stamps), dtype=np.int64)
        lost = np.where(steps > LOST_FACTOR * self.nominal_ns,
                        np.rint(steps / self.nominal_ns).astype(np.int64) - 1, 0)
        self.stats.lost += int(lost.sum())
        return lost
