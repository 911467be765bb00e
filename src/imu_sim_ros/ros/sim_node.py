"""``imu_sim_node``: the simulator on live ROS 2 topics, at real time or faster.

Publishes (relative names; stamps = simulated sample time, ``Simulator.start_ns`` + k / rate):

* ``imu/data_raw`` (sensor_msgs/Imu): ``angular_velocity`` = omega_ip^p (rad/s, Earth rate included),
  ``linear_acceleration`` = specific force (m/s^2), ``orientation_covariance[0] = -1``, frame ``imu_link``;
* ``turntable/joint_states`` (sensor_msgs/JointState): ``name = ["turntable"]``, ``position = [theta]``
  (encoder reading), ``velocity = [theta_dot]``; one message per IMU sample, same stamp;
* ``reference/attitude`` (geometry_msgs/QuaternionStamped, b -> n ENU) and ``fix`` (sensor_msgs/NavSatFix),
  transient-local, once at start;
* ``/clock`` (rosgraph_msgs/Clock, simulated time) when ``speed_factor != 1`` or ``publish_clock``.

All publishers are RELIABLE (REP-2003: the subscriber picks sensor-data QoS if it wants best effort).
``imu/data_raw`` and ``turntable/joint_states`` keep :data:`HISTORY_S` seconds of messages at the start-up
``rate_hz * speed_factor`` (at least 1000, at most :data:`MAX_HISTORY`), and at exit (``exit_when_done``)
wait up to :data:`ACK_WAIT_S` for every subscriber to acknowledge them: a reliable keep-last writer drops
what a subscriber has not acknowledged once its history is full or the writer is gone, and an accelerated
feed fills 1000 in 0.5 s (measured: a node loaded for that long lost samples and its result differed from
the replay's; under two busy loops an alignment node fed at x20 fell 12 s behind).
Samples are published in timer-driven batches (``batch_period_s``, wall clock): at each tick every sample
whose simulated time is due is sent, so 1 kHz at ``speed_factor`` 10 is 100 messages per 10 ms tick and no
stamp is skipped when a tick comes late.

Parameters (``ros2 param describe`` gives each range): ``config_file``, ``speed_factor``, ``rate_hz``,
``duration_s``, ``seed``, ``exit_when_done``, ``wait_for_subscribers``, ``publish_clock``,
``batch_period_s``, ``frame_id``, ``wall_clock_stamps``. Only ``speed_factor`` may change at run time
(the timeline is re-anchored); the others are read-only. A bad value at start-up prints one line and
exits with status 2.

The node is the ROS adapter of the ROS-free simulator (``imu_sim_ros.simulator``); like the rest of
``imu_sim_ros`` it imports nothing of the alignment (``dov_align_ros``). It ships in the ament package
``dov_align_ros``: ``ros2 run dov_align_ros imu_sim_node``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

from ..units import NS_PER_S
from .runtime import (
    StartupError,
    latched_qos,
    param_error_text,
    reliable_qos,
    run_node,
    widen_int_overrides,
)

NODE_NAME = "imu_sim_node"
ROS_PACKAGE = "dov_align_ros"  # the ament package that installs this node, its config/ and its executable
DEFAULT_CONFIG = "sim_table1.yaml"
HISTORY_S = 30.0  # wall seconds of messages the sensor publishers keep for subscribers that fall behind
MAX_HISTORY = 200_000  # messages per publisher at most (at 1 kHz x 10: 20 s)
ACK_WAIT_S = HISTORY_S + 10.0  # longest wait at exit for the subscribers to acknowledge the last samples
INT32_MAX = 2**31 - 1


def default_config_file() -> str:
    """The installed ``share/dov_align_ros/config/sim_table1.yaml`` (ament index), else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory(ROS_PACKAGE)) / "config" / DEFAULT_CONFIG
        if path.is_file():
            return str(path)
    except Exception:  # not installed / no ament index: fall back to the source tree
        pass
    return str(Path(__file__).resolve().parents[3] / "config" / DEFAULT_CONFIG)


# (name, default, description, (low, high) or None, read_only); rate_hz / duration_s 0 = from the config,
# seed -1 = from the config.
PARAMS: list[tuple[str, Any, str, tuple[float, float] | None, bool]] = [
    ("config_file", "", "simulator YAML (schema of config/sim_table1.yaml); default: the installed "
     "share/dov_align_ros/config/sim_table1.yaml (ament index)", None, True),
    ("speed_factor", 1.0, "simulated seconds per wall-clock second (1: real time; otherwise /clock is "
     "published)", (0.1, 100.0), False),
    ("rate_hz", 0.0, "IMU rate override, Hz (0: the config's time.rate_hz; else 1..2000)",
     (0.0, 2000.0), True),
    ("duration_s", 0.0, "run length override, s (0: the config's time.duration_s)", (0.0, 1.0e6), True),
    ("seed", -1, "noise seed override (-1: the config's seed)", (-1, INT32_MAX), True),
    ("exit_when_done", False, "exit (status 0) once every sample is published", None, True),
    ("wait_for_subscribers", 0, "start the timeline only when this many subscriptions listen on "
     "imu/data_raw (0: start at once)", (0, 100), True),
    ("publish_clock", False, "publish /clock even at speed_factor 1", None, True),
    ("batch_period_s", 0.01, "wall-clock period of the publishing timer, s", (0.001, 0.1), True),
    ("frame_id", "imu_link", "header.frame_id of imu/data_raw", None, True),
    ("wall_clock_stamps", False, "shift every stamp so that sample 0 is the wall-clock time at start "
     "(default: the config's time.start_time_s)", None, True),
]


def _descriptor(name: str, default: Any, description: str, rng, read_only: bool):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    d = ParameterDescriptor(description=description, read_only=read_only)
    if rng is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(rng[0]), to_value=int(rng[1]), step=1)]
        elif isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(rng[0]), to_value=float(rng[1]),
                                                         step=0.0)]
    return d


def check_sim_param(name: str, value: Any) -> str | None:
    """Why ``value`` is not acceptable for ``name`` (None: fine); ranges beyond the descriptors'."""
    for pname, default, _, rng, _ in PARAMS:
        if pname != name:
            continue
        if isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                return f"{name} must be a finite number, got {value!r}"
        if rng is not None and not isinstance(default, bool) and not (rng[0] <= value <= rng[1]):
            return f"{name} must be in [{rng[0]:g}, {rng[1]:g}], got {value!r}"
        if name == "rate_hz" and 0.0 < value < 1.0:
            return f"rate_hz must be 0 (from the config) or in [1, 2000], got {value!r}"
        if name == "frame_id" and not str(value):
            return "frame_id must not be empty"
        return None
    return None


def _make_node_class():
    from geometry_msgs.msg import QuaternionStamped
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock as ClockMsg
    from sensor_msgs.msg import Imu, JointState, NavSatFix, NavSatStatus

    from ..config import ConfigError, load_sim_config
    from ..simulator import Simulator

    class ImuSimNode(Node):
        """Publishes one simulated run (see the module docstring)."""

        def __init__(self, **kwargs):
            super().__init__(NODE_NAME, **kwargs)
            widen_int_overrides(self, [p[0] for p in PARAMS if isinstance(p[1], float)])
            try:
                for name, default, desc, rng, ro in PARAMS:
                    if name == "config_file":
                        default = default_config_file()
                    self.declare_parameter(name, default, _descriptor(name, default, desc, rng, ro))
            except Exception as exc:  # out of range / wrong type on the command line or params file
                raise StartupError(param_error_text(exc)) from exc
            values = {p[0]: self.get_parameter(p[0]).value for p in PARAMS}
            for name, value in values.items():
                why = check_sim_param(name, value)
                if why:
                    raise StartupError(why)
            self.add_on_set_parameters_callback(self._on_set)
            self.add_post_set_parameters_callback(self._after_set)

            path = values["config_file"] or default_config_file()
            overrides: dict[str, Any] = {}
            if values["rate_hz"] > 0.0:
                overrides["time.rate_hz"] = float(values["rate_hz"])
            if values["duration_s"] > 0.0:
                overrides["time.duration_s"] = float(values["duration_s"])
            try:
                cfg = load_sim_config(path, overrides)
                seed = None if values["seed"] < 0 else int(values["seed"])
                self.sim = Simulator(cfg, seed=seed)
            except ConfigError as exc:
                raise StartupError(f"config {path}: {exc}") from exc
            except (OSError, ValueError) as exc:
                raise StartupError(f"config {path}: {exc}") from exc
            self.config_path = path
            self.speed = float(values["speed_factor"])
            self.exit_when_done = bool(values["exit_when_done"])
            self.wait_for = int(values["wait_for_subscribers"])
            self.clock_on = bool(values["publish_clock"]) or self.speed != 1.0
            self.frame_id = str(values["frame_id"])
            self.stamp_offset_ns = 0
            if values["wall_clock_stamps"]:
                self.stamp_offset_ns = time.time_ns() - self.sim.start_ns

            depth = int(HISTORY_S * self.sim.rate_hz * max(1.0, self.speed))
            reliable = reliable_qos(min(MAX_HISTORY, max(1000, depth)))
            latched = latched_qos()
            self.pub_imu = self.create_publisher(Imu, "imu/data_raw", reliable)
            self.pub_joint = self.create_publisher(JointState, "turntable/joint_states", reliable)
            self.pub_ref = self.create_publisher(QuaternionStamped, "reference/attitude", latched)
            self.pub_fix = self.create_publisher(NavSatFix, "fix", latched)
            self.pub_clock = self.create_publisher(
                ClockMsg, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)) \
                if self.clock_on else None
            self._ClockMsg = ClockMsg

            # Reused messages: publish() serialises at once, so mutating them afterwards is safe.
            self._imu = Imu()
            self._imu.header.frame_id = self.frame_id
            self._imu.orientation_covariance[0] = -1.0
            self._joint = JointState()
            self._joint.name = ["turntable"]
            self._joint.position = [0.0]
            self._joint.velocity = [0.0]
            self._clock_msg = ClockMsg()

            tr = self.sim.truth
            stamp0 = self.sim.start_ns + self.stamp_offset_ns
            ref = QuaternionStamped()
            ref.header.frame_id = "enu"
            _set_stamp(ref.header.stamp, stamp0)
            q = [float(v) for v in tr.q_bn_xyzw]
            ref.quaternion.x, ref.quaternion.y, ref.quaternion.z, ref.quaternion.w = q
            self.pub_ref.publish(ref)
            fix = NavSatFix()
            fix.header.frame_id = "base_link"
            _set_stamp(fix.header.stamp, stamp0)
            fix.status.status = NavSatStatus.STATUS_FIX
            fix.status.service = NavSatStatus.SERVICE_GPS
            fix.latitude, fix.longitude, fix.altitude = float(tr.lat_deg), float(tr.lon_deg), float(tr.h_m)
            fix.position_covariance = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4]
            fix.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN
            self.pub_fix.publish(fix)

            # Timeline: sample k is due when (wall - wall0) * speed + sim0 >= offset_k.
            self.n = self.sim.n_samples
            self.k = 0  # next sample to publish
            self.published = 0
            self.done = False
            self.started = False
            self._wait_since: float | None = None
            self._blocks = self.sim.blocks(max(100, int(round(self.sim.rate_hz))))
            self._blk = None
            self._blk_start = 0
            self._blk_lists: tuple[Any, ...] = ()  # the lists of the current block, set with it
            self._wall0 = 0.0
            self._sim0_ns = 0
            self._last_offset_ns = int(self.sim.offsets_ns(self.n - 1, self.n)[0]) if self.n else 0
            self._steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.timer = self.create_timer(float(values["batch_period_s"]), self._tick, clock=self._steady)
            self.get_logger().info(
                f"{path}: {self.n} samples at {self.sim.rate_hz:g} Hz ({self.sim.duration_s:g} s), seed "
                f"{self.sim.seed}, speed x{self.speed:g}"
                + (f", waiting for {self.wait_for} subscriber(s)" if self.wait_for else ""))

        # -- parameters ----------------------------------------------------------------------
        def _on_set(self, params) -> SetParametersResult:
            for p in params:
                why = check_sim_param(p.name, p.value)
                if why:
                    return SetParametersResult(successful=False, reason=why)
            return SetParametersResult(successful=True)

        def _after_set(self, params) -> None:
            for p in params:
                if p.name == "speed_factor" and hasattr(self, "sim"):
                    self._reanchor(float(p.value))

        def _reanchor(self, speed: float) -> None:
            if self.started:
                now = time.monotonic()
                self._sim0_ns = self._sim_offset_ns(now)
                self._wall0 = now
            self.speed = speed
            if speed != 1.0 and self.pub_clock is None:
                self.get_logger().warning("speed_factor changed from 1: /clock is not published (set "
                                          "publish_clock or start with speed_factor != 1)")

        # -- publishing ----------------------------------------------------------------------
        def _sim_offset_ns(self, wall: float) -> int:
            return self._sim0_ns + int((wall - self._wall0) * self.speed * 1e9)

        def _tick(self) -> None:
            if self.done:
                return
            if not self.started:
                if self.pub_imu.get_subscription_count() < self.wait_for:
                    return
                now = time.monotonic()
                if self.wait_for:
                    if self._wait_since is None:
                        self._wait_since = now  # let the other endpoints of the subscriber match too
                    if now - self._wait_since < 0.5:
                        return
                self.started = True
                self._wall0, self._sim0_ns = now, 0
                self.get_logger().info("timeline started")
            due_ns = self._sim_offset_ns(time.monotonic())
            self._publish_until(due_ns)
            if self.pub_clock is not None:
                self._clock_msg.clock = _stamp_msg(self.sim.start_ns + self.stamp_offset_ns
                                                   + min(due_ns, self._last_offset_ns))
                self.pub_clock.publish(self._clock_msg)
            if self.k >= self.n:
                self.done = True
                self.get_logger().info(f"all {self.published} samples published")

        def _publish_until(self, due_ns: int) -> None:
            imu, joint = self._imu, self._joint
            pub_imu, pub_joint = self.pub_imu.publish, self.pub_joint.publish
            hdr_i, hdr_j = imu.header.stamp, joint.header.stamp
            av, la = imu.angular_velocity, imu.linear_acceleration
            pos, vel = joint.position, joint.velocity
            off = self.stamp_offset_ns
            while self.k < self.n:
                if self._blk is None or self.k >= self._blk_start + len(self._blk):
                    self._blk_start = self.k
                    self._blk = next(self._blocks)
                    b = self._blk
                    self._blk_lists = (b.stamp_ns.tolist(), (b.stamp_ns - self.sim.start_ns).tolist(),
                                       b.omega_p.tolist(), b.f_p.tolist(), b.theta.tolist(),
                                       b.theta_dot.tolist())
                stamps, offsets, omega, force, theta, theta_dot = self._blk_lists
                j = self.k - self._blk_start
                end = len(stamps)
                while j < end and offsets[j] <= due_ns:
                    s = stamps[j] + off
                    sec, nsec = divmod(s, NS_PER_S)
                    hdr_i.sec = sec
                    hdr_i.nanosec = nsec
                    w = omega[j]
                    av.x, av.y, av.z = w
                    f = force[j]
                    la.x, la.y, la.z = f
                    pub_imu(imu)
                    hdr_j.sec = sec
                    hdr_j.nanosec = nsec
                    pos[0] = theta[j]
                    vel[0] = theta_dot[j]
                    pub_joint(joint)
                    j += 1
                published = j - (self.k - self._blk_start)
                self.k += published
                self.published += published
                if j < end:
                    return

    return ImuSimNode


def _set_stamp(stamp, ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)  # floor: nanosec in [0, 1e9) for negatives too


def _stamp_msg(ns: int):
    from builtin_interfaces.msg import Time

    sec, nsec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nsec)


def _spin_until_done(executor, node) -> None:
    """Spin until SIGINT, or until the run is over when ``exit_when_done`` is set."""
    import rclpy

    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
        if node.done and node.exit_when_done:
            # Reliable messages not yet acknowledged when the writer is deleted may never arrive:
            # wait for the subscribers' acknowledgments (at most ACK_WAIT_S) before leaving.
            from rclpy.duration import Duration

            for pub in (node.pub_imu, node.pub_joint):
                pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S))
            return


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run dov_align_ros imu_sim_node``; returns the exit status."""
    return run_node(NODE_NAME, lambda: _make_node_class()(), args, spin=_spin_until_done)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv))

