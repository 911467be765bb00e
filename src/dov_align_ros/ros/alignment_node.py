"""``alignment_node``: the live alignment, the same code path as ``dov-align replay``.

Every IMU sample goes through :class:`~dov_align_ros.core.turntable_sync.TurntableSync` (turntable angle
interpolated to the IMU stamp) into :meth:`AlignmentPipeline.push`, in arrival order, so the same data
gives the same numbers as replay (the pipeline is independent of how samples are split into pushes).

Topics (relative names):

* subscribes ``imu/data_raw`` and ``turntable/joint_states`` with sensor-data QoS (best effort,
  depth ``imu_qos_depth``), ``reference/attitude`` and ``fix`` with transient-local reliable QoS. The
  two sensor streams are waited on by an input thread of their own (:mod:`.input_pump`), through a
  companion node ``<name>_input`` (same namespace, global remappings) that no executor spins;
* publishes ``imu/data`` (each finite input sample with the orientation of p in ENU,
  ``C_b^n Rz(theta)``, and the attitude variances; ``orientation_covariance[0] = -1`` until the coarse
  alignment is done, the orientation being the provisional coarse one from 10 s on) right when the
  sample's turntable angle is known, and at ``publish_rate_hz`` ``alignment/attitude``,
  ``alignment/misalignment``, ``alignment/dov`` (once a reference attitude is known), and from the
  fine alignment on ``alignment/gyro_bias``, ``alignment/accel_bias`` (Kalman states);
* ``/diagnostics`` at 1 Hz; service ``alignment/restart`` (std_srvs/Trigger).

QoS of the outputs: ``alignment/*`` are RELIABLE + TRANSIENT_LOCAL, depth 1. A default-QoS subscriber
(reliable, volatile) is compatible and receives every message while it is connected; the final values
are re-published at ``publish_rate_hz`` once ``done``, so even a late default-QoS subscriber gets them
within one period, and a late subscriber asking for TRANSIENT_LOCAL durability gets the last (final)
value at once, from the DDS history (the only way to receive latched data in DDS: durability is
requested by the reader). ``imu/data`` is RELIABLE + VOLATILE.

End of data: a live stream has no end marker, so after ``finish_timeout_s`` (wall clock) without IMU
samples a running alignment is finished with what it has (``AlignmentPipeline.finish``, as replay does
at the end of a bag). Changing an alignment parameter at run time restarts the alignment with it.

Time is the ``header.stamp`` of the samples (``stamp_source: header``), so the node works under
``use_sim_time`` and accelerated simulation without any clock; timers run on the steady clock.

Bad input never reaches the estimator unnoticed: the pipeline rejects NaN/Inf, saturated, duplicate and
out-of-order samples, bridges and counts gaps, and restarts on a stamp jumping back (bag loop) or a gap
longer than ``max_gap_s``; the node resets the turntable pairing on such a jump (a looping bag restarts
both streams), counts IMU frame changes, unknown joint names and bad reference messages, watches for
missing streams, and reports everything on ``/diagnostics``.
"""

from __future__ import annotations

import functools
import math
import sys
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from ..core.config import AlignmentConfig
from ..core.input_guard import BACKJUMP_RESTART_S
from ..core.units import ARCSEC
from .conversions import (
    UNKNOWN_COVARIANCE,
    covariance_diag,
    fill_vector3,
    joint_position,
    quat_times_rz,
    set_stamp,
    stamp_ns,
    unit_quaternion,
)
from .diagnostics import BAD_INPUT_WINDOW_S, NodeHealth, build_status
from .input_pump import make_pump, take_all
from .params import (
    ALIGNMENT_PARAM_NAMES,
    NODE_PARAMS,
    alignment_descriptor,
    check_node_param,
    double_param_names,
    node_descriptor,
    reference_from_param,
    split_changes,
    validate_changes,
)
from .runtime import (
    StartupError,
    latched_qos,
    param_error_text,
    reliable_qos,
    run_node,
    sensor_qos,
    widen_int_overrides,
)

NODE_NAME = "alignment_node"
ENU_FRAME = "enu"
BACKJUMP_NS = int(BACKJUMP_RESTART_S * 1e9)
PRE_SITE_MAX_SAMPLES = 200_000  # samples held while no site is known (then released and skipped)
JOINT_FUTURE_MAX = 5000  # joint samples of a new epoch (looped stream) awaiting the IMU's loop
TAKE_LIMIT = 5000  # messages taken per stream in one drain round (timers stay responsive)
IMU_LOST_S = 1.0  # wall seconds without IMU data before the stream counts as lost


def _locked(method):
    """Run a callback under the node's lock (the input thread and the executor share the state)."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with self._lock:
            return method(self, *args, **kwargs)
    return wrapper


def _make_node_class():
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState, NavSatFix
    from std_srvs.srv import Trigger

    from ..core.pipeline import AlignmentPipeline
    from ..core.turntable_sync import TurntableSync

    class AlignmentNode(Node):
        def __init__(self, **kwargs):
            super().__init__(NODE_NAME, **kwargs)
            widen_int_overrides(self, double_param_names())
            defaults = AlignmentConfig().to_params()
            try:
                for name in ALIGNMENT_PARAM_NAMES:
                    self.declare_parameter(name, defaults[name], alignment_descriptor(name))
                for p in NODE_PARAMS:
                    self.declare_parameter(p.name, p.default, node_descriptor(p))
            except Exception as exc:
                raise StartupError(param_error_text(exc)) from exc
            try:
                self.cfg = AlignmentConfig.from_params(
                    {n: self.get_parameter(n).value for n in ALIGNMENT_PARAM_NAMES})
            except ValueError as exc:
                raise StartupError(str(exc)) from exc
            self.np: dict[str, Any] = {}
            for p in NODE_PARAMS:
                value = self.get_parameter(p.name).value
                why = check_node_param(p.name, value)
                if why:
                    raise StartupError(why)
                self.np[p.name] = value
            self._warn_unknown_overrides()

            self._lock = threading.RLock()
            self.health = NodeHealth()
            self._q_ref_param = reference_from_param(self.np["reference_q_xyzw"])
            self._q_ref_topic: np.ndarray | None = None
            self._fix_site: tuple[float, float, float] | None = None
            self._new_pipeline(self.cfg, restarts=0)
            self._new_sync()
            self._last_phase = self.pipeline.phase
            self._held_base = 0
            # Stream epochs (a looping bag): last stamps of each stream, joints of a new loop waiting
            # for the IMU's loop, old-loop joints to drop after the IMU looped.
            self._imu_last_ns: int | None = None
            self._joint_last_ns: int | None = None
            self._joint_future: list[tuple[int, float]] = []
            self._await_joint_loop = False
            self._ibuf_t: list[int] = []
            self._ibuf_w: list[tuple[float, float, float]] = []
            self._ibuf_f: list[tuple[float, float, float]] = []
            self._jbuf_t: list[int] = []
            self._jbuf_th: list[float] = []
            self._pending_msgs: deque = deque()  # Imu messages inside the sync, in its order
            self._last_imu_wall: float | None = None
            self._last_joint_wall: float | None = None
            self._finished_idle = False
            self._imu_lost_now = False
            self._bad_since: dict[str, float] = {}
            self._prev_counts: dict[str, int] = {}
            self._rate_count = 0
            self._rate_t0 = time.monotonic()
            self._warned: set[str] = set()
            self._q_bn: np.ndarray | None = None
            self._cov = UNKNOWN_COVARIANCE.copy()
            self._result = None

            depth = int(self.np["imu_qos_depth"])
            sensor = sensor_qos(depth)
            latched_in = latched_out = latched_qos()
            live_out = reliable_qos(1000)
            from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
            self._setup_input(Imu, JointState, sensor,
                              SubscriptionEventCallbacks(use_default_callbacks=False))
            # Outputs: no QoS-event handlers (each one is one more entity in every executor wait).
            quiet = PublisherEventCallbacks(use_default_callbacks=False)
            self.sub_ref = self.create_subscription(QuaternionStamped, "reference/attitude",
                                                    self._on_reference, latched_in)
            self.sub_fix = self.create_subscription(NavSatFix, "fix", self._on_fix, latched_in)
            def pub(msg_type, topic, qos):
                return self.create_publisher(msg_type, topic, qos, event_callbacks=quiet)

            self.pub_imu = pub(Imu, "imu/data", live_out)
            self.pub_att = pub(QuaternionStamped, "alignment/attitude", latched_out)
            self.pub_mis = pub(Vector3Stamped, "alignment/misalignment", latched_out)
            self.pub_dov = pub(Vector3Stamped, "alignment/dov", latched_out)
            self.pub_gb = pub(Vector3Stamped, "alignment/gyro_bias", latched_out)
            self.pub_ab = pub(Vector3Stamped, "alignment/accel_bias", latched_out)
            self.pub_diag = pub(DiagnosticArray, "/diagnostics", 10)
            self.srv_restart = self.create_service(Trigger, "alignment/restart", self._on_restart)
            self._msg_types = (QuaternionStamped, Vector3Stamped, DiagnosticArray)

            self._steady = Clock(clock_type=ClockType.STEADY_TIME)
            period = 1.0 / float(self.np["publish_rate_hz"])
            self.timer_out = self.create_timer(period, self._on_publish_timer, clock=self._steady)
            self.timer_diag = self.create_timer(1.0, self._on_diag_timer, clock=self._steady)
            self.add_on_set_parameters_callback(self._on_set_parameters)
            self.add_post_set_parameters_callback(self._after_set_parameters)
            if self.pump is not None:
                self.pump.start()
            site = self.pipeline.site
            self.get_logger().info(
                "alignment_node ready: site "
                + (f"{site[0]:.6f}, {site[1]:.6f}, {site[2]:.1f} m (parameters)" if site else "from fix")
                + f"; timeline coarse {self.cfg.coarse_s:g} s, fine {self.cfg.fine_s:g} s "
                  f"(reuse {self.cfg.reuse_s:g} s); stamps from {self.np['stamp_source']}")

        # ---------------------------------------------------------------- set-up helpers
        def _warn_unknown_overrides(self) -> None:
            overrides = getattr(self, "_parameter_overrides", None)
            if not isinstance(overrides, dict):
                return
            unknown = sorted(n for n in overrides if not self.has_parameter(n) and n != "use_sim_time"
                             and not n.startswith("qos_overrides."))
            if unknown:
                self.get_logger().warning(f"ignoring unknown parameter(s): {', '.join(unknown)}")

        def _new_pipeline(self, cfg: AlignmentConfig, restarts: int) -> None:
            self.cfg = cfg
            self.pipeline = AlignmentPipeline(cfg)
            self.pipeline.stats.restarts = restarts
            self._apply_site()
            self._apply_reference()

        def _new_sync(self) -> None:
            self.sync = TurntableSync(expect_turntable=None, timeout_s=float(self.np["turntable_timeout_s"]))

        def _apply_site(self) -> None:
            if self.cfg.has_site:
                c = self.cfg
                self.health.site_text = f"{c.latitude_deg:.6f}, {c.longitude_deg:.6f}, {c.height_m:.1f} m " \
                                        "(parameters)"
            elif self._fix_site is not None and self.np["site_from_fix"]:
                self.pipeline.set_site(*self._fix_site)
                lat, lon, h = self._fix_site
                self.health.site_text = f"{lat:.6f}, {lon:.6f}, {h:.1f} m (fix)"
            else:
                self.health.site_text = "none (waiting for fix)" if self.np["site_from_fix"] else \
                    "none (site_from_fix is false and latitude_deg/longitude_deg are NaN)"

        def _apply_reference(self) -> None:
            q = None
            if self.np["reference_from_topic"] and self._q_ref_topic is not None:
                q, self.health.reference_state = self._q_ref_topic, "topic"
            elif self._q_ref_param is not None:
                q, self.health.reference_state = self._q_ref_param, "parameter"
            if q is not None:
                self.pipeline.set_reference(q)

        def _warn_once(self, key: str, text: str) -> None:
            if key not in self._warned:
                self._warned.add(key)
                self.get_logger().warning(text)

        # ---------------------------------------------------------------- input
        def _stamp_of(self, header) -> int:
            if self.np["stamp_source"] == "receive":
                return self.get_clock().now().nanoseconds
            s = stamp_ns(header.stamp)
            if s == 0:
                self._warn_once("zero_stamp", "zero header stamps: using the receive time for them")
                return self.get_clock().now().nanoseconds
            return s

        def _setup_input(self, Imu, JointState, qos, events) -> None:
            """IMU and joint subscriptions on the companion node, pumped by their own thread; or, if
            this rclpy lacks what the pump needs, on this node with one executor callback per message."""
            import rclpy

            try:
                inode = rclpy.create_node(
                    f"{self.get_name()}_input", context=self.context,
                    cli_args=["--ros-args", "-r", f"__node:={self.get_name()}_input"],
                    start_parameter_services=False, enable_rosout=False)
                sub_j = inode.create_subscription(JointState, "turntable/joint_states", lambda m: None, qos,
                                                  event_callbacks=events)
                sub_i = inode.create_subscription(Imu, "imu/data_raw", lambda m: None, qos,
                                                  event_callbacks=events)
                pump = make_pump(self.context, [sub_j, sub_i], self._on_input, self._lock,
                                 self._on_pump_error)
            except Exception as exc:  # pragma: no cover - depends on the rclpy build
                self.get_logger().warning(f"input thread unavailable ({exc}); using executor callbacks")
                pump = None
            if pump is None:
                self.sub_imu = self.create_subscription(Imu, "imu/data_raw", self._on_imu, qos,
                                                        event_callbacks=events)
                self.sub_joint = self.create_subscription(JointState, "turntable/joint_states",
                                                          self._on_joint, qos, event_callbacks=events)
                return
            self._input_node, self.pump = inode, pump
            self.sub_joint, self.sub_imu = sub_j, sub_i

        def _on_pump_error(self, exc: BaseException) -> None:
            import traceback

            self.get_logger().error("input processing failed (the node keeps going): "
                                    + "".join(traceback.format_exception(exc)).strip())

        def destroy_node(self):
            if self.pump is not None:
                self.pump.stop()
                self.pump = None
            if self._input_node is not None:
                self._input_node.destroy_node()
                self._input_node = None
            return super().destroy_node()

        def _on_input(self, batches) -> None:
            """From the input thread (under the lock): joint states first, then IMU samples."""
            joints, imus = batches
            for m in joints:
                self._add_joint(m)
            for m in imus:
                self._add_imu(m)
            self._commit()
            self._release()

        @_locked
        def _on_imu(self, msg) -> None:
            self._add_imu(msg)
            self._drain()

        @_locked
        def _on_joint(self, msg) -> None:
            self._add_joint(msg)
            self._drain()

        def _drain(self) -> None:
            """Executor-callback fallback: take the backlog of both streams (joints first, so that the
            IMU samples taken find their angles), then pair and push."""
            for _ in range(20):
                joints = take_all(self.sub_joint, TAKE_LIMIT)
                for m in joints:
                    self._add_joint(m)
                imus = take_all(self.sub_imu, TAKE_LIMIT)
                for m in imus:
                    self._add_imu(m)
                if len(joints) < TAKE_LIMIT and len(imus) < TAKE_LIMIT:
                    break
            self._commit()
            self._release()

        def _add_imu(self, msg) -> None:
            now = time.monotonic()
            h = self.health
            h.imu_messages += 1
            self._rate_count += 1
            self._last_imu_wall = now
            frame = msg.header.frame_id
            if frame != h.imu_frame:
                if h.imu_frame:
                    h.frame_changes += 1
                    self.get_logger().warning(
                        f"IMU frame_id changed from {h.imu_frame!r} to {frame!r} "
                        f"({h.frame_changes} change(s)); keeping going")
                h.imu_frame = frame
            s = self._stamp_of(msg.header)
            last = self._imu_last_ns
            if last is not None and s < last - BACKJUMP_NS:
                self._imu_loop(s, last)
            elif last is None or s > last:
                self._imu_last_ns = s
            w, f = msg.angular_velocity, msg.linear_acceleration
            self._ibuf_t.append(s)
            self._ibuf_w.append((w.x, w.y, w.z))
            self._ibuf_f.append((f.x, f.y, f.z))
            self._pending_msgs.append(msg)

        def _imu_loop(self, s: int, last: int) -> None:
            """The IMU stamps jumped back (a looping bag, a restarted driver): close the old pairing."""
            self.health.stream_restarts += 1
            self.get_logger().warning(
                f"IMU stamp jumped back by {(last - s) * 1e-9:.3f} s (bag loop?): the alignment restarts")
            self._commit()
            self._release(flush=True)
            self._reset_sync()
            self._imu_last_ns = s
            if self._joint_future:
                jt, jth = zip(*self._joint_future)
                self.sync.add_joint(np.array(jt, dtype=np.int64), np.array(jth))
                self._joint_last_ns = jt[-1]
                self._joint_future = []
                self._await_joint_loop = False
            else:
                # Joints of the old loop still to come are dropped until the joint stream loops too.
                self._await_joint_loop = self._joint_last_ns is not None and \
                    self._joint_last_ns > s + BACKJUMP_NS

        def _add_joint(self, msg) -> None:
            h = self.health
            h.joint_messages += 1
            self._last_joint_wall = time.monotonic()
            theta = joint_position(msg, self.np["turntable_joint"])
            if theta is None:
                h.joint_rejected += 1
                self._warn_once("joint_name", f"joint {self.np['turntable_joint']!r} not in JointState names "
                                f"{list(msg.name)} (set turntable_joint)")
                return
            s = self._stamp_of(msg.header)
            last = self._joint_last_ns
            jumped = last is not None and s < last - BACKJUMP_NS
            if self._await_joint_loop:
                if not jumped:
                    return  # the old loop's tail, after the IMU already looped
                self._await_joint_loop = False
                self._joint_last_ns = s
            elif self._joint_future or jumped:
                # The joint stream looped before the IMU: keep the new loop's samples for later.
                self._joint_future.append((s, theta))
                if len(self._joint_future) > JOINT_FUTURE_MAX:
                    # The IMU never looped: the turntable stream alone restarted. Start over with it.
                    self._warn_once("joint_loop", "turntable stamps jumped back without the IMU's: "
                                    "pairing restarted")
                    self._commit()
                    self._release(flush=True)
                    self._reset_sync()
                    jt, jth = zip(*self._joint_future)
                    self.sync.add_joint(np.array(jt, dtype=np.int64), np.array(jth))
                    self._joint_last_ns = jt[-1]
                    self._joint_future = []
                return
            elif last is None or s > last:
                self._joint_last_ns = s
            self._jbuf_t.append(s)
            self._jbuf_th.append(theta)

        def _commit(self) -> None:
            """Hand the buffered messages to the sync: joints first."""
            if self._jbuf_t:
                self.sync.add_joint(np.array(self._jbuf_t, dtype=np.int64), np.array(self._jbuf_th))
                self._jbuf_t, self._jbuf_th = [], []
            if self._ibuf_t:
                self.sync.add_imu(np.array(self._ibuf_t, dtype=np.int64), np.array(self._ibuf_w),
                                  np.array(self._ibuf_f))
                self._ibuf_t, self._ibuf_w, self._ibuf_f = [], [], []

        def _reset_sync(self) -> None:
            self._held_base += int(getattr(self.sync, "held", 0))
            self.sync.reset()
            self._pending_msgs.clear()

        def _release(self, flush: bool = False) -> None:
            if not self._pending_msgs:
                return
            if self.pipeline.site is None and not flush:
                if len(self._pending_msgs) < PRE_SITE_MAX_SAMPLES:
                    return  # hold until the site is known (transient-local fix arrives at matching)
                self._warn_once("no_site", "no site yet (no fix, latitude_deg/longitude_deg NaN): "
                                "samples are dropped")
                self.health.pre_site_dropped += len(self._pending_msgs)
                flush = True
            batch = self.sync.flush() if flush else self.sync.ready()
            if batch is None or len(batch) == 0:
                return
            n = len(batch)
            msgs = [self._pending_msgs.popleft() for _ in range(min(n, len(self._pending_msgs)))]
            self._publish_imu(msgs, batch)
            self.pipeline.push(batch.stamp_ns, batch.omega_p, batch.f_p, batch.theta)
            self._check_phase()

        def _publish_imu(self, msgs: list, batch) -> None:
            q_bn = self._q_bn
            ok = np.isfinite(batch.omega_p).all(axis=1) & np.isfinite(batch.f_p).all(axis=1)
            if q_bn is not None:
                if batch.theta is not None:
                    q = quat_times_rz(q_bn, batch.theta[:len(msgs)]).tolist()
                else:
                    q = [q_bn.tolist()] * len(msgs)
                cov = self._cov
            else:
                q, cov = None, UNKNOWN_COVARIANCE
            publish = self.pub_imu.publish
            okl = ok.tolist()
            for k, m in enumerate(msgs):
                if not okl[k]:
                    continue
                if q is not None:
                    o = m.orientation
                    o.x, o.y, o.z, o.w = q[k]
                m.orientation_covariance = cov
                publish(m)

        def _check_phase(self) -> None:
            phase = self.pipeline.phase
            if phase == self._last_phase:
                return
            self.get_logger().info(f"phase {self._last_phase} -> {phase}")
            self._last_phase = phase
            if phase in ("fine", "done"):
                self._publish_outputs()
            if phase == "done":
                self._log_final()

        @_locked
        def _on_reference(self, msg) -> None:
            qm = msg.quaternion
            q = unit_quaternion((qm.x, qm.y, qm.z, qm.w))
            if q is None:
                self.health.reference_rejected += 1
                self.get_logger().warning(
                    f"reference/attitude is not a unit quaternion: {[qm.x, qm.y, qm.z, qm.w]}; ignored")
                return
            self._q_ref_topic = q
            if self.np["reference_from_topic"]:
                self.pipeline.set_reference(q)
                self.health.reference_state = "topic"

        @_locked
        def _on_fix(self, msg) -> None:
            ok = math.isfinite(msg.latitude) and math.isfinite(msg.longitude) \
                and int(msg.status.status) >= 0 and -90.0 <= msg.latitude <= 90.0
            if not ok:
                self._warn_once("bad_fix", f"fix without a valid position (status {msg.status.status}, "
                                f"{msg.latitude}, {msg.longitude}); ignored")
                return
            alt = float(msg.altitude) if math.isfinite(msg.altitude) else 0.0
            site = (float(msg.latitude), float(msg.longitude), alt)
            first = self._fix_site is None
            self._fix_site = site
            if self.cfg.has_site or not self.np["site_from_fix"]:
                return
            self._apply_site()
            if first:
                self.get_logger().info(f"site from fix: {site[0]:.6f}, {site[1]:.6f}, {site[2]:.1f} m")
                self._release()

        # ---------------------------------------------------------------- restart and parameters
        @_locked
        def _on_restart(self, request, response):
            self._restart("restart service")
            response.success = True
            response.message = f"alignment restarted (restart {self.pipeline.stats.restarts})"
            return response

        def _restart(self, reason: str, cfg: AlignmentConfig | None = None) -> None:
            # The turntable pairing goes on: samples waiting for their angle go to the new alignment.
            restarts = self.pipeline.stats.restarts + 1
            self._held_base = -int(getattr(self.sync, "held", 0))
            if cfg is not None:
                self._new_pipeline(cfg, restarts)
            else:
                self.pipeline.restart()
            h = self.health
            h.frame_changes = h.joint_rejected = h.reference_rejected = h.pre_site_dropped = 0
            h.imu_messages = h.joint_messages = h.turntable_held = h.turntable_lost = h.imu_lost = 0
            # A requested restart is not bad input: only the pipeline's own restarts raise ERROR.
            self._prev_counts = {"restarts": self.pipeline.stats.restarts}
            self._bad_since.clear()
            self._finished_idle = False
            self._q_bn = None
            self._cov = UNKNOWN_COVARIANCE.copy()
            self._last_phase = self.pipeline.phase
            self._result = None
            self.get_logger().info(f"alignment restarted ({reason})")

        def _on_set_parameters(self, params) -> SetParametersResult:
            align, node = split_changes(params)
            _, why = validate_changes(self.cfg, align, node)
            if why:
                self.get_logger().warning(f"parameter refused: {why}")
                return SetParametersResult(successful=False, reason=why)
            return SetParametersResult(successful=True)

        @_locked
        def _after_set_parameters(self, params) -> None:
            align, node = split_changes(params)
            for name, value in node.items():
                self.np[name] = value
                if name == "publish_rate_hz":
                    self.timer_out.cancel()
                    self.destroy_timer(self.timer_out)
                    self.timer_out = self.create_timer(1.0 / float(value), self._on_publish_timer,
                                                       clock=self._steady)
                elif name == "turntable_timeout_s":
                    self.sync.timeout_ns = int(float(value) * 1e9)
                elif name == "reference_q_xyzw":
                    self._q_ref_param = reference_from_param(value)
                    self._apply_reference()
                elif name in ("reference_from_topic",):
                    self._apply_reference()
                elif name == "site_from_fix":
                    self._apply_site()
            align = {k: v for k, v in align.items() if getattr(self.cfg, k) != v or
                     (isinstance(v, float) and math.isnan(v) != math.isnan(getattr(self.cfg, k)))}
            if align:
                cfg = self.cfg.replace(**align)
                self._restart("parameters changed: " + ", ".join(f"{k}={v}" for k, v in align.items()), cfg)

        # ---------------------------------------------------------------- output
        @_locked
        def _on_publish_timer(self) -> None:
            self._watchdog()
            self._publish_outputs()

        def _publish_outputs(self) -> None:
            QuaternionStamped, Vector3Stamped, _ = self._msg_types
            res = self.pipeline.result()
            self._result = res
            if res.q_bn_xyzw is None:
                return
            self._q_bn = np.asarray(res.q_bn_xyzw, dtype=float)
            # During coarse the attitude is provisional: orientation given, covariance "unknown" (-1).
            fine = res.phase in ("fine", "done")
            self._cov = covariance_diag(res.attitude_sigma_rad) if fine else UNKNOWN_COVARIANCE.copy()
            stamp = res.stamp_ns or 0
            att = QuaternionStamped()
            att.header.frame_id = ENU_FRAME
            set_stamp(att.header.stamp, stamp)
            q = att.quaternion
            q.x, q.y, q.z, q.w = (float(v) for v in res.q_bn_xyzw)
            self.pub_att.publish(att)

            def vec(pub, values, frame):
                m = Vector3Stamped()
                m.header.frame_id = frame
                set_stamp(m.header.stamp, stamp)
                fill_vector3(m.vector, values)
                pub.publish(m)

            if res.misalignment_rad is not None:
                vec(self.pub_mis, res.misalignment_rad, ENU_FRAME)
            prim = res.primary_dov
            if prim is not None:
                vec(self.pub_dov, (prim.eta_rad, prim.xi_rad, 0.0), ENU_FRAME)
            if fine:  # sensor errors are Kalman states: none before the fine alignment
                imu_frame = self.health.imu_frame or "imu_link"
                vec(self.pub_gb, res.gyro_bias_rps, imu_frame)
                vec(self.pub_ab, res.accel_bias_mps2, imu_frame)

        def _log_final(self) -> None:
            res = self.pipeline.result()
            parts = [f"heading {res.heading_deg:.5f} deg, pitch {res.pitch_deg:.5f} deg, "
                     f"roll {res.roll_deg:.5f} deg"]
            for name, est in sorted(res.dov.items()):
                parts.append(f"DOV[{name}] eta {est.eta_rad / ARCSEC:.3f}\" +- "
                             f"{est.eta_sigma_rad / ARCSEC:.3f}, xi {est.xi_rad / ARCSEC:.3f}\" +- "
                             f"{est.xi_sigma_rad / ARCSEC:.3f}")
            s = res.stats
            parts.append(f"samples used {s.used}, rejected {s.rejected}, gaps {s.gaps}")
            self.get_logger().info("done: " + "; ".join(parts))

        def _watchdog(self) -> None:
            now = time.monotonic()
            h = self.health
            idle = None if self._last_imu_wall is None else now - self._last_imu_wall
            h.imu_idle_s = idle
            tmo = float(self.np["finish_timeout_s"])
            if idle is not None and tmo > 0.0 and idle >= tmo and not self._finished_idle \
                    and self.pipeline.phase in ("coarse", "fine"):
                self._finished_idle = True
                self._commit()
                self._release(flush=True)
                self.get_logger().info(f"no IMU data for {idle:.1f} s: end of data, finishing the alignment")
                self.pipeline.finish()
                self._check_phase()
            if idle is not None and idle < tmo:
                self._finished_idle = False

        @_locked
        def _on_diag_timer(self) -> None:
            _, _, DiagnosticArray = self._msg_types
            now = time.monotonic()
            h = self.health
            dt = now - self._rate_t0
            h.input_rate_hz = self._rate_count / dt if dt > 0 else 0.0
            self._rate_count, self._rate_t0 = 0, now
            nominal = self.pipeline.nominal_dt
            h.sample_rate_hz = 1.0 / nominal if nominal else math.nan
            h.turntable_held = self._held_base + int(getattr(self.sync, "held", 0))
            stats = self.pipeline.stats
            idle = None if self._last_imu_wall is None else now - self._last_imu_wall

            # turntable stream state
            expect = getattr(self.sync, "expect", None)
            joint_idle = None if self._last_joint_wall is None else now - self._last_joint_wall
            tmo = float(self.np["turntable_timeout_s"])
            if expect is False:
                h.turntable_state = "static (no turntable stream)"
            elif self._last_joint_wall is None:
                h.turntable_state = "waiting"
            elif idle is not None and idle < IMU_LOST_S and joint_idle is not None \
                    and joint_idle > max(tmo, 1.0):
                if not h.turntable_state.startswith("stale"):
                    h.turntable_lost += 1
                    self.get_logger().warning(f"no turntable/joint_states for {joint_idle:.1f} s "
                                              "while IMU data flows")
                h.turntable_state = f"stale ({joint_idle:.1f} s without joint states)"
            else:
                h.turntable_state = "ok"
            # IMU stream state
            lost = idle is not None and idle > IMU_LOST_S and self.pipeline.phase in ("coarse", "fine")
            if lost:
                if not self._imu_lost_now:
                    h.imu_lost += 1
                    self.get_logger().info(f"no imu/data_raw for {idle:.1f} s")
                self._bad_since["imu_lost"] = now
            self._imu_lost_now = lost

            counts = {"rejected": stats.rejected, "restarts": stats.restarts, "frame": h.frame_changes,
                      "held": h.turntable_held, "joint": h.joint_rejected, "reference": h.reference_rejected,
                      "gaps": stats.gaps, "dropped": h.pre_site_dropped}
            for k, v in counts.items():
                if v > self._prev_counts.get(k, 0):
                    self._bad_since[k] = now
            self._prev_counts = counts
            active = {k for k, t in self._bad_since.items() if now - t < BAD_INPUT_WINDOW_S}
            errors, warns = [], []
            if "rejected" in active:
                reasons = ", ".join(f"{r} {n}" for r, n in sorted(stats.rejected_by_reason.items()))
                errors.append(f"{stats.rejected} samples rejected ({reasons})")
            if "restarts" in active:
                errors.append(f"alignment restarted ({stats.restarts})")
            if "frame" in active:
                errors.append(f"IMU frame_id changed ({h.frame_changes})")
            if "held" in active:
                errors.append(f"{h.turntable_held} samples without turntable angle (held)")
            if "joint" in active:
                errors.append(f"{h.joint_rejected} joint states without joint "
                              f"{self.np['turntable_joint']!r}")
            if "reference" in active:
                errors.append(f"{h.reference_rejected} bad reference messages")
            if "dropped" in active:
                errors.append(f"{h.pre_site_dropped} samples dropped without a site")
            if h.turntable_state.startswith("stale"):
                errors.append("turntable stream stale")
            if "gaps" in active:
                warns.append(f"{stats.gaps} gaps")
            if "imu_lost" in active and self.pipeline.phase in ("coarse", "fine"):
                warns.append(f"no IMU data for {idle:.1f} s" if idle is not None else "no IMU data")
            if self._last_imu_wall is None:
                warns.append("waiting for imu/data_raw")
            if self.pipeline.site is None:
                warns.append("no site")
            if not self.pipeline.has_reference:
                warns.append("no reference attitude: misalignment and DOV not computed")
            h.issues_error, h.issues_warn = errors, warns

            res = self._result if self._result is not None else self.pipeline.result()
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [build_status(res, stats, h)]
            self.pub_diag.publish(arr)

    return AlignmentNode


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run dov_align_ros alignment_node``; returns the exit status."""
    return run_node(NODE_NAME, lambda: _make_node_class()(), args)



if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv))
