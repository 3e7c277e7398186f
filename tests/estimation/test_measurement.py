"""One measurement's chain parameters and covariance (pure: no dataset; the chain against
rendered frames is in tests/eval/test_estimate.py)."""

import math

import numpy as np
import pytest

from alight.estimation.ekf import EKFConfig
from alight.estimation.measurement import MeasurementNoiseConfig, frame_chain, measurement_R
from alight.frames import make_T, rpy_to_R
from alight.scenes.quadrotor import CameraMountConfig, T_WC_from_body


@pytest.mark.parametrize("mount", ["gimbal", "body"])
def test_chain_for_tilted_bodies_and_mounts(rng, mount):
    """Random attitudes (up to 30 deg tilt), offsets and camera tilts: chain == T_WC_from_body."""
    for _ in range(50):
        cam = CameraMountConfig(mount=mount, p_BG=tuple(rng.uniform(-0.2, 0.2, 3)),
                                pitch_deg=float(rng.uniform(-60, 60)))
        R = rpy_to_R(*rng.uniform(-0.5, 0.5, 2), rng.uniform(-math.pi, math.pi))
        T_WB = make_T(R, rng.uniform(-20, 20, 3))
        T_WC = T_WC_from_body(T_WB, cam)
        T_CF = make_T(np.eye(3), [*rng.uniform(-1, 1, 2), rng.uniform(0.5, 15.0)])
        ch = frame_chain(T_WB, cam)
        assert np.linalg.norm(ch.position_W(T_CF) - (T_WC @ T_CF)[:3, 3]) < 1e-9
        if mount == "gimbal":
            assert ch.angles.roll == pytest.approx(0.0, abs=1e-12)
            assert ch.angles.pitch == pytest.approx(-math.radians(cam.pitch_deg), abs=1e-12)


def test_measurement_noise_model():
    noise = MeasurementNoiseConfig(model="range", sigma_px=0.5, sigma_side_px=0.5, sigma_angle_deg=0.0,
                                   sigma_floor_m=0.0)
    R_WC = rpy_to_R(0.3, -0.2, 1.0)
    sd = []
    for rho in (2.0, 4.0):
        R = measurement_R(np.array([0.0, 0.0, rho]), np.eye(3), 500.0, 0.5, noise, EKFConfig())
        sd.append(np.sqrt(np.diag(R)))
        np.testing.assert_allclose(sd[-1][0], 0.5 * rho / 1000.0)                      # lateral: sigma rho / 2f
        np.testing.assert_allclose(sd[-1][2], math.sqrt(0.5) * 0.5 * rho ** 2 / 250.0)  # along the ray
    assert sd[1][0] / sd[0][0] == pytest.approx(2.0) and sd[1][2] / sd[0][2] == pytest.approx(4.0)
    R = measurement_R(np.array([0.3, -0.2, 3.0]), R_WC, 500.0, 0.5, MeasurementNoiseConfig(), EKFConfig())
    np.linalg.cholesky(R)
    np.testing.assert_array_equal(R, R.T)
    const = measurement_R(np.array([0.3, -0.2, 3.0]), R_WC, 500.0, 0.5, MeasurementNoiseConfig(model="constant"),
                          EKFConfig())
    np.testing.assert_allclose(const, EKFConfig().R)


def test_own_state_noise_terms_and_the_consider_covariance():
    """White navigation errors enter R (gimbal noise across the line of sight, yaw across the
    horizontal offset, stamp jitter along the velocity); the position jitter does not (it is
    the frame's motion, frame_q); slow ones are the consider covariance."""
    from alight.estimation.measurement import OwnStateNoise, consider_covariance
    from alight.scenes.navigation import NAV_PRESETS

    base = MeasurementNoiseConfig(model="range", sigma_px=1e-6, sigma_side_px=1e-6, sigma_floor_m=0.0)
    p_C = np.array([0.0, 0.0, 4.0])                 # 4 m straight down the optical axis
    R_WC = rpy_to_R(math.pi, 0.0, 0.0)               # camera looking down: C's z is -z_W
    own = OwnStateNoise(position_m=(0.02, 0.03, 0.05), tilt_rad=0.01, yaw_rad=0.0, time_s=0.004)
    v = np.array([5.0, 0.0, 0.0])
    R = measurement_R(p_C, R_WC, 500.0, 0.5, base, EKFConfig(), own, v)
    # x: tilt 4 m * 0.01, stamp 5 m/s * 4 ms; y: tilt; z (along the ray): nothing (the jitter is not in R)
    np.testing.assert_allclose(np.diag(R), [0.04 ** 2 + 0.02 ** 2, 0.04 ** 2, 0.0], atol=1e-12)
    # yaw: a tag 3 m east of the camera moves north-south, by |h| * yaw
    yaw_only = OwnStateNoise(yaw_rad=0.02)
    Ry = measurement_R(np.array([3.0, 0.0, 0.0]), np.eye(3), 500.0, 0.5, base, EKFConfig(), yaw_only)
    np.testing.assert_allclose(np.diag(Ry), [0.0, (3.0 * 0.02) ** 2, 0.0], atol=1e-10)
    # the slow parts: attitude biases across the line of sight and the stamp offset along v
    slow = OwnStateNoise(tilt_bias_rad=0.01, time_offset_s=0.005)
    C = consider_covariance(np.array([0.0, 0.0, -4.0]), v, slow)
    np.testing.assert_allclose(np.diag(C), [0.04 ** 2 + 0.025 ** 2, 0.04 ** 2, 0.0], atol=1e-12)
    # from the presets: perfect is nothing; gnss through a gimbal: the encoders' noise, not the body's tilt
    assert OwnStateNoise.from_nav(NAV_PRESETS["perfect"]) == OwnStateNoise(
        position_tau_s=NAV_PRESETS["perfect"].pos_jitter_tau_s)
    gp = NAV_PRESETS["gnss"]
    g = OwnStateNoise.from_nav(gp)
    assert g.position_m == gp.pos_jitter_sigma_m and g.position_tau_s == gp.pos_jitter_tau_s
    assert math.degrees(g.tilt_rad) == pytest.approx(gp.gimbal_sigma_deg) and g.tilt_bias_rad == 0.0
    assert math.degrees(g.yaw_bias_rad) == pytest.approx(2.0)
    assert g.time_offset_s == gp.camera_time_offset_s


def test_frame_q_matches_the_jitter_over_a_quarter_of_its_correlation_time(rng):
    """frame_q: a random walk whose increment variance over tau / 4 equals the simulated
    second-order Gauss-Markov jitter's (5%: 4000 sampled increments)."""
    from alight.estimation.measurement import OwnStateNoise
    from alight.scenes.navigation import SmoothGaussMarkov

    sigma, tau, dt = (0.02, 0.02, 0.03), 1.0, 0.01
    qh, qz = OwnStateNoise(position_m=sigma, position_tau_s=tau).frame_q()
    lag = int(round(0.25 * tau / dt))
    inc = []
    for _ in range(40):
        gm = SmoothGaussMarkov(np.array(sigma), tau, rng)
        vals = []
        for _ in range(100 * lag + 1):
            vals.append(gm.value.copy())
            gm.step(dt)
        v = np.array(vals)
        inc.append(v[lag::lag] - v[:-lag:lag])
    inc = np.concatenate(inc)
    var = inc.var(axis=0)
    assert qh * 0.25 * tau == pytest.approx(0.5 * (var[0] + var[1]), rel=0.05)
    assert qz * 0.25 * tau == pytest.approx(var[2], rel=0.05)


def test_pnp_covariance_against_monte_carlo_pnp(rng):
    """The Jacobian model against the detectors' pose (IPPE refined by Levenberg-Marquardt,
    detector.backends.common.pose_T_CF) on noisy projected corners (iid plus a common
    shift), off-axis and tilted: each position std within 8% (3000 solves)."""
    from alight.detector.backends.common import pose_T_CF
    from alight.estimation.measurement import pnp_covariance_C

    f, s, si, sc = 500.0, 0.5, 0.2, 0.15
    R_CF = rpy_to_R(math.pi + 0.3, 0.2, 0.4)         # facing the camera, tilted 0.3 / 0.2 rad
    p = np.array([0.6, -0.4, 2.5])
    obj = np.array([[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.5, -0.5, 0.0], [-0.5, -0.5, 0.0]]) * s
    X = obj @ R_CF.T + p
    uv = f * X[:, :2] / X[:, 2:3]
    K = np.array([[f, 0.0, 0.0], [0.0, f, 0.0], [0.0, 0.0, 1.0]])
    ts = []
    for _ in range(3000):
        noisy = uv + si * rng.standard_normal((4, 2)) + sc * rng.standard_normal(2)
        T = pose_T_CF(noisy, s, K)
        ts.append(T[:3, 3])
    ts = np.array(ts)
    C = pnp_covariance_C(p, R_CF, f, s, si, sc)
    np.testing.assert_allclose(np.sqrt(np.diag(np.cov(ts.T))), np.sqrt(np.diag(C)), rtol=0.08)
    assert np.all(np.abs(ts.mean(axis=0) - p) <= 4.0 * np.sqrt(np.diag(C) / len(ts)) + 1e-4)   # no bias
    # and the coupling the closed form misses: at the centre, fronto-parallel, lateral > sigma rho / 2f
    C0 = pnp_covariance_C(np.array([0.0, 0.0, 2.0]), np.diag([1.0, -1.0, -1.0]), f, s, si, 0.0)
    assert math.sqrt(C0[0, 0]) > 1.3 * si * 2.0 / (2.0 * f)


def test_detector_bias_covariance_along_and_across_the_line_of_sight():
    """The systematic detector error: bias_range_frac * rho along the line of sight,
    bias_lateral_px * rho / f across it, in any frame (isotropic about the ray)."""
    from alight.estimation.measurement import detector_bias_covariance

    noise = MeasurementNoiseConfig(bias_range_frac=0.002, bias_lateral_px=0.1)
    p = np.array([1.0, -2.0, -2.0])                  # rho = 3
    C = detector_bias_covariance(p, 500.0, noise)
    u = p / 3.0
    e = np.array([2.0, 1.0, 0.0]) / math.sqrt(5.0)   # across the ray
    assert u @ C @ u == pytest.approx((0.002 * 3.0) ** 2, rel=1e-12)
    assert e @ C @ e == pytest.approx((0.1 * 3.0 / 500.0) ** 2, rel=1e-12)
    assert abs(u @ C @ e) < 1e-18
    np.testing.assert_array_equal(detector_bias_covariance(np.zeros(3), 500.0, noise), np.zeros((3, 3)))
