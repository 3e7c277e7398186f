"""Target EKF: model, Jacobian, noise, filterpy equivalence, linear case, NEES, robustness.

On the default (interpreted) backend; tests/estimation/test_kernels.py checks the sparse
kernels against dense algebra and the compiled backend against this one."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.stats import chi2

from alight.config import ConfigError, from_dict
from alight.estimation import ekf as E
from alight.estimation.ekf import (
    EKFConfig,
    TargetEKF,
    chi2_3dof_ppf,
    continuous_jacobian_A,
    ekf_predict,
    ekf_update,
    f_unicycle,
    init_from_two,
    jacobian_F,
    process_noise_Q,
    transition,
)
from alight.frames import wrap_angle

H200 = 1.0 / 200.0
SIG = 0.05          # [m] measurement noise of the simulated detector
Q_DEF = EKFConfig().q


def random_state(rng, omega=None):
    x = np.array([*rng.uniform(-50, 50, 3), rng.uniform(-math.pi, math.pi), rng.uniform(-15, 15),
                  rng.uniform(-1.5, 1.5), rng.uniform(-1, 1)])
    if omega is not None:
        x[5] = omega
    return x


def random_spd(rng, n=7):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n) * 0.1


def circle(t, v=10.0, r=20.0):
    """Truth on a circle through the origin, heading 0 at t=0: position (3,), state (7,)."""
    w = v / r
    p = np.array([r * math.sin(w * t), r * (1.0 - math.cos(w * t)), 0.0])
    return p, np.array([*p, wrap_angle(w * t), v, w, 0.0])


# ----------------------------------------------------------------------------- model


@pytest.mark.parametrize("omega", [0.0, 1e-9, -3e-4, 0.5, -2.0, 19.0])
def test_transition_matches_numerical_integration(rng, omega):
    x = random_state(rng, omega)
    for dt in (0.005, 0.1, 0.7):
        sol = solve_ivp(lambda t, s: [s[4] * math.cos(s[3]), s[4] * math.sin(s[3]), s[6], s[5], 0, 0, 0],
                        (0.0, dt), x, rtol=1e-12, atol=1e-12, method="DOP853")
        ref = sol.y[:, -1]
        got = f_unicycle(x, dt)
        np.testing.assert_allclose(got[[0, 1, 2, 4, 5, 6]], ref[[0, 1, 2, 4, 5, 6]], rtol=0, atol=1e-8)
        assert abs(wrap_angle(got[3] - ref[3])) < 1e-12


def test_transition_is_an_exact_flow_and_continuous_at_the_series_switch(rng):
    for _ in range(20):
        x = random_state(rng)
        a, b = rng.uniform(0, 0.3, 2)
        np.testing.assert_allclose(f_unicycle(f_unicycle(x, a), b)[:3], f_unicycle(x, a + b)[:3], atol=1e-11)
    # omega*dt crosses the |a| = 0.1 switch between series and closed form
    x = np.array([1.0, 2.0, 3.0, 0.7, 8.0, 0.0, 0.2])
    lo, hi = x.copy(), x.copy()
    lo[5], hi[5] = 0.1 / 0.5 * (1 - 1e-12), 0.1 / 0.5 * (1 + 1e-12)
    (xl, Fl), (xh, Fh) = transition(lo, 0.5), transition(hi, 0.5)
    np.testing.assert_allclose(xl, xh, atol=1e-10)
    np.testing.assert_allclose(Fl, Fh, atol=1e-10)
    # omega = 0: a straight line
    x[5] = 0.0
    np.testing.assert_allclose(f_unicycle(x, 2.0)[:3], [1 + 16 * math.cos(0.7), 2 + 16 * math.sin(0.7), 3.4],
                               atol=1e-12)


@pytest.mark.parametrize("omega", [0.0, 1e-9, 0.05, -0.8, 3.0])
def test_jacobian_against_central_differences(rng, omega):
    # central differences with step 1e-6: truncation ~1e-12 * |f'''|, rounding ~1e-16 * |f| / 1e-6
    for dt in (0.005, 0.05, 0.5):
        x = random_state(rng, omega)
        F = jacobian_F(x, dt)
        Fn = np.zeros((7, 7))
        for j in range(7):
            e = np.zeros(7)
            e[j] = 1e-6
            d = f_unicycle(x + e, dt) - f_unicycle(x - e, dt)
            d[3] = wrap_angle(d[3])
            Fn[:, j] = d / 2e-6
        np.testing.assert_allclose(F, Fn, rtol=1e-6, atol=1e-7)


def test_process_noise_equals_van_loan_expm(rng):
    """Closed-form Q == Van Loan (Phi = expm([[-A, L Qc L^T], [0, A^T]] dt)) of the frozen linearisation."""
    for _ in range(10):
        x = random_state(rng)
        q = rng.uniform(0.01, 2.0, 3)
        dt = rng.choice([0.005, 0.05, 0.4])
        A = continuous_jacobian_A(x)
        Wc = np.zeros((7, 7))
        Wc[4, 4], Wc[5, 5], Wc[6, 6] = q
        M = np.zeros((14, 14))
        M[:7, :7], M[:7, 7:], M[7:, 7:] = -A, Wc, A.T
        Phi = expm(M * dt)
        Q_ref = Phi[7:, 7:].T @ Phi[:7, 7:]
        Q = process_noise_Q(x, dt, q)
        np.testing.assert_allclose(Q, Q_ref, rtol=1e-9, atol=1e-14 * max(1.0, np.abs(Q_ref).max()))
        assert np.all(np.linalg.eigvalsh(Q) > -1e-15)


def test_predict_with_dt_zero_is_identity(rng):
    x, P = random_state(rng), random_spd(rng)
    x2, P2 = ekf_predict(x, P, 0.0, Q_DEF)
    np.testing.assert_allclose(x2, x, atol=1e-15)
    np.testing.assert_allclose(P2, P, atol=1e-15)
    with pytest.raises(ValueError, match="dt"):
        ekf_predict(x, P, -0.1, Q_DEF)


# ----------------------------------------------------------------------------- filterpy


def test_predict_and_update_equal_filterpy(rng):
    """Our EKF (ekf_predict / ekf_update: the kernels) == filterpy.kalman.ExtendedKalmanFilter with the
    same model, within 1e-10."""
    for _ in range(25):
        x, P = random_state(rng), random_spd(rng)
        q = tuple(rng.uniform(0.0, 2.0, 3))
        R = random_spd(rng, 3) * 0.01
        dt = float(rng.choice([0.005, 0.05, 0.3]))
        z = x[:3] + rng.normal(0, 0.5, 3)
        fp = E.FilterpyTargetEKF(q, R=R, x=x, P=P)
        xo, Po = ekf_predict(x, P, dt, q)
        fp.predict(dt)
        np.testing.assert_allclose(fp.x.ravel(), xo, rtol=0, atol=1e-10)
        np.testing.assert_allclose(fp.P, Po, rtol=0, atol=1e-10)
        xo, Po, info = ekf_update(xo, Po, z, R)
        fp.update(z)
        assert info.accepted
        np.testing.assert_allclose(fp.x.ravel(), xo, rtol=0, atol=1e-10)
        np.testing.assert_allclose(fp.P, Po, rtol=0, atol=1e-10)
        np.testing.assert_allclose(fp.y.ravel(), info.y, atol=1e-12)
        assert fp.mahalanobis ** 2 == pytest.approx(info.nis, rel=1e-9)


def test_linear_case_matches_linear_kalman_filter(rng):
    """Straight line, theta fixed, omega noise 0: the EKF is exactly a constant-velocity KF.

    With P_theta = P_omega = 0 and q_omega = 0, theta and omega never move, and the
    EKF on [x, y, z, v, v_z] is the linear KF with F = [[I3, (c dt, s dt, 0), (0, 0, dt)],
    [0, I2]] and the white-noise-acceleration Q along (c, s) and along z.
    """
    from filterpy.kalman import KalmanFilter

    th, dt, q = 0.6, 0.05, (0.3, 0.0, 0.02)
    c, s = math.cos(th), math.sin(th)
    R = np.diag([0.05, 0.04, 0.06]) ** 2
    x = np.array([1.0, -2.0, 0.5, th, 7.0, 0.0, 0.1])
    P = np.zeros((7, 7))
    idx = [0, 1, 2, 4, 6]
    P[np.ix_(idx, idx)] = np.diag([0.1, 0.2, 0.1, 1.0, 0.3])
    kf = KalmanFilter(dim_x=5, dim_z=3)
    kf.x = x[idx].reshape(5, 1).copy()
    kf.P = P[np.ix_(idx, idx)].copy()
    kf.F = np.array([[1, 0, 0, c * dt, 0], [0, 1, 0, s * dt, 0], [0, 0, 1, 0, dt], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1.0]])
    qv, _, qz = q
    kf.Q = np.array([
        [c * c * qv * dt ** 3 / 3, c * s * qv * dt ** 3 / 3, 0, c * qv * dt ** 2 / 2, 0],
        [c * s * qv * dt ** 3 / 3, s * s * qv * dt ** 3 / 3, 0, s * qv * dt ** 2 / 2, 0],
        [0, 0, qz * dt ** 3 / 3, 0, qz * dt ** 2 / 2],
        [c * qv * dt ** 2 / 2, s * qv * dt ** 2 / 2, 0, qv * dt, 0],
        [0, 0, qz * dt ** 2 / 2, 0, qz * dt]])
    kf.H = np.hstack([np.eye(3), np.zeros((3, 2))])
    kf.R = R
    truth = x.copy()
    for k in range(200):
        truth = f_unicycle(truth, dt)
        z = truth[:3] + rng.normal(0, 0.05, 3)
        x, P = ekf_predict(x, P, dt, q)
        x, P, _ = ekf_update(x, P, z, R)
        kf.predict()
        kf.update(z.reshape(3, 1))
        np.testing.assert_allclose(x[idx], kf.x.ravel(), rtol=0, atol=1e-9)
        np.testing.assert_allclose(P[np.ix_(idx, idx)], kf.P, rtol=0, atol=1e-12)
    assert x[3] == pytest.approx(th, abs=1e-15) and x[5] == 0.0
    assert np.all(P[3] == 0.0) and np.all(P[5] == 0.0)


# ----------------------------------------------------------------------------- NEES


def _step_vec(X, dt):
    """Exact unicycle step for a batch (N, 7) (np.sinc form of the arc coefficients)."""
    th, v, w = X[:, 3], X[:, 4], X[:, 5]
    a = w * dt
    s1 = np.sinc(a / np.pi)                          # sin(a)/a
    c1 = 0.5 * a * np.sinc(a / (2 * np.pi)) ** 2     # (1 - cos a)/a
    c, s = np.cos(th), np.sin(th)
    X = X.copy()
    X[:, 0] += v * dt * (c * s1 - s * c1)
    X[:, 1] += v * dt * (s * s1 + c * c1)
    X[:, 2] += X[:, 6] * dt
    X[:, 3] = th + a
    return X


def _simulate_truth(rng, n_runs, t_end, x0, q, omega_dot=None, dt=2e-3, every=25):
    """Truth from the filter's own stochastic model (white v, omega, v_z accelerations of
    intensity q, integrated at 2 ms) plus an optional deterministic yaw acceleration;
    returns states (K, n_runs, 7) every ``every`` steps (20 Hz)."""
    X = np.tile(np.asarray(x0, float), (n_runs, 1))
    out = [X.copy()]
    sq = np.sqrt(np.asarray(q) * dt)
    for k in range(int(round(t_end / dt))):
        X = _step_vec(X, dt)
        X[:, 4:7] += rng.normal(size=(n_runs, 3)) * sq
        if omega_dot is not None:
            X[:, 5] += omega_dot((k + 0.5) * dt) * dt
        if (k + 1) % every == 0:
            out.append(X.copy())
    return np.array(out)


EIGHT_A = 2.405           # first zero of J0: theta = A sin(2 pi t / T) closes the path into an eight
EIGHT_T = 30.0            # [s] period of the eight


@pytest.mark.parametrize("motion", ["circle", "figure_eight"])
def test_nees_within_chi_square_bounds(rng, motion):
    """Monte Carlo consistency: 20 runs, 200 Hz predicts, 20 Hz updates, 5 cm noise.

    Circle: 10 s at 10 m/s with a 0.5 rad/s yaw rate; figure-eight: one whole eight,
    30 s at 5 m/s with theta = A sin(2 pi t / 30 s) (0.11 rad/s^2 peak yaw
    acceleration, unmodelled by the filter; a 20 s eight, 0.24 rad/s^2, makes the
    default q_omega overconfident: mean NEES ~7.9). Both add the filter's own process
    noise to the truth. Checks on the per-time average NEES over the N runs (7 dof),
    after 2 s: its mean over time within 7 +- 10 % (its Monte Carlo spread is ~0.3),
    and >= 85 % of the times inside the two-sided 95 % interval chi2(7 N) / N.
    """
    cfg = EKFConfig()
    n_runs = 20
    if motion == "circle":
        t_end, x0, wdot = 10.0, [0, 0, 0, 0, 10.0, 0.5, 0], None
    else:
        t_end = EIGHT_T
        k = 2 * math.pi / EIGHT_T
        x0, wdot = [0, 0, 0, 0, 5.0, EIGHT_A * k, 0], (lambda t: -EIGHT_A * k * k * math.sin(k * t))
    X = _simulate_truth(rng, n_runs, t_end, x0, cfg.q, wdot)
    nees = np.full((X.shape[0], n_runs), np.nan)
    for r in range(n_runs):
        f = TargetEKF(cfg)
        for k in range(1, X.shape[0]):
            for j in range(1, 10):
                f.predict_to((k - 1) * 0.05 + j * H200)
            t = k * 0.05
            res = f.update(t, X[k, r, :3] + rng.normal(0, SIG, 3))
            assert res.status in ("pending", "initialised", "updated", "gated"), res
            e = f.estimate()
            if t > 2.0:
                d = e.x - X[k, r]
                d[3] = wrap_angle(d[3])
                L = np.linalg.cholesky(e.P)          # raises if P lost positive definiteness
                nees[k, r] = float(np.sum(np.linalg.solve(L, d) ** 2))
    anees = np.nanmean(nees[41:], axis=1)     # t > 2 s
    lo, hi = chi2.ppf([0.025, 0.975], 7 * n_runs) / n_runs
    inside = np.mean((anees > lo) & (anees < hi))
    assert 6.3 < anees.mean() < 7.7, anees.mean()
    assert inside >= 0.85, (inside, lo, hi)


# ----------------------------------------------------------------------------- behaviour


def _run_circle(f, rng, t0, t1, meas=True):
    """Tick f at 200 Hz over (t0, t1], with a noisy circle measurement every 10th tick."""
    results = []
    for k in range(int(round(t0 / H200)) + 1, int(round(t1 / H200)) + 1):
        t = k * H200
        if meas and k % 10 == 0:
            results.append(f.update(t, circle(t)[0] + rng.normal(0, SIG, 3)))
        else:
            f.predict_to(t)
    return results


def _errors(f):
    e = f.estimate()
    _, xt = circle(f.t)
    return float(np.linalg.norm(e.p_W - xt[:3])), abs(e.v - xt[4]), e


def test_tracks_circle_and_keeps_P_spd(rng):
    f = TargetEKF()
    res = _run_circle(f, rng, 0.0, 10.0)
    assert [r.status for r in res[:2]] == ["pending", "initialised"]
    assert sum(r.status == "gated" for r in res) <= 1
    ep, ev, e = _errors(f)
    assert ep < 0.15 and ev < 0.3                        # ~3-sigma of the steady-state errors
    np.linalg.cholesky(e.P)
    np.testing.assert_allclose(e.P, e.P.T, atol=0)     # exactly symmetric after an update
    with pytest.raises(ValueError):                      # estimates share the filter's arrays
        e.P[0, 0] = 1.0


@pytest.mark.parametrize("outage_s", [0.9, 1.0, 1.5])
def test_recovers_after_outage(rng, outage_s):
    """No measurement for ``outage_s``: shorter than the 1 s timer the filter coasts and takes
    the next one; from 1 s on it resets and re-initialises. Either way, 1 s after the
    measurements resume it is back to within 10 cm and 0.3 m/s (it is at 2-3 cm, 0.01 m/s)."""
    f = TargetEKF()
    _run_circle(f, rng, 0.0, 5.0)
    _run_circle(f, rng, 5.0, 5.0 + outage_s, meas=False)
    res = _run_circle(f, rng, 5.0 + outage_s, 6.0 + outage_s + 0.05)
    if outage_s < f.config.lost_timeout_s:
        assert f.n_resets == 0 and res[0].status == "updated"
    else:
        assert f.n_resets == 1 and "lost target" in f.last_reset_reason
        assert [r.status for r in res[:2]] == ["pending", "initialised"]
    ep, ev, _ = _errors(f)
    assert ep < 0.1 and ev < 0.3


def test_lost_target_timeout_resets():
    f = TargetEKF()
    f.update(0.0, [0.0, 0.0, 0.0])
    f.update(0.05, [0.5, 0.0, 0.0])
    assert f.initialised
    f.predict_to(1.0)
    assert f.initialised
    f.predict_to(1.0501)                                # 1.0001 s after the last accepted measurement
    assert not f.initialised and f.estimate() is None and f.n_resets == 1


def test_gross_outlier_rejected():
    f, twin = TargetEKF(), TargetEKF()
    _run_circle(f, np.random.default_rng(5), 0.0, 5.0)
    _run_circle(twin, np.random.default_rng(5), 0.0, 5.0)
    t = 5.05
    res = f.update(t, circle(t)[0] + np.array([1.0, -1.0, 0.5]))
    assert res.status == "gated" and not res.accepted
    assert "NIS" in res.reason and res.nis > f.gate
    twin.predict_to(t)
    np.testing.assert_array_equal(f.estimate().x, twin.estimate().x)
    np.testing.assert_array_equal(f.estimate().P, twin.estimate().P)
    assert f.update(5.1, circle(5.1)[0]).status == "updated"


def _drive(f, rng_meas, t_end, delay):
    """200 Hz ticks; each 20 Hz measurement delivered ``delay(k)`` seconds after capture."""
    inbox = []
    n = int(round(t_end / H200))
    zs = {k: circle(k * H200)[0] + rng_meas.normal(0, SIG, 3) for k in range(10, n + 1, 10)}
    for k in range(1, n + 1):
        t = k * H200
        if k in zs:
            inbox.append((t + delay(k), t, zs[k]))
        f.predict_to(t)
        for item in sorted((i for i in inbox if i[0] <= t + 1e-12), key=lambda i: i[0]):
            inbox.remove(item)
            f.update(item[1], item[2])
    return f


def test_delayed_measurements_equal_on_time_processing():
    """Measurements arriving 20-120 ms late (so sometimes out of order) give the same
    estimate, after re-running from their capture times, as the same measurements on time.

    Tolerance 1e-9 (not bitwise): the late filter crosses some stretches in one call of
    equal sub-steps where the on-time one ticked, which rounds the step lengths differently.
    """
    d_rng = np.random.default_rng(7)
    delays = {k: float(d_rng.uniform(0.02, 0.12)) for k in range(0, 1201, 10)}
    delays[10] = delays[20] = 0.0   # initialise from the same pair (a late first pair may not be)
    on_time = _drive(TargetEKF(), np.random.default_rng(3), 6.0, lambda k: 0.0)
    late = _drive(TargetEKF(), np.random.default_rng(3), 6.0, lambda k: delays[k])
    # at t = 6 s the late filter has not yet got the last few measurements: compare with a
    # filter that got exactly the same ones, on time
    ref = TargetEKF()
    ref = _drive(ref, np.random.default_rng(3), 6.0, lambda k: 0.0 if k * H200 + delays[k] <= 6.0 + 1e-12 else 99.0)
    a, b = late.estimate(), ref.estimate()
    assert a.t == b.t == 6.0
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-12)
    assert np.linalg.norm(on_time.estimate().p_W - circle(6.0)[0]) < 0.15


def test_single_delayed_measurement_applied_at_capture_time(rng):
    f_on, f_late = TargetEKF(), TargetEKF()
    for f in (f_on, f_late):
        _run_circle(f, np.random.default_rng(11), 0.0, 3.0)
    z = circle(3.05)[0] + rng.normal(0, SIG, 3)
    f_on.predict_to(3.05)
    assert f_on.update(3.05, z).status == "updated"
    f_late.predict_to(3.05)
    for k in range(1, 13):                     # detection takes 60 ms
        t = 3.05 + k * H200
        f_on.predict_to(t)
        f_late.predict_to(t)
    assert f_late.update(3.05, z).status == "updated"
    np.testing.assert_allclose(f_late.estimate().x, f_on.estimate().x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f_late.estimate().P, f_on.estimate().P, rtol=0, atol=1e-14)
    # beyond the 0.5 s buffer: rejected with a reason
    for k in range(1, 179):
        f_late.predict_to(3.11 + k * H200)
    res = f_late.update(3.4, circle(3.4)[0])
    assert res.status == "too_old" and "delay_buffer_s" in res.reason


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_measurement_rejected_with_reason(rng, bad):
    f = TargetEKF()
    _run_circle(f, rng, 0.0, 2.0)
    before = f.estimate()
    res = f.update(2.0, [1.0, bad, 0.0])
    assert res.status == "invalid" and "non-finite measurement: z_W[1]" in res.reason
    res = f.update(bad, [1.0, 2.0, 0.0])
    assert res.status == "invalid" and "t_capture" in res.reason
    res = f.update(2.0, circle(2.0)[0], R=np.diag([1.0, bad, 1.0]))
    assert res.status == "invalid" and "R: non-finite" in res.reason
    res = f.update(2.0, circle(2.0)[0], R=-np.eye(3))
    assert res.status == "invalid" and "positive definite" in res.reason
    np.testing.assert_array_equal(f.estimate().x, before.x)
    with pytest.raises(ValueError, match="non-finite"):
        ekf_update(before.x, before.P, [bad, 0.0, 0.0], np.eye(3))
    with pytest.raises(ValueError, match="non-finite"):
        f.predict_to(bad)


def test_initialisation_from_two_measurements():
    R = np.eye(3) * SIG ** 2
    x0, P0 = init_from_two([0.0, 0.0, 1.0], R, [0.3, 0.4, 1.05], R, 0.05, 0.5)
    np.testing.assert_allclose(x0, [0.3, 0.4, 1.05, math.atan2(0.4, 0.3), 10.0, 0.0, 1.0], atol=1e-12)
    assert P0[4, 4] == pytest.approx(2 * SIG ** 2 / 0.05 ** 2)              # speed from a difference
    assert P0[3, 3] == pytest.approx(2 * SIG ** 2 / 0.5 ** 2)               # heading: sigma / |d|
    assert P0[0, 4] == pytest.approx(0.6 * SIG ** 2 / 0.05)                 # z2 enters both
    np.linalg.cholesky(P0)
    # a standing target: heading unobservable -> uniform-angle variance
    x0, P0 = init_from_two([0.0, 0.0, 0.0], R, [0.01, 0.0, 0.0], R, 0.05, 0.5)
    assert x0[3] == 0.0 and P0[3, 3] == pytest.approx(math.pi ** 2 / 3)
    np.linalg.cholesky(P0)


def test_initialisation_drops_inconsistent_pairs():
    f = TargetEKF()
    assert f.update(0.0, [0.0, 0.0, 0.0]).status == "pending"
    r = f.update(0.05, [5.0, 0.0, 0.0])                        # 100 m/s
    assert r.status == "pending" and "implied speed" in r.reason
    r = f.update(0.7, [5.0, 0.0, 0.0])                         # 0.65 s gap
    assert r.status == "pending" and "init_max_gap_s" in r.reason
    assert f.update(0.75, [5.5, 0.0, 0.0]).status == "initialised"
    assert f.estimate().v == pytest.approx(10.0)


@pytest.mark.parametrize("confirm", [True, False])
def test_a_false_start_is_restarted_by_two_consistent_gated_measurements(confirm):
    # A 5 m/s target along x. The first measurement is a false detection 1 m to the
    # side, the second true: the implied 20 m/s passes the initialisation's 30 m/s check.
    # (restart_gated off: with init_confirm off the start is final, and that rule would
    # restart it after 4 gated ones; tested below)
    f = TargetEKF(from_dict(E.EKFConfig, {"init_confirm": confirm, "restart_gated": 0}))
    truth = lambda t: np.array([5.0 * t, 0.0, 0.5])   # noqa: E731
    assert f.update(0.0, truth(0.0) + [0.0, 1.0, 0.0]).status == "pending"
    assert f.update(0.05, truth(0.05)).status == "initialised"
    statuses = []
    for k in range(2, 8):
        t = 0.05 * k
        f.predict_to(t)
        statuses.append(f.update(t, truth(t)).status)
    if confirm:   # gated once, then the two true ones restart it; from then on it tracks
        assert statuses[:2] == ["gated", "initialised"] and set(statuses[2:]) == {"updated"}
        assert f.n_resets == 1 and "start not confirmed" in f.last_reset_reason
        est = f.estimate()
        np.testing.assert_allclose(est.p_W, truth(0.35), atol=1e-6)
        assert est.v == pytest.approx(5.0, abs=1e-6)
    else:         # the false start gates the true track
        assert "gated" in statuses and f.n_resets == 0


@pytest.mark.parametrize("n", [0, 4])
def test_a_diverged_estimate_is_restarted_after_gated_measurements_in_a_row(n):
    """A platform that stood still with its heading estimated sideways (confirmed by
    updates while it stood) pulls away at 2.4 m/s^2 along +x: the estimate gates it. With
    restart_gated = 4 the filter restarts from the first and the fourth gated measurement
    and then follows (heading forward); with 0 it gates until the lost timeout resets it."""
    f = TargetEKF(from_dict(E.EKFConfig, {"restart_gated": n}))
    R = np.eye(3) * 0.01 ** 2                 # 1 cm: the geometric camera's class
    f.update(0.0, [0.0, 0.0, 0.5], R)
    f.update(0.05, [0.0, 0.05, 0.5], R)       # 5 cm of noise read as 1 m/s sideways
    assert f.estimate().theta == pytest.approx(math.pi / 2)
    truth = lambda t: np.array([0.5 * 2.4 * max(t - 0.6, 0.0) ** 2, 0.0, 0.5])   # noqa: E731
    statuses = []
    for k in range(2, 40):
        t = 0.05 * k
        f.predict_to(t)
        statuses.append(f.update(t, truth(t), R).status)
    first_gated = statuses.index("gated")
    if n:
        assert statuses[first_gated:first_gated + 4] == ["gated"] * 3 + ["initialised"]
        assert f.n_resets == 1 and "4 measurements in a row gated" in f.last_reset_reason
        assert statuses[-10:] == ["updated"] * 10
        est = f.estimate()
        t = 0.05 * 39
        assert math.cos(est.theta) * est.v == pytest.approx(2.4 * (t - 0.6), abs=0.3)   # forward, at speed
        np.testing.assert_allclose(est.p_W, truth(t), atol=0.05)
    else:
        assert statuses.count("gated") >= 15 and "initialised" not in statuses[first_gated:first_gated + 15]


def test_a_confirmed_start_gates_a_later_outlier_as_before():
    f = TargetEKF()
    truth = lambda t: np.array([5.0 * t, 0.0, 0.5])   # noqa: E731
    f.update(0.0, truth(0.0))
    f.update(0.05, truth(0.05))
    f.predict_to(0.1)
    assert f.update(0.1, truth(0.1)).status == "updated"        # confirmed
    for t in (0.15, 0.2):                                      # two consistent outliers: gated, no restart
        f.predict_to(t)
        assert f.update(t, truth(t) + [0.0, 2.0, 0.0]).status == "gated"
    assert f.n_resets == 0


def test_chi2_quantile_matches_scipy():
    for p in (0.5, 0.9, 0.95, 0.99, 0.999, 0.9999):
        assert chi2_3dof_ppf(p) == pytest.approx(chi2.ppf(p, 3), rel=1e-10)
    assert TargetEKF().gate == pytest.approx(16.266, abs=1e-3)


def test_config_validation_and_docs():
    with pytest.raises(ConfigError, match="gate_probability"):
        from_dict(EKFConfig, {"gate_probability": 1.5})
    with pytest.raises(ConfigError, match="meas_sigma_m"):
        from_dict(EKFConfig, {"meas_sigma_m": [0.05, 0.0, 0.05]})
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(EKFConfig, {"q_theta": 1.0})
    with pytest.raises(ConfigError, match="lost_timeout_s"):
        EKFConfig(lost_timeout_s=0.0)
    cfg = from_dict(EKFConfig, {"q_v": 0.5, "rate_hz": 100})
    assert cfg.q == (0.5, 0.02, 1e-4) and cfg.rate_hz == 100.0 and cfg.lost_timeout_s == 1.0
    assert all(f.metadata["doc"] for f in EKFConfig.__dataclass_fields__.values())


def test_frame_motion_noise_is_a_position_random_walk(rng):
    """q_frame adds q_h dt, q_h dt, q_z dt to the position diagonal and nothing else; the
    filter carries it in both backends alike, and a stationary target's position variance
    grows by exactly that between updates."""
    x = np.array([1.0, 2.0, 0.5, 0.7, 3.0, 0.1, 0.0])
    dt, qf = 0.05, (2e-4, 5e-4)
    dQ = process_noise_Q(x, dt, Q_DEF, qf) - process_noise_Q(x, dt, Q_DEF)
    np.testing.assert_allclose(dQ, np.diag([2e-4 * dt, 2e-4 * dt, 5e-4 * dt, 0, 0, 0, 0]), atol=1e-15)
    cfgs = [EKFConfig(q_v=0.0, q_omega=0.0, q_vz=0.0, q_frame=qf, backend=b) for b in ("python", "numba")]
    fs = [TargetEKF(c) for c in cfgs]
    R = np.diag([1e-4, 1e-4, 1e-4])
    for k in range(6):
        z = np.array([0.0, 0.0, 0.5]) + rng.normal(0.0, 0.01, 3)
        for f in fs:
            f.update(0.1 * k, z, R)
    P0 = fs[0].estimate().P
    for f in fs:
        f.predict_to(1.5)
    a, b = fs[0].estimate(), fs[1].estimate()
    np.testing.assert_allclose(a.P, b.P, rtol=1e-10, atol=1e-15)
    assert np.all(np.diag(a.P)[:3] > np.diag(P0)[:3])
    # nothing feeds back from the positions, so over 20 steps the position block differs by q T exactly
    P = np.diag([1e-4, 1e-4, 1e-4, 1e-3, 1e-2, 1e-3, 1e-4])
    xa = xb = x
    Pa = Pb = P
    for _ in range(20):
        xa, Pa = ekf_predict(xa, Pa, dt, Q_DEF, qf)
        xb, Pb = ekf_predict(xb, Pb, dt, Q_DEF)
    np.testing.assert_allclose(Pa - Pb, np.diag([2e-4, 2e-4, 5e-4, 0, 0, 0, 0]) * 20 * dt, atol=1e-15)
