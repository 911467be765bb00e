#!/usr/bin/env python3
"""A consumer of ``alignment_node`` that another stack can copy: waits for the final, valid deflection of
the vertical and uses it with its covariance, from one message.

    python3 examples/dov_consumer.py [--ros-args -r __ns:=/robot1 -p timeout_s:=600.0 -p once:=true]

It needs rclpy and the standard messages only (nothing of dov_align_ros). The contract it relies on is
``docs/diagnostics.md``:

* ``alignment/gravity_disturbance`` (geometry_msgs/AccelWithCovarianceStamped, reliable, transient-local:
  it may start before or after the aligner) carries ``dg^n = [-eta g, -xi g, 0]`` in ENU and, in
  ``covariance[0..1][0..1]``, ``g^2`` times the DOV covariance. Only the final, valid result is finite;
  NaN means "not final, invalid, or restarted": keep waiting (a restart publishes NaN at once, so a value
  from before it is dropped here).
* ``g`` is the normal gravity at the site: from ``fix`` (sensor_msgs/NavSatFix, transient-local) when
  there is one (WGS-84 Somigliana), else 9.80665 m/s^2 (a relative error below 0.3 % of the DOV).
* ``/diagnostics`` (optional): the aligner's status (named ``<namespace>/alignment_node``) with the keys
  ``final`` and ``valid``: a final result that is invalid ends the wait with its reasons.

Parameters: ``once`` (true: exit after the first valid result; false: keep following restarts),
``timeout_s`` (0: wait for ever), ``aligner`` (the status name; default ``<namespace>/alignment_node``).
Exit status: 0 a valid result, 3 the alignment ended invalid, 1 no result within ``timeout_s``.
"""

from __future__ import annotations

import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelWithCovarianceStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import NavSatFix

ARCSEC = math.pi / 180.0 / 3600.0
STANDARD_GRAVITY = 9.80665
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def normal_gravity(lat_deg: float, h_m: float) -> float:
    """WGS-84 Somigliana normal gravity with the free-air term, m/s^2."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    return 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2) - 3.086e-6 * h_m


def dov_from_message(msg: AccelWithCovarianceStamped, g: float):
    """(eta, xi, 2x2 covariance) in rad and rad^2, or None while the message says "no valid result"."""
    lin, c = msg.accel.accel.linear, msg.accel.covariance
    if not (math.isfinite(lin.x) and math.isfinite(lin.y)) or c[0] < 0.0:
        return None
    eta, xi = -lin.x / g, -lin.y / g
    cov = [[c[0] / g**2, c[1] / g**2], [c[6] / g**2, c[7] / g**2]]
    return eta, xi, cov


class DovConsumer(Node):
    def __init__(self):
        super().__init__("dov_consumer")
        self.once = bool(self.declare_parameter("once", True).value)
        self.timeout_s = float(self.declare_parameter("timeout_s", 0.0).value)
        ns = self.get_namespace().rstrip("/")
        self.aligner = str(self.declare_parameter("aligner", f"{ns}/alignment_node").value)
        self.g, self.g_source = STANDARD_GRAVITY, "standard gravity"
        self.result = None  # (eta, xi, cov) of the last valid result
        self.last = None  # the last gravity-disturbance message
        self.valid_since: float | None = None
        self.exit_code: int | None = None
        self.state = ""
        self.create_subscription(AccelWithCovarianceStamped, "alignment/gravity_disturbance", self.on_dg,
                                 LATCHED)
        self.create_subscription(NavSatFix, "fix", self.on_fix, LATCHED)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 10)
        self.started = time.monotonic()
        self.create_timer(0.5, self.on_timer)
        self.say("start", "waiting for the final DOV on alignment/gravity_disturbance")

    def say(self, state: str, text: str) -> None:
        if state != self.state:
            self.state = state
            print(f"dov_consumer: {text}", flush=True)

    def on_fix(self, msg: NavSatFix) -> None:
        if math.isfinite(msg.latitude) and math.isfinite(msg.altitude):
            self.g, self.g_source = normal_gravity(msg.latitude, msg.altitude), "normal gravity at the fix"
            self.state = "fix"  # the DOV scales with g: say it again with the site's gravity
            if self.last is not None:
                self.on_dg(self.last)

    def on_dg(self, msg: AccelWithCovarianceStamped) -> None:
        self.last = msg
        got = dov_from_message(msg, self.g)
        if got is None:  # not final, invalid, or a restart: whatever we had is not current any more
            self.result, self.valid_since = None, None
            self.say("waiting", "no valid final DOV (alignment running, restarted or invalid): waiting")
            return
        eta, xi, cov = got
        s_eta, s_xi = math.sqrt(cov[0][0]), math.sqrt(cov[1][1])
        corr = cov[0][1] / (s_eta * s_xi)
        self.result = got
        if self.valid_since is None:
            self.valid_since = time.monotonic()
        self.say("valid", f"DOV eta {eta / ARCSEC:.3f}\" +- {s_eta / ARCSEC:.3f}\", "
                          f"xi {xi / ARCSEC:.3f}\" +- {s_xi / ARCSEC:.3f}\", correlation {corr:+.4f} "
                          f"(g {self.g:.5f} m/s^2, {self.g_source})")

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name != self.aligner:
                continue
            values = {kv.key: kv.value for kv in st.values}
            if values.get("final") == "true" and values.get("valid") == "false":
                self.say("invalid", f"the alignment ended INVALID: {st.message}")
                if self.once:
                    self.exit_code = 3

    def on_timer(self) -> None:
        # a valid result: done once the site's gravity is known (fix), or after 2 s without a fix
        settled = self.valid_since is not None and (self.g_source != "standard gravity"
                                                    or time.monotonic() - self.valid_since > 2.0)
        if self.once and self.exit_code is None and settled:
            self.exit_code = 0
        late = time.monotonic() - self.started > self.timeout_s
        if self.timeout_s > 0.0 and self.exit_code is None and late:
            print(f"dov_consumer: no valid DOV within {self.timeout_s:g} s", flush=True)
            self.exit_code = 1


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = DovConsumer()
    try:
        while rclpy.ok() and node.exit_code is None:
            rclpy.spin_once(node, timeout_sec=0.2)
    except KeyboardInterrupt:
        return 130
    finally:
        code = node.exit_code
        node.destroy_node()
        rclpy.try_shutdown()
    return 1 if code is None else code


if __name__ == "__main__":
    sys.exit(main())
