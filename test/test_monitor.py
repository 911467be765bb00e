"""The demo monitor's readings and final table (``dov_align_ros.ros.monitor``), without ROS: messages are
stand-ins with the fields of geometry_msgs QuaternionStamped / Vector3Stamped."""

from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from dov_align_ros.core.rotations import dcm_to_quat, euler_to_dcm
from dov_align_ros.core.units import ARCSEC
from dov_align_ros.ros.monitor import final_report, progress_line, readings_of

DEG = math.pi / 180.0
VALUES = {  # as build_status writes them (text, rounded)
    "phase": "done", "DOV estimator": "lsq", "samples used": "36000", "samples rejected": "0", "gaps": "0",
    "restarts": "0", "coarse time (s)": "180.0", "fine time (s)": "180.0",
    "DOV kalman eta (arcsec)": "5.123", "DOV kalman xi (arcsec)": "17.500",
    "DOV kalman eta 1-sigma (arcsec)": "0.350", "DOV kalman xi 1-sigma (arcsec)": "0.360",
    "DOV lsq eta (arcsec)": "4.990", "DOV lsq xi (arcsec)": "17.900",
    "DOV lsq eta 1-sigma (arcsec)": "0.110", "DOV lsq xi 1-sigma (arcsec)": "0.120",
    "DOV eta (arcsec)": "4.990", "DOV xi (arcsec)": "17.900",
    "level E 1-sigma (arcsec)": "0.35", "level N 1-sigma (arcsec)": "0.36",
    "heading 1-sigma (arcsec)": "60.0",
    "pitch (deg)": "n/a", "roll (deg)": "n/a", "heading (deg)": "n/a",
}


def _vec(x, y, z):
    return NS(vector=NS(x=x, y=y, z=z))


def test_readings_take_published_values_from_the_topics():
    q = dcm_to_quat(euler_to_dcm(10.0 * DEG, -2.0 * DEG, 30.0 * DEG))
    att = NS(quaternion=NS(x=q[0], y=q[1], z=q[2], w=q[3]))
    eta, xi = 4.98765432 * ARCSEC, 17.91234567 * ARCSEC
    r = readings_of(VALUES, "OK", "done", att, _vec(-xi, eta, 2.0 * ARCSEC), _vec(eta, xi, 0.0))
    assert r.euler_deg == pytest.approx((10.0, -2.0, 30.0), abs=1e-9)  # not the diagnostics' "n/a"
    assert r.dov_arcsec == pytest.approx((4.98765432, 17.91234567), abs=1e-9)  # full precision
    np.testing.assert_allclose(r.misalignment_arcsec, [-17.91234567, 4.98765432, 2.0], atol=1e-9)
    assert r.estimators["kalman"] == pytest.approx((5.123, 17.5, 0.35, 0.36))
    assert r.sigma_arcsec.tolist() == pytest.approx([0.35, 0.36, 60.0])
    truth = {"pitch_deg": 10.0, "roll_deg": -2.0, "heading_deg": 30.0, "eta_arcsec": 5.0, "xi_arcsec": 18.0,
             "mis_arcsec": (-18.0, 5.0, 5.0 * math.tan(34 * DEG)), "q_bn_xyzw": list(q)}
    table, errors = final_report(r, truth)
    assert errors["lsq"] == pytest.approx((4.98765432 - 5.0, 17.91234567 - 18.0), abs=1e-9)
    assert errors["kalman"] == pytest.approx((0.123, -0.5), abs=1e-9)
    assert "lsq (published)" in table and "kalman" in table
    line = progress_line(12.0, r)
    assert "DOV[lsq] eta   4.99\" xi  17.91\"" in line and "done" in line


def test_readings_without_topics_fall_back_to_the_diagnostics():
    r = readings_of({**VALUES, "pitch (deg)": "10.5", "roll (deg)": "1.25", "heading (deg)": "45.0"})
    assert r.euler_deg == (10.5, 1.25, 45.0)
    assert all(math.isnan(v) for v in r.misalignment_arcsec) and math.isnan(r.dov_arcsec[0])
    table, errors = final_report(r, None)
    assert errors == {} and "n/a" in table


def test_final_table_takes_phi_u_of_the_heading_estimator_in_use():
    from dov_align_ros.ros.monitor import truth_of
    from imu_sim_ros.ros.sim_node import default_config_file

    truth = truth_of(str(default_config_file()))
    eq60 = truth["mis_arcsec"][2]
    lsq = truth["phi_u_lsq_heading_arcsec"]
    assert eq60 == pytest.approx(3.376, abs=1e-3) and lsq == pytest.approx(1.666, abs=1e-3)

    def phi_u_truth(table):
        line = next(ln for ln in table.splitlines() if ln.strip().startswith("phi_U"))
        return float(line.split()[-1])

    for estimator, want in (("lsq", lsq), ("kalman", eq60)):
        r = readings_of({**VALUES, "heading estimator": estimator}, misalignment=_vec(0.0, 0.0, 0.0))
        table, _ = final_report(r, truth)
        assert phi_u_truth(table) == pytest.approx(want, abs=1e-4), estimator
