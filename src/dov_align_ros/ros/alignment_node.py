"""``alignment_node``: the live alignment, a thin adapter over
:class:`~dov_align_ros.core.stream.AlignmentStream`.

The node hands the serialized messages to the same stream that ``dov-align replay`` drives; decoding,
stamps, pairing, checks, counts and validity happen there, on stamps only, so the node and a replay of
the same messages give the same numbers, counts and reasons whatever the arrival order (as long as
neither sensor stream lags the other by more than ``turntable_timeout_s`` of stamps or
:data:`HOLD_WALL_S` of wall time; test/test_node_parity.py).

* Inputs: ``imu/data_raw`` and ``turntable/joint_states`` (read by their own thread, :mod:`.input_pump`,
  QoS matched to the publishers), ``reference/attitude`` and ``fix`` (transient-local).
* Outputs: ``imu/data`` (each released sample with the orientation of p in ENU and its covariance,
  ``orientation_covariance[0] = -1`` until the fine alignment), at ``publish_rate_hz``
  ``alignment/attitude``, ``alignment/misalignment``, ``alignment/dov``, ``alignment/gyro_bias``,
  ``alignment/accel_bias`` (reliable, transient-local: a late subscriber gets the last value), and
  ``/diagnostics`` at 1 Hz (:mod:`.diagnostics`). While a number is invalid it is published as NaN.
* End of data: when the IMU publishers have left (graph), the stream is finished as replay finishes at
  the end of a bag; ``finish_timeout_s`` (wall clock, 0 = off) is an optional fallback.
* Service ``alignment/restart`` (std_srvs/Trigger); a parameter change restarts with the new values.
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, NavSatFix
from std_srvs.srv import Trigger

from ..core.config import AlignmentConfig
from ..core.gravity_disturbance import site_gravity
from ..core.stream import AlignmentStream
from .conversions import UNKNOWN_COVARIANCE, covariance_diag, quat_times_rz, unit_quaternion
from .diagnostics import NodeFacts, build_status
from .input_pump import IMU_TOPIC, JOINT_TOPIC, requested_mode
from .inputs import InputStreams
from .outputs import OUTPUT_TOPICS, OUTPUT_TYPES, final_summary, output_messages, restart_messages
from .params import (
    changed_values,
    declare_parameters,
    reference_from_param,
    split_changes,
    validate_changes,
)
from .remap_check import unfollowed_remap_text, unfollowed_remaps
from .runtime import StartupError, latched_qos, reliable_qos, run_node
from .survey_log import log_final_result

NODE_NAME = "alignment_node"
ENU_FRAME = "enu"
PUBLISHERS_GONE_CHECKS = 2  # diagnostics periods without IMU publishers before end of data
STALL_S = 1.0  # wall seconds without IMU data, while aligning, that /diagnostics reports as a stall
PROCESS_PERIOD_S = 0.05
"""Input batches closer together than this (wall clock) are only queued: the alignment runs on what
arrived at most this often (and at every output tick), so its per-call cost is spread over many samples
and a node fed thousands of messages a second keeps up (the result does not depend on how the samples are
split: core.stream)."""
PRE_SITE_MAX_SAMPLES = 200_000  # samples held while no site is known (then processed: skipped, counted)
HOLD_WALL_S = 12.0
"""Wall time a sample no turntable sample covers waits, beside turntable_timeout_s of stamp time, before
it is decided without one (core.ingest.Ingest.release): from the middleware's reception of the sample to
the last time the turntable queue was found empty, so two streams may arrive that far apart, at any play
rate, however far behind its input the node is."""


class AlignmentNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        cfg, self.np = declare_parameters(self)
        self._check_remaps()
        self._lock = threading.RLock()
        self.facts = NodeFacts(name=self.get_fully_qualified_name())
        self._q_ref_param = reference_from_param(self.np["reference_q_xyzw"])
        self._q_ref_topic = None
        self._fix_site = None
        self._new_stream(cfg)
        self._gone_checks = 0
        self._last_imu_wall: float | None = None
        self._processed_wall = -math.inf  # when the input thread last ran the alignment (monotonic)
        self._finished = False
        self._warned: set[str] = set()

        latched = latched_qos()
        pub = self.create_publisher
        self.pub_imu = pub(Imu, "imu/data", reliable_qos(1000))
        self.pub_out = {t: pub(OUTPUT_TYPES[t], t, latched) for t in OUTPUT_TOPICS}
        self.pub_dov = self.pub_out["alignment/dov"]
        self.pub_diag = pub(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(QuaternionStamped, "reference/attitude", self._on_reference, latched)
        self.create_subscription(NavSatFix, "fix", self._on_fix, latched)
        self.create_service(Trigger, "alignment/restart", self._on_restart)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        self.timer_out = self.create_timer(1.0 / float(self.np["publish_rate_hz"]), self._on_publish,
                                           clock=steady)
        self.create_timer(1.0, self._on_diag, clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.inputs = InputStreams(self, int(self.np["imu_qos_depth"]), self._on_input, self._lock,
                                   self._on_input_error)
        self.inputs.start()
        mode = self.inputs.mode
        self.get_logger().info("input: serialized messages, "
                               + ("executor callbacks" if mode == "callbacks" else f"{mode} thread"))
        self.get_logger().info(
            f"alignment_node ready ({self.inputs.mode} input); timeline coarse {cfg.coarse_s:g} s, fine "
            f"{cfg.fine_s:g} s (reuse {cfg.reuse_s:g} s); stamps from {self.np['stamp_source']}")

    def _check_remaps(self) -> None:
        """Refuse a remapping of an input topic that the input companion node would not follow."""
        if requested_mode() == "callbacks":  # the node's own subscriptions: every remapping applies
            return
        found = unfollowed_remaps(self, (IMU_TOPIC, JOINT_TOPIC), f"{self.get_name()}_input")
        if found:
            raise StartupError(unfollowed_remap_text(found, self.get_name()))

    # ------------------------------------------------------------------ state
    def _new_stream(self, cfg: AlignmentConfig, counts=None) -> None:
        self.cfg = cfg
        self.stream = AlignmentStream(cfg, str(self.np["turntable_joint"]), HOLD_WALL_S, counts)
        self._apply_site()
        self._apply_reference()
        self._q_bn = None
        self._cov = UNKNOWN_COVARIANCE.copy()
        self._result = self.stream.result()
        self._run_restarts = self.stream.pipeline.stats.restarts  # a change: the stream restarted itself

    def _apply_site(self) -> None:
        c = self.cfg
        if c.has_site:
            self.stream.set_site(c.latitude_deg, c.longitude_deg, c.height_m)
            self.facts.site = f"{c.latitude_deg:.6f}, {c.longitude_deg:.6f}, {c.height_m:.1f} m (parameters)"
        elif self._fix_site is not None and self.np["site_from_fix"]:
            self.stream.set_site(*self._fix_site)
            self.facts.site = "{:.6f}, {:.6f}, {:.1f} m (fix)".format(*self._fix_site)
        else:
            self.facts.site = "none (waiting for fix)"

    def _apply_reference(self) -> None:
        q, src = None, "none"
        if self.np["reference_from_topic"] and self._q_ref_topic is not None:
            q, src = self._q_ref_topic, "topic"
        elif self._q_ref_param is not None:
            q, src = self._q_ref_param, "parameter"
        self.facts.reference = src
        if q is not None:
            self.stream.set_reference(q)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # ------------------------------------------------------------------ input (input thread, under the lock)
    def _on_input(self, imu_raws, joint_raws, imu_received_ns) -> None:
        """Serialized messages into the stream's decode path, the one replay uses: stamps (a zero one
        included), malformed messages and pairing are decided there; the IMU bytes travel with their
        sample for imu/data. Each IMU sample's wall time (for HOLD_WALL_S) is when the middleware
        received it, so a node that is behind its input does not eat into that margin."""
        now = self.get_clock().now().nanoseconds
        receive = self.np["stamp_source"] == "receive"
        st = self.stream
        for raw in joint_raws:
            st.add_joint_cdr(raw, now, receive)
        mono, real = time.monotonic(), time.time_ns()
        if len(imu_received_ns) != len(imu_raws):
            imu_received_ns = [0] * len(imu_raws)
        for raw, rx in zip(imu_raws, imu_received_ns):
            wall = mono - max(0.0, (real - rx) * 1e-9) if rx else mono
            st.add_imu_cdr(raw, now, wall, raw, receive)
        if imu_raws:
            self._last_imu_wall = time.monotonic()
            self.facts.imu_frame = st.ingest.frame or ""
        if st.ingest.last_malformed:
            self._warn_once("malformed", f"malformed message dropped ({st.ingest.last_malformed}); counted "
                            "on /diagnostics (rejected malformed, turntable rejected malformed)")
        if st.site is None and st.ingest.waiting < PRE_SITE_MAX_SAMPLES:
            return  # hold the samples until the site is known (fix, transient-local)
        if mono - self._processed_wall < PROCESS_PERIOD_S:
            return  # queued: run with the next batch or the next output tick
        self._processed_wall = mono
        self._process(flush=False)  # (without a site, beyond the limit: skipped and counted)

    def _process(self, flush: bool) -> None:
        # The wall-clock margin counts to when the turntable queue was last drained, not to now: a node
        # behind its input must not decide a sample uncovered while the covering message waits in DDS.
        released = self.stream.process(flush, self.inputs.turntable_drained())
        if not released:
            return
        if self.stream.pipeline.stats.restarts != self._run_restarts:  # a new epoch (loop, new publisher)
            self._new_run(f"stream restarted: {self.stream.last_restart_reason or 'new epoch'}")
        q_bn, cov = self._q_bn, self._cov
        for rel in released:
            q = None if q_bn is None else quat_times_rz(q_bn, rel.theta).tolist()
            uncovered = rel.uncovered.tolist()
            for k, raw in enumerate(rel.payload):
                if raw is None:
                    continue
                if uncovered[k]:  # no turntable angle: the input orientation, covariance unknown
                    self.inputs.publish_imu(self.pub_imu, raw, None, UNKNOWN_COVARIANCE)
                else:
                    self.inputs.publish_imu(self.pub_imu, raw, q[k] if q is not None else None, cov)
        if self.stream.counts.frame_changes:
            self._warn_once("frame", "IMU frame_id changes between messages: two sensors on one topic? "
                            "(the result is marked invalid; counted on /diagnostics)")
        if self.stream.phase == "done" and not self._finished:
            self._finish_log()

    def _on_input_error(self, exc: BaseException) -> None:
        self.get_logger().error(f"input processing failed (the node keeps going): {exc!r}")

    def _on_reference(self, msg) -> None:
        qm = msg.quaternion
        q = unit_quaternion((qm.x, qm.y, qm.z, qm.w))
        with self._lock:
            if q is None:
                self.facts.reference_rejected += 1
                self._warn_once("ref", "reference/attitude is not a unit quaternion: "
                                f"{[qm.x, qm.y, qm.z, qm.w]}")
                return
            self._q_ref_topic = q
            self._apply_reference()

    def _on_fix(self, msg) -> None:
        if not (math.isfinite(msg.latitude) and math.isfinite(msg.longitude) and int(msg.status.status) >= 0
                and -90.0 <= msg.latitude <= 90.0):
            self._warn_once("fix", f"fix without a valid position ({msg.latitude}, {msg.longitude}); ignored")
            return
        with self._lock:
            self._fix_site = (float(msg.latitude), float(msg.longitude),
                              float(msg.altitude) if math.isfinite(msg.altitude) else 0.0)
            if not self.cfg.has_site and self.np["site_from_fix"] and self.stream.site is None:
                self._apply_site()
                self._process(flush=False)

    # ------------------------------------------------------------------ control
    def _on_restart(self, request, response):
        with self._lock:
            self._restart("restart service")
            response.success = True
            response.message = f"alignment restarted (restart {self.stream.counts.restarts})"
        return response

    def _restart(self, reason: str, cfg: AlignmentConfig | None = None) -> None:
        if cfg is not None:
            old = self.stream
            self._new_stream(cfg, old.counts)  # the run's counts go on
            if (cfg.turntable_timeout_s, cfg.max_gap_s) == (old.cfg.turntable_timeout_s, old.cfg.max_gap_s):
                self.stream.ingest = old.ingest  # waiting samples and pairing go on
        self.stream.restart(reason)
        self._new_run(reason)

    def _new_run(self, reason: str) -> None:
        """Every alignment starts the same way, however it was restarted (service, parameters, a new
        epoch of the input): NaN on every output, the end-of-data state reset."""
        self._run_restarts = self.stream.pipeline.stats.restarts
        self._q_bn, self._cov, self._finished, self._gone_checks = None, UNKNOWN_COVARIANCE.copy(), False, 0
        self._result = self.stream.result()
        stamp = self.get_clock().now().nanoseconds
        for topic, msg in restart_messages(ENU_FRAME, self.facts.imu_frame or "imu_link", stamp).items():
            self.pub_out[topic].publish(msg)
        self.get_logger().info(f"alignment restarted ({reason}): NaN published on every output")

    def _on_set_parameters(self, params) -> SetParametersResult:
        align, node = split_changes(params)
        _, why = validate_changes(self.cfg, align, node)
        if why:
            self.get_logger().warning(f"parameter refused: {why}")
        return SetParametersResult(successful=not why, reason=why or "")

    def _after_set_parameters(self, params) -> None:
        align, node = split_changes(params)
        with self._lock:
            self.np.update(node)
            if "publish_rate_hz" in node:
                self.destroy_timer(self.timer_out)
                self.timer_out = self.create_timer(1.0 / float(node["publish_rate_hz"]), self._on_publish,
                                                   clock=self._steady)
            if "reference_q_xyzw" in node:
                self._q_ref_param = reference_from_param(node["reference_q_xyzw"])
            if node.keys() & {"reference_q_xyzw", "reference_from_topic"}:
                self._apply_reference()
            changed = changed_values(self.cfg, align)
            if changed:
                self._restart("parameters changed: " + ", ".join(f"{k}={v}" for k, v in changed.items()),
                              self.cfg.replace(**changed))

    # ------------------------------------------------------------------ output
    def _on_publish(self) -> None:
        with self._lock:
            if self.stream.site is not None:
                # samples queued by PROCESS_PERIOD_S or held back by HOLD_WALL_S are due now (after done
                # too: they still go out on imu/data)
                self._process(flush=False)
            res = self._result = self.stream.result()
            if res.q_bn_xyzw is not None:
                self._q_bn = np.asarray(res.q_bn_xyzw, dtype=float)
                fine = res.phase in ("fine", "done")
                self._cov = covariance_diag(res.attitude_sigma_rad) if fine and res.attitude_valid \
                    else UNKNOWN_COVARIANCE.copy()
            frame = self.facts.imu_frame or "imu_link"
            site = self.stream.site
            g = None if site is None else site_gravity(self.cfg.gravity_model, site[0], site[2])
            for topic, msg in output_messages(res, g, ENU_FRAME, frame).items():
                self.pub_out[topic].publish(msg)

    def _on_diag(self) -> None:
        with self._lock:
            self._end_of_data()
            facts = self.facts
            idle = 0.0 if self._last_imu_wall is None else time.monotonic() - self._last_imu_wall
            stalled = idle >= STALL_S and self.stream.phase in ("coarse", "fine")
            facts.imu_stalls += stalled and not facts.imu_idle_s
            facts.imu_idle_s = idle if stalled else 0.0
            facts.imu_publishers = self.inputs.imu_publishers()
            facts.dov_publishers = self.count_publishers(self.pub_dov.topic_name)
            if facts.dov_publishers > 1:
                self._warn_once("twin", f"{facts.dov_publishers} publishers on {self.pub_dov.topic_name}: "
                                "another alignment_node in this namespace?")
            facts.input_mode = self.inputs.mode
            res = self._result if self._result is not None else self.stream.result()
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [build_status(res, facts)]
            self.pub_diag.publish(arr)

    def _end_of_data(self) -> None:
        """The IMU publishers left (or ``finish_timeout_s`` of wall time without data): finish as replay
        does at the end of a bag."""
        if self._finished or self.stream.phase not in ("coarse", "fine") or self._last_imu_wall is None:
            return
        gone = self.inputs.imu_publishers() == 0 and self.inputs.idle()
        self._gone_checks = self._gone_checks + 1 if gone else 0
        tmo = float(self.np["finish_timeout_s"])
        stalled = tmo > 0.0 and time.monotonic() - self._last_imu_wall >= tmo
        if self._gone_checks >= PUBLISHERS_GONE_CHECKS or stalled:
            self.get_logger().info("end of data (IMU publishers gone): finishing the alignment"
                                   if not stalled else f"no IMU data for {tmo:g} s: finishing the alignment")
            self._process(flush=True)  # the last samples, with their imu/data
            self.stream.finish()
            self._finish_log()

    def _finish_log(self) -> None:
        self._finished = True
        res = self._result = self.stream.result()
        self._on_publish()
        self.get_logger().info("done: " + final_summary(res))
        if self.np["survey_log"]:  # the final result as a run of a survey (the table of dov-align survey)
            fix = self.facts.site.endswith("(fix)")
            src = f"fix ({self.resolve_topic_name('fix')})" if fix else "parameters"
            log_final_result(self.np["survey_log"], res, self.get_fully_qualified_name(), self.stream.site,
                             src, self.cfg, str(self.np["turntable_joint"]), self.get_logger())

    def destroy_node(self):
        self.inputs.stop()
        return super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run dov_align_ros alignment_node``; returns the exit status."""
    return run_node(NODE_NAME, AlignmentNode, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv))
