"""The zero-velocity observation averaged over each filter step (core.step_mean_zupt)."""

import numpy as np
import pytest

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.kalman import DG, DV, NABLA, PHI, FineAlignmentFilter
from dov_align_ros.core.pipeline_output import filter_noise
from dov_align_ros.core.rotations import rotvec_to_dcm, skew
from dov_align_ros.core.step_mean_zupt import observation_matrix, step_means
from dov_align_ros.offline.experiments.motion import CLASSES, one_run


def _steps(rng, n):
    """Random step boundaries over n samples (1 to 12 samples a step)."""
    starts = [0]
    while True:
        nxt = starts[-1] + int(rng.integers(1, 13))
        if nxt >= n:
            break
        starts.append(nxt)
    starts = np.array(starts)
    ends = np.concatenate([starts[1:], [n]]) - 1
    return starts, ends


def test_step_means_are_the_per_step_loops():
    rng = np.random.default_rng(3)
    n = 500
    incr = rng.normal(size=(n, 3)) * 0.01 + np.array([0.0, 0.0, 0.098])
    t = np.cumsum(rng.uniform(0.008, 0.012, n)) + 40.0
    Q = np.array([rotvec_to_dcm(v) for v in rng.normal(size=(n, 3))])
    w = rng.normal(size=(n, 3))
    starts, ends = _steps(rng, n)
    lag, tau, lever_rate = step_means(incr, t, starts, ends, Q, w)
    assert len(lag) == len(tau) == len(lever_rate) == len(starts)
    for j, (a, b) in enumerate(zip(starts, ends)):
        c = np.cumsum(incr[a:b + 1], axis=0)  # the integral from the step's start to each sample
        np.testing.assert_allclose(lag[j], np.mean(c[-1] - c, axis=0), atol=1e-12)
        assert tau[j] == pytest.approx(np.mean(t[b] - t[a:b + 1]), abs=1e-12)
        want = np.mean([Q[k] @ skew(w[k]) for k in range(a, b + 1)], axis=0)
        np.testing.assert_allclose(lever_rate[j], want, atol=1e-12)
        r = rng.normal(size=3)  # lever_rate r is the mean of C_b^{i_p0} (omega_b x r)
        np.testing.assert_allclose(lever_rate[j] @ r,
                                   np.mean([Q[k] @ np.cross(w[k], r) for k in range(a, b + 1)], axis=0),
                                   atol=1e-12)


def test_observation_matrix_carries_the_velocity_error_back_through_eq71():
    """H x is the velocity error tau seconds before the step's end: dV - tau (f x phi + C nabla + dg)."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=18)
    f_n = np.array([0.0, 0.0, 9.8])
    C = rotvec_to_dcm(rng.normal(size=3))
    for dg_on in (False, True):
        H = observation_matrix(0.045, C, f_n, dg_on)
        accel = skew(f_n) @ x[PHI] + C @ x[NABLA] + (x[DG] if dg_on else 0.0)
        np.testing.assert_allclose(H @ x, (x[DV] - 0.045 * accel)[:2], atol=1e-14)
    np.testing.assert_array_equal(observation_matrix(0.0, C, f_n, True)[:, DV], np.eye(3)[:2])


def test_update_with_the_default_h_is_eq75():
    """update(z) and update(z, H) with eq. 75's H (tau = 0) give the same filter."""
    noise = filter_noise(AlignmentConfig())
    a, b = (FineAlignmentFilter(noise, np.array([0.0, 5e-5, 5e-5])) for _ in range(2))
    C, f = np.eye(3), np.array([0.0, 0.0, 9.8])
    for k in range(60):
        z = np.array([1e-4 * np.sin(k), 2e-4 * np.cos(k)])
        for kf in (a, b):
            kf.predict(C, f, 0.1)
        a.update(z)
        b.update(z, observation_matrix(0.0, C, f, False))
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-18)
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-24)


@pytest.mark.slow
def test_translational_vibration_does_not_alias_into_the_kalman_dov():
    """0.05 g at 10.3, 30 and 45 Hz, sampled once a 0.1-s step, used to alias into the velocity the
    filter observes (0.3 Hz, 7.6 mm/s): the Kalman xi was 0.44" off the still base's on this draw
    (10 draws: RMSE 1.39x still). Averaged over the step it is the still base's within 0.01"."""
    vib = one_run(CLASSES["vibration 0.05 g, 10-45 Hz"], seed=2)
    still = one_run(CLASSES["still"], seed=2)
    assert vib["valid"] and still["valid"]
    for key in ("eta_arcsec", "xi_arcsec"):
        assert abs(vib["kalman"][key] - still["kalman"][key]) < 0.03
        assert vib["kalman"][key.replace("_arcsec", "_sigma_arcsec")] < 1.1 * still["kalman"][
            key.replace("_arcsec", "_sigma_arcsec")]
