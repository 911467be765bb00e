"""The exact (closed-form) truth of a base on a turntable, and the ideal IMU samples.

Frames: n = ENU, b = base right-front-up, p = IMU on the turntable with C_p^b = Rz(theta).
Static base (no `motion`), with C_n^p = (C_b^n Rz(theta))^T = Rz(-theta) C_n^b:
- gyro (ideal): omega_ip^p = C_n^p omega_ie^n + theta_dot e_z;
- accelerometer (ideal, at the turntable axis): f^p = C_n^p f_n, f_n = g [eta, xi, 1]/|.|.
Moving base (imu_sim_ros.motion: C_b^n(t), omega_nb^b(t), the IMU point's v^n(t), a^n(t)):
- gyro: omega_ip^p = Rz(theta)^T (C_n^b(t) omega_ie^n + omega_nb^b(t)) + theta_dot e_z;
- accelerometer: f^p = Rz(theta)^T C_n^b(t) (f_n + a^n(t) + 2 omega_ie^n x v^n(t)).
  n is the local-level frame at the pivot's mean position, held fixed over the displacement; neglected:
  the transport rate omega_en = v / R (0.013 deg/h at 0.4 m/s; the angle it turns is x / R, 0.032"
  per metre of horizontal displacement), the turn of the local vertical over the displacement (the same
  0.032" per metre), the free-air gradient of |g| (0.31 ug per metre of heave) and omega_en x v
  (v^2 / R, 0.002 ug at 0.4 m/s).
The lever-arm ("size effect") terms and sensor errors are added in imu_sim_ros.sensors.

`Truth.C_b_n` is the reference attitude of shared/spec/interfaces.md (the chordal L2 mean of the
base attitude over the run's samples, before the first bump); on a still base it is the configured
attitude `C_b_n_centre`, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .attitude import dcm_from_euler_deg, dcm_from_quat, euler_deg_from_dcm, quat_from_dcm, rot_z_batch
from .config import SimConfig
from .earth import earth_rate_n, normal_gravity, specific_force_n
from .units import ARCSEC, DEG, MGAL


@dataclass(frozen=True)
class Truth:
    """Site, gravity, DOV and base attitude of a run (SI unless the name says otherwise)."""

    lat_deg: float
    lon_deg: float
    h_m: float
    eta_rad: float
    xi_rad: float
    dg_mps2: float  # gravity anomaly (paper eq. 3)
    g0_mps2: float  # normal gravity (paper eq. 2 or Somigliana)
    g_mps2: float  # gravity magnitude g0 + dg
    gravity_model: str
    C_b_n: np.ndarray  # (3,3) b -> n (ENU), the reference attitude (mean over the run's samples)
    q_bn_xyzw: np.ndarray  # (4,) ROS order, w >= 0, of C_b_n
    f_n: np.ndarray  # (3,) specific force at rest in n
    omega_ie_n: np.ndarray  # (3,) Earth rate in n
    pitch_deg: float  # of C_b_n
    roll_deg: float
    heading_deg: float
    C_b_n_centre: np.ndarray | None = None  # (3,3) the configured attitude, centre of the base motion

    @property
    def f_b(self) -> np.ndarray:
        """Specific force in the reference b: C_n^b f_n (a still base's accelerometer, before the table)."""
        return self.C_b_n.T @ self.f_n

    @property
    def omega_ie_b(self) -> np.ndarray:
        """Earth rate in the reference b: C_n^b omega_ie^n."""
        return self.C_b_n.T @ self.omega_ie_n


def centre_attitude(cfg: SimConfig) -> np.ndarray:
    """The configured attitude C_b^n (the `attitude` section; the centre of any base motion)."""
    att = cfg.attitude
    if att.q_bn_xyzw is not None:
        return dcm_from_quat(att.q_bn_xyzw)
    return dcm_from_euler_deg(att.pitch_deg, att.roll_deg, att.heading_deg)


def build_truth(cfg: SimConfig, C_b_n_reference: np.ndarray | None = None) -> Truth:
    """The Truth of a configuration; `C_b_n_reference` (a moving base's mean attitude) replaces the
    configured attitude as `C_b_n` (None: the configured one)."""
    lat = cfg.site.latitude_deg * DEG
    att = cfg.attitude
    C_centre = centre_attitude(cfg)
    C = C_centre if C_b_n_reference is None else np.array(C_b_n_reference, dtype=float)
    if att.q_bn_xyzw is not None or C_b_n_reference is not None:
        pitch, roll, heading = euler_deg_from_dcm(C)
    else:  # report the configured angles exactly (heading in [0, 360))
        pitch, roll, heading = att.pitch_deg, att.roll_deg, att.heading_deg % 360.0
    pitch, roll, heading = pitch + 0.0, roll + 0.0, heading + 0.0
    g0 = normal_gravity(cfg.gravity.model, lat, cfg.site.height_m)
    dg = cfg.gravity.anomaly_mgal * MGAL
    g = g0 + dg
    eta, xi = cfg.dov.eta_arcsec * ARCSEC, cfg.dov.xi_arcsec * ARCSEC
    return Truth(
        lat_deg=cfg.site.latitude_deg,
        lon_deg=cfg.site.longitude_deg,
        h_m=cfg.site.height_m,
        eta_rad=eta,
        xi_rad=xi,
        dg_mps2=dg,
        g0_mps2=g0,
        g_mps2=g,
        gravity_model=cfg.gravity.model,
        C_b_n=C,
        q_bn_xyzw=quat_from_dcm(C),
        f_n=specific_force_n(g, eta, xi),
        omega_ie_n=earth_rate_n(lat),
        pitch_deg=pitch,
        roll_deg=roll,
        heading_deg=heading,
        C_b_n_centre=C_centre,
    )


def b_to_p(v_b: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rz(theta)^T v_b for every theta: a constant b-vector seen in p, (N,) -> (N,3)."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty(np.shape(theta) + (3,))
    out[..., 0] = c * v_b[0] + s * v_b[1]
    out[..., 1] = -s * v_b[0] + c * v_b[1]
    out[..., 2] = v_b[2]
    return out


def b_to_p_rows(v_b: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rz(theta_k)^T v_k for every row: (N,3), (N,) -> (N,3)."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty(np.shape(v_b))
    out[:, 0] = c * v_b[:, 0] + s * v_b[:, 1]
    out[:, 1] = -s * v_b[:, 0] + c * v_b[:, 1]
    out[:, 2] = v_b[:, 2]
    return out


def ideal_gyro(truth: Truth, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """omega_ip^p = C_n^p omega_ie^n + theta_dot e_z (rad/s), (N,3)."""
    out = b_to_p(truth.omega_ie_b, np.asarray(theta, dtype=float))
    out[..., 2] += theta_dot
    return out


def ideal_specific_force(truth: Truth, theta: np.ndarray) -> np.ndarray:
    """f^p = C_n^p f_n (m/s^2), (N,3), at the turntable axis (no lever arm)."""
    return b_to_p(truth.f_b, np.asarray(theta, dtype=float))


def C_p_n(truth: Truth, theta: np.ndarray) -> np.ndarray:
    """C_p^n = C_b^n Rz(theta), (N,3,3)."""
    return truth.C_b_n @ rot_z_batch(theta)


def ideal_gyro_moving(
    truth: Truth, C_b_n: np.ndarray, omega_nb_b: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray
) -> np.ndarray:
    """omega_ip^p = Rz(theta)^T (C_n^b(t) omega_ie^n + omega_nb^b(t)) + theta_dot e_z (rad/s), (N,3)."""
    w_b = np.einsum("nji,j->ni", C_b_n, truth.omega_ie_n) + omega_nb_b
    out = b_to_p_rows(w_b, np.asarray(theta, dtype=float))
    out[:, 2] += theta_dot
    return out


def ideal_specific_force_moving(
    truth: Truth, C_b_n: np.ndarray, a_n: np.ndarray, v_n: np.ndarray, theta: np.ndarray
) -> np.ndarray:
    """f^p = Rz(theta)^T C_n^b(t) (f_n + a^n(t) + 2 omega_ie^n x v^n(t)) (m/s^2), (N,3), at the
    turntable axis (no size effect)."""
    f_n = truth.f_n + a_n + 2.0 * np.cross(truth.omega_ie_n, v_n)
    return b_to_p_rows(np.einsum("nji,nj->ni", C_b_n, f_n), np.asarray(theta, dtype=float))
