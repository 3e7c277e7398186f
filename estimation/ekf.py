"""Target EKF: a two-wheel (unicycle) model of the landing platform, tracked from tag positions.

State (7,) ``x = [x, y, z, theta, v, omega, v_z]`` in W (ENU): position [m], heading
[rad] of the platform's x axis (wrapped to [-pi, pi)), forward speed [m/s], yaw
rate [rad/s], vertical speed [m/s]. Continuous model with white-noise inputs::

    xdot = [v cos(theta), v sin(theta), v_z, omega, n_v, n_omega, n_vz]

``n_v, n_omega, n_vz`` have intensities (power spectral densities)
``q = (q_v [m^2/s^3], q_omega [rad^2/s^3], q_vz [m^2/s^3])``. The frame the target is
tracked in may itself wander: the closed loop measures the target from the quadrotor's
NAVIGATION position, so the fast jitter of that estimate (``scenes.navigation``) moves
every measured target with it. That is not measurement noise (it is correlated over ~1 s,
far longer than a frame, and the frame it moves is the one the filter's estimate and the
landing live in) but motion of the frame: ``q_frame = (q_h, q_z)`` [m^2/s] adds white
velocity noise on x, y and z, a random walk of the position states on top of the
platform's own motion (0 by default: a fixed frame). The measurement is
the tag position ``z = [x, y, z] + noise`` (from :mod:`alight.estimation.chain`),
``H = [I3 0]``.

Discretisation (:func:`transition`)
    The mean is integrated *exactly* over ``dt`` for constant v, omega, v_z (the
    noise is zero-mean): an arc of a circle, with the omega -> 0 limit handled by
    series for the arc coefficients (no 0/0). Because the map is the exact flow,
    ``f(f(x, a), b) == f(x, a + b)``. ``F`` is its analytic Jacobian (derived in
    :func:`transition`).

Process noise (:func:`process_noise_Q`)
    Van Loan discretisation of the continuous intensities through the model
    linearised at the start of the step, ``Q = int_0^dt e^{A s} L Qc L^T e^{A^T s} ds``.
    ``A`` is nilpotent (omega -> theta -> position, A^3 = 0), so the integral is a
    closed-form polynomial in ``dt`` (integrated Wiener-process moments), not a
    first-order ``L Qc L^T dt``. Tested against ``scipy.linalg.expm`` Van Loan.

Update (:func:`ekf_update`)
    Joseph form ``P = (I-KH) P (I-KH)^T + K R K^T``, exactly symmetric; optional
    Mahalanobis gate on the normalised innovation squared (NIS), chi-square with 3
    degrees of freedom. The innovation is a position difference, so it needs no
    wrapping; theta is wrapped after every predict and update.

One implementation (:mod:`alight.estimation.kernels`)
    Every formula above and the filter's bookkeeping are written once, as kernels
    over flat buffers that exploit the sparsity of ``F`` and ``H``. The pure functions
    of this module (:func:`transition`, :func:`process_noise_Q`, :func:`ekf_predict`,
    :func:`ekf_update`) call those kernels (interpreted) and build numpy arrays from
    them; :class:`TargetEKF` runs them on its state.

Filter (:class:`TargetEKF`)
    Predicts on a fixed grid of at most ``1 / rate_hz`` (200 Hz) and updates when a
    measurement arrives. Delayed measurements (captured at ``t_capture`` before
    the filter time, because detection takes time) are handled by *re-running*:
    the filter keeps the states and covariances after each of its steps, plus the
    measurements, for ``delay_buffer_s``; a late measurement rewinds to the last
    stored state at or before ``t_capture``, predicts to it, updates, and then
    replays every later step and measurement (re-gating them). The result equals,
    to rounding, what the filter would have given had the measurement arrived on
    time. It initialises from two measurements, resets after ``lost_timeout_s``
    without an accepted measurement, and keeps P symmetric positive definite. A start
    is tentative until its first accepted update (``init_confirm``): two gated
    measurements before that, consistent with each other (the initialisation's gap
    and speed checks), mean the start was wrong (a false detection among its two) and
    restart it from them, instead of gating the true track until the lost timeout.
    A confirmed filter restarts the same way after ``restart_gated`` gated measurements
    in a row (from the first and the last of them): while a platform stands still its
    heading is unobservable and drifts with the yaw-rate noise, and when it pulls away
    again the estimate's direction is wrong and every measurement is gated.
    :meth:`TargetEKF.estimate_at` reads the buffered history at a past time (e.g. a
    delayed measurement's posterior at its capture time). :meth:`TargetEKF.predict_to`
    only queues its time; the queued steps run, exactly as if each had run at once,
    at the next update or read, or when 64 are queued (one kernel call for many
    steps: a Python-to-numba call costs more than a compiled step).

Backends (``EKFConfig.backend``)
    The same kernels, run two ways, with the same results to rounding (1e-12,
    tests/estimation/test_kernels.py):

    * ``"python"`` (the default): interpreted by CPython on lists of floats. Nothing
      to import or compile (what the closed loop uses): ~13 us per 200 Hz tick
      (predict_to every tick, update at 20 Hz; bench/bench_ekf.py), ~390x real time;
    * ``"numba"``: compiled by numba (:mod:`alight.estimation.compiled`) on numpy
      arrays, for long batch runs and benchmarks: ~0.5 us per tick, ~10,000x real
      time, after a one-off compile of ~8 s per machine (cached on disk; a fresh
      process loads it in ~0.5 s). Falls back to ``"python"`` with a warning when
      numba cannot be imported.

filterpy
    :class:`FilterpyTargetEKF` is the same filter on top of
    ``filterpy.kalman.ExtendedKalmanFilter`` (its linear ``predict_x`` replaced by
    the nonlinear model). It is built on first access (PEP 562 module
    ``__getattr__``) so that importing this module does not import filterpy, scipy
    and matplotlib (about 1 s). This module is filterpy's only adapter.
"""

from __future__ import annotations

import array
import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..config import configclass, param
from ..frames import wrap_angle
from . import kernels as kn

__all__ = [
    "N_X",
    "H",
    "EKFConfig",
    "TargetEstimate",
    "UpdateInfo",
    "UpdateResult",
    "transition",
    "f_unicycle",
    "jacobian_F",
    "continuous_jacobian_A",
    "process_noise_Q",
    "ekf_predict",
    "ekf_update",
    "init_from_two",
    "chi2_3dof_ppf",
    "TargetEKF",
    "FilterpyTargetEKF",
]

N_X = 7
#: Measurement Jacobian: the tag position is the state's position.
H = np.hstack([np.eye(3), np.zeros((3, 4))])
H.setflags(write=False)
_I7 = np.eye(N_X)
_I7.setflags(write=False)


# --------------------------------------------------------------------------- config


@configclass
class EKFConfig:
    """Target EKF settings. Numbers below say where they came from.

    The authors' 9-state filter used a per-step process noise
    diag(1.01, 1, 1, 1e-4, 0.08, 0.01, 1e-7, ...), with noise injected directly on
    position. It is not transferable to this 7-state model with continuous
    intensities (a per-step value depends on the step), so the intensities below
    are chosen for a car-like platform (see each field) and checked by the NEES
    tests and the 10 m/s circle benchmark; every one is overridable.
    """

    rate_hz: float = param(200.0, gt=0.0, le=10_000.0,
                           doc="[Hz] predict rate: the 200 Hz estimator loop of the brief/paper")
    q_v: float = param(1.0, ge=0.0, le=1e4,
                       doc="[m^2/s^3] forward-acceleration intensity: velocity random walk of "
                           "sqrt(1.0 * 1 s) = 1 m/s per second, for a road vehicle that brakes and "
                           "speeds up (stop-and-go traffic: 2.4 m/s^2 at 6 m/s); 0.1 (the earlier "
                           "default, near the authors' 0.08 on v) let the speed lag 0.3 m/s behind "
                           "such a platform, enough to lose the tag (stop-and-go at 6 m/s, geometric: "
                           "13/20 landed against 20/20), while the speed RMSE on constant-speed "
                           "platforms rose only 0.09 -> 0.10 m/s (the 0.2 m/s target's bound; "
                           "bench/RESULTS.md)")
    q_omega: float = param(0.02, ge=0.0, le=1e4,
                           doc="[rad^2/s^3] yaw-acceleration intensity: yaw-rate random walk of "
                               "0.14 rad/s per second (the authors used 0.01 on omega); 0.05 tracks turn "
                               "entries faster but raised the cross-track RMSE on the 10 m/s, 20 m circle "
                               "from 3.2 to 3.5 cm")
    q_vz: float = param(1e-4, ge=0.0, le=1e4,
                        doc="[m^2/s^3] vertical-acceleration intensity: a ground platform keeps its "
                            "height, so small (1 cm/s per second of vertical-speed random walk)")
    q_frame: tuple[float, float] = param((0.0, 0.0), ge=0.0, le=1e4,
                                         doc="[m^2/s] frame-motion intensities (horizontal x, y; vertical z): "
                                             "white velocity noise on the position states, for a target "
                                             "tracked in a frame that itself wanders (the navigation frame, "
                                             "whose fast position jitter moves every measured target with it; "
                                             "module doc). 0: a fixed frame. The closed loop adds its "
                                             "navigation preset's (estimation.measurement.OwnStateNoise.frame_q)")
    meas_sigma_m: tuple[float, float, float] = param((0.05, 0.05, 0.05), gt=0.0, le=100.0,
                                                     doc="[m] default per-axis std of the tag position "
                                                         "in W (x, y, z) when update() gets no R: "
                                                         "the 5 cm detector noise of the benchmark")
    gate_enabled: bool = param(True, doc="reject measurements whose NIS exceeds the chi-square gate")
    gate_probability: float = param(0.999, ge=0.5, lt=1.0,
                                    doc="chi-square (3 dof) gate probability: 0.999 -> NIS <= 16.27; "
                                        "a correct measurement is rejected once in 1000 (50 s at 20 Hz)")
    lost_timeout_s: float = param(1.0, gt=0.0, le=60.0,
                                  doc="[s] reset after this long without an accepted measurement: "
                                      "the authors' 1 s target-lost timer")
    delay_buffer_s: float = param(0.5, ge=0.0, le=10.0,
                                  doc="[s] how far back a delayed measurement can still be applied at "
                                      "its capture time (detector latency is tens of ms)")
    init_max_gap_s: float = param(0.5, gt=0.0, le=10.0,
                                  doc="[s] the two initialising measurements must be at most this far "
                                      "apart (10 frames at 20 Hz), else the older one is dropped")
    init_max_speed_mps: float = param(30.0, gt=0.0, le=1000.0,
                                      doc="[m/s] implied speed above which two initialising (or, for a "
                                          "tentative start, two gated) measurements are taken as inconsistent "
                                          "(the airframe's 22 m/s top speed plus margin; a platform near 30 m/s, "
                                          "which outruns the airframe anyway, can fail this check)")
    init_sigma_omega: float = param(0.5, gt=0.0, le=100.0,
                                    doc="[rad/s] initial yaw-rate std (omega starts at 0): a 20 m radius "
                                        "turn at 10 m/s")
    init_confirm: bool = param(True, doc="a start is tentative until its first accepted update: two mutually "
                                        "consistent gated measurements before it restart the filter from them "
                                        "(module doc); False: the start is final")
    restart_gated: int = param(4, ge=0, le=1000,
                               doc="this many gated measurements in a row, the first and last consistent "
                                   "with each other (the initialisation's checks), restart a confirmed "
                                   "filter from those two instead of gating the track until the lost "
                                   "timeout (module doc: a stopped platform's heading is unobservable, "
                                   "and the estimate that drifted while it stood gates it as it pulls "
                                   "away); 0: never (before 2026-12-22)")
    backend: str = param("python", choices=("python", "numba"),
                         doc="how the filter's kernels (estimation.kernels) run: 'python', the default, "
                             "interpreted (no numba import, no compile; ~13 us per 200 Hz tick); "
                             "'numba' compiled (~0.5 us per tick after a ~8 s first compile, cached "
                             "on disk; falls back to 'python' with a warning when numba cannot be "
                             "imported). Same results to rounding")

    @property
    def q(self) -> tuple[float, float, float]:
        """(q_v, q_omega, q_vz), the ``q`` argument of :func:`ekf_predict`."""
        return (self.q_v, self.q_omega, self.q_vz)

    @property
    def R(self) -> np.ndarray:
        """Default measurement covariance (3, 3) [m^2]."""
        return np.diag(np.square(self.meas_sigma_m))


# --------------------------------------------------------------------------- outputs


@dataclass(frozen=True, eq=False)
class TargetEstimate:
    """Estimator output at time ``t`` [s] (stage output).

    p_W (3,) [m] platform position in W; theta [rad] heading in W; v [m/s] forward
    speed; omega [rad/s] yaw rate; v_z [m/s]; P (7, 7) state covariance in the
    state order ``[x, y, z, theta, v, omega, v_z]``.
    """

    t: float
    p_W: np.ndarray
    theta: float
    v: float
    omega: float
    v_z: float
    P: np.ndarray

    @property
    def v_W(self) -> np.ndarray:
        """Platform velocity (3,) [m/s] in W."""
        return np.array([self.v * math.cos(self.theta), self.v * math.sin(self.theta), self.v_z])

    @property
    def x(self) -> np.ndarray:
        """The state vector (7,)."""
        return np.array([*self.p_W, self.theta, self.v, self.omega, self.v_z])


@dataclass(frozen=True, eq=False)
class UpdateInfo:
    """What :func:`ekf_update` did: innovation y (3,) [m], its covariance S (3, 3)
    [m^2], NIS ``y^T S^-1 y``, whether it was applied and, if not, why."""

    accepted: bool
    nis: float
    y: np.ndarray
    S: np.ndarray
    reason: str = ""


@dataclass(frozen=True)
class UpdateResult:
    """What :meth:`TargetEKF.update` did with one measurement.

    ``status`` is one of ``updated`` (applied), ``pending`` (kept to initialise),
    ``initialised`` (the filter started from it), ``gated`` (outlier),
    ``too_old`` (captured before the buffered history) or ``invalid`` (non-finite
    or malformed); ``reason`` says why in words; ``nis`` is set when it was gated
    or applied.
    """

    status: str
    reason: str
    t_capture: float
    nis: float | None = None

    @property
    def accepted(self) -> bool:
        return self.status in ("updated", "pending", "initialised")


# Frozen dataclasses pay ~0.3 us per field in __init__ (object.__setattr__); the filter
# builds these at 200 Hz, so it fills the instance dict directly (same object, same fields).
_new = object.__new__


def _estimate(t: float, p_W: np.ndarray, theta: float, v: float, omega: float, v_z: float,
              P: np.ndarray) -> TargetEstimate:
    e = _new(TargetEstimate)
    d = e.__dict__
    d["t"], d["p_W"], d["theta"], d["v"], d["omega"], d["v_z"], d["P"] = t, p_W, theta, v, omega, v_z, P
    return e


def _result(status: str, reason: str, t_capture: float, nis: float | None = None) -> UpdateResult:
    r = _new(UpdateResult)
    d = r.__dict__
    d["status"], d["reason"], d["t_capture"], d["nis"] = status, reason, t_capture, nis
    return r


# --------------------------------------------------------------------------- model
# The formulas are the kernels' (estimation.kernels); these build numpy arrays from them.


def _floats(a, n: int) -> list:
    """``a`` (n entries) as a list of Python floats (what the interpreted kernels run on)."""
    v = np.asarray(a, dtype=float).ravel().tolist()
    if len(v) != n:
        raise ValueError(f"expected {n} entries, got shape {np.shape(a)}")
    return v


def transition(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact mean propagation over ``dt`` [s] and its Jacobian.

    x (7,) state; returns (x_next (7,), F (7, 7)) with ``F = d x_next / d x``.

    With a = omega dt, s1(a) = sin(a)/a and c1(a) = (1 - cos a)/a (series below
    |a| = 0.1, ``kernels.arc_terms``), the arc of constant speed and yaw rate gives::

        x+ = x + v * A,  A = [sin(theta + a) - sin(theta)] / omega = dt (c s1(a) - s c1(a))
        y+ = y + v * B,  B = [cos(theta) - cos(theta + a)] / omega = dt (s s1(a) + c c1(a))
        z+ = z + v_z dt,   theta+ = theta + a,   v, omega, v_z unchanged

    (c, s = cos, sin theta; expand sin/cos(theta + a)). Jacobian::

        dA/dtheta = -B and dB/dtheta = A:  d x+/d theta = -v B,   d y+/d theta = v A
        d x+/d v = A,  d y+/d v = B
        d x+/d omega = v dt^2 (c s1'(a) - s c1'(a)),  d y+/d omega = v dt^2 (s s1'(a) + c c1'(a))
        d z+/d v_z = dt,   d theta+/d omega = dt,   identity on the diagonal.

    (``kernels.mean_step`` computes x+ and these entries.)
    """
    s = _floats(x, N_X)
    F = _I7.copy()
    _, _, _, F[0, 3], F[0, 4], F[0, 5], F[1, 3], F[1, 4], F[1, 5] = kn.mean_step(s, 0, dt)
    F[2, 6] = F[3, 5] = dt
    return np.array(s), F


def f_unicycle(x: np.ndarray, dt: float) -> np.ndarray:
    """Exact mean propagation (7,) over ``dt`` [s] (see :func:`transition`)."""
    return transition(x, dt)[0]


def jacobian_F(x: np.ndarray, dt: float) -> np.ndarray:
    """Jacobian (7, 7) of :func:`f_unicycle` with respect to the state x (7,)."""
    return transition(x, dt)[1]


def continuous_jacobian_A(x: np.ndarray) -> np.ndarray:
    """Jacobian (7, 7) of the continuous model ``xdot = f_c(x)`` (for Van Loan checks)."""
    th, v = float(x[3]), float(x[4])
    A = np.zeros((N_X, N_X))
    A[0, 3], A[0, 4] = -v * math.sin(th), math.cos(th)
    A[1, 3], A[1, 4] = v * math.cos(th), math.sin(th)
    A[2, 6] = 1.0
    A[3, 5] = 1.0
    return A


def process_noise_Q(x: np.ndarray, dt: float, q, q_frame=(0.0, 0.0)) -> np.ndarray:
    """Discrete process noise (7, 7) over ``dt`` [s] from intensities ``q`` (3,) and the
    frame-motion intensities ``q_frame`` (2,).

    Van Loan for the model linearised at x (module doc). The three noise channels
    are independent, so Q is a sum; with c, s = cos, sin theta and W a Wiener
    process of intensity q, the moments of W, I1 = int W, I2 = int I1 are
    ``E[W^2] = q dt, E[I1 W] = q dt^2/2, E[I1^2] = q dt^3/3, E[I2 W] = q dt^3/6,
    E[I2 I1] = q dt^4/8, E[I2^2] = q dt^5/20``:

    * n_v: v = W, along-track position (c, s) * I1;
    * n_omega: omega = W, theta = I1, cross-track position v (-s, c) * I2;
    * n_vz: v_z = W, z = I1;
    * frame motion (``q_frame`` = (q_h, q_z) [m^2/s]): white velocity on x, y (q_h) and
      z (q_z) directly, ``q_h dt`` and ``q_z dt`` on the position diagonal (nothing else
      depends on the positions, so the Van Loan integral is just that).

    (``kernels.add_process_noise`` adds these entries.)
    """
    qv, qw, qz = (float(e) for e in q)
    qfh, qfz = (float(e) for e in q_frame)
    th, v = float(x[3]), float(x[4])
    Q = [0.0] * (N_X * N_X)
    kn.add_process_noise(Q, 0, math.cos(th), math.sin(th), v, float(dt), qv, qw, qz, qfh, qfz)
    return np.array(Q).reshape(N_X, N_X)


def ekf_predict(x: np.ndarray, P: np.ndarray, dt: float, q, q_frame=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """One EKF prediction over ``dt`` [s] >= 0.

    x (7,) state, P (7, 7) covariance, q (3,) noise intensities, q_frame (2,) the
    frame-motion intensities (module doc).
    Returns new arrays (x (7,), P (7, 7)) with ``P = F P F^T + Q`` (not symmetrised:
    symmetric to rounding, and every update symmetrises).
    """
    if not (dt >= 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt: must be finite and >= 0, got {dt!r}")
    s = _floats(x, N_X) + _floats(P, N_X * N_X)
    qv, qw, qz = (float(e) for e in q)
    qfh, qfz = (float(e) for e in q_frame)
    kn.predict_block(s, 0, float(dt), qv, qw, qz, qfh, qfz)
    return np.array(s[:N_X]), np.array(s[N_X:]).reshape(N_X, N_X)


def _gated_reason(nis: float, gate: float) -> str:
    return f"gated: NIS {nis:.4g} > {gate:.4g} (chi-square, 3 dof)"


def ekf_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray,
               gate: float | None = None) -> tuple[np.ndarray, np.ndarray, UpdateInfo]:
    """EKF update with a position measurement.

    x (7,), P (7, 7); z (3,) [m] measured position in W; R (3, 3) [m^2] its
    covariance; ``gate``: NIS threshold (None: no gating). Returns (x, P, info);
    when gated out, x and P are returned unchanged and ``info.accepted`` is False.
    Raises ValueError for non-finite z or R (naming the entry) and for an innovation
    covariance that is not positive definite.
    """
    z = np.asarray(z, dtype=float)
    if z.shape != (3,):
        raise ValueError(f"z: expected shape (3,), got {z.shape}")
    zl = z.tolist()  # math.isfinite on floats: ~6x cheaper than np.isfinite at this size
    if not all(map(math.isfinite, zl)):
        raise ValueError(f"z: non-finite measurement {zl}")
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not all(map(math.isfinite, R.ravel().tolist())):
        raise ValueError(f"R: expected a finite (3, 3) covariance, got {R.tolist()}")
    x, P = np.asarray(x, dtype=float), np.asarray(P, dtype=float)
    s = _floats(x, N_X) + _floats(P, N_X * N_X) + zl + R.ravel().tolist() + [0.0] * (kn.BLOCK - kn.W_AT)
    code, nis = kn.update_block(s, 0, math.inf if gate is None else float(gate))
    if code == kn.BAD_S:
        raise ValueError("S: innovation covariance is not positive definite")
    y, S = z - x[:3], P[:3, :3] + R          # H = [I3 0]: the innovation needs no wrapping
    if code == kn.GATED:
        return x, P, UpdateInfo(False, nis, y, S, _gated_reason(nis, gate))
    return np.array(s[:N_X]), np.array(s[N_X:kn.N_XP]).reshape(N_X, N_X), UpdateInfo(True, nis, y, S)


def init_from_two(z1: np.ndarray, R1: np.ndarray, z2: np.ndarray, R2: np.ndarray, dt: float,
                  sigma_omega: float) -> tuple[np.ndarray, np.ndarray]:
    """Initial state and covariance at the time of z2 from two positions ``dt`` [s] apart.

    z1, z2 (3,) [m] in W with covariances R1, R2 (3, 3). Position from z2; heading
    and speed from the horizontal difference d = z2 - z1, ``v_z = d_z / dt``; omega 0
    with std ``sigma_omega`` [rad/s]. P0 is the first-order propagation
    ``J blockdiag(R1, R2) J^T`` (keeping the correlation of position and velocity).
    When the displacement is within 3 std of its noise the heading is unobservable:
    it is set to 0 with the variance of a uniform angle, pi^2 / 3.
    """
    z1 = np.asarray(z1, dtype=float)
    z2 = np.asarray(z2, dtype=float)
    d = z2 - z1
    rho = math.hypot(d[0], d[1])
    J = np.zeros((N_X, 6))
    J[0:3, 3:6] = np.eye(3)
    Rd = np.asarray(R1) + np.asarray(R2)
    heading_ok = rho > 3.0 * math.sqrt(max(Rd[0, 0], Rd[1, 1]))
    theta = math.atan2(d[1], d[0]) if heading_ok else 0.0
    if heading_ok:
        g = np.array([-d[1], d[0], 0.0]) / (rho * rho)   # d theta / d d
        J[3, 0:3], J[3, 3:6] = -g, g
    if rho > 0.0:
        g = np.array([d[0], d[1], 0.0]) / (rho * dt)     # d v / d d
        J[4, 0:3], J[4, 3:6] = -g, g
    J[6, 2], J[6, 5] = -1.0 / dt, 1.0 / dt
    Rb = np.zeros((6, 6))
    Rb[:3, :3], Rb[3:, 3:] = R1, R2
    P0 = J @ Rb @ J.T
    if not heading_ok:
        P0[3, 3] = math.pi ** 2 / 3.0
    P0[5, 5] = sigma_omega ** 2
    if rho == 0.0:
        P0[4, 4] = float(Rd[0, 0] + Rd[1, 1]) / dt ** 2
    x0 = np.array([z2[0], z2[1], z2[2], theta, rho / dt, 0.0, d[2] / dt])
    return x0, 0.5 * (P0 + P0.T)


def chi2_3dof_ppf(p: float) -> float:
    """Quantile of the chi-square distribution with 3 degrees of freedom.

    Closed-form CDF ``erf(sqrt(x/2)) - sqrt(2x/pi) exp(-x/2)`` inverted by bisection
    (to 1e-12), so the filter needs no scipy. ``p`` in (0, 1).
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"p: must be in (0, 1), got {p!r}")

    def cdf(x):
        return math.erf(math.sqrt(x / 2.0)) - math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)

    lo, hi = 0.0, 1.0
    while cdf(hi) < p:
        hi *= 2.0
    while hi - lo > 1e-12 * max(1.0, hi):
        mid = 0.5 * (lo + hi)
        if cdf(mid) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)



# --------------------------------------------------------------------------- filter


@functools.lru_cache(maxsize=None)   # per process: numba imported once, the fallback warned once
def _kernel_set(backend: str) -> kn.KernelSet:
    """The kernels for ``EKFConfig.backend``: compiled for "numba" when numba imports, else interpreted."""
    if backend == "numba":
        try:
            from .compiled import numba_kernels

            return numba_kernels()
        except Exception as e:  # ImportError, or numba failing to initialise
            warnings.warn(f"EKFConfig.backend = 'numba' but numba is unavailable ({type(e).__name__}: {e}); "
                          "using the 'python' backend", RuntimeWarning, stacklevel=4)
    return kn.PYTHON


class _Meas:
    __slots__ = ("t", "z", "R")

    def __init__(self, t, z, R):
        self.t, self.z, self.R = t, z, R


_INF = math.inf
_FLUSH_AT = kn.FLUSH_AT
_LOWEST = -1.7976931348623157e308   # the earliest time predict_to accepts (rejects -inf)
_KERNEL_ATTRS = ("_ks", "_run_ticks", "_measure", "_vec")   # not pickled: found again from the config


class TargetEKF:
    """Stateful target estimator (module doc) on the kernels of ``config.backend``.

    Call :meth:`predict_to` at the control rate and :meth:`update` whenever a
    detection arrives (with its capture time); read :meth:`estimate`.
    ``n_resets`` and ``last_reset_reason`` report resets (lost target or :meth:`reset`).
    The state lives in the kernels' buffers (``kernels`` module doc): ``_cur``,
    ``_ring`` (grown here when full), ``_meta``, and ``_ticks``, the queued times.
    """

    def __init__(self, config: EKFConfig = EKFConfig()):
        self.config = config
        ks = _kernel_set(config.backend)
        self._bind(ks)
        self._R = config.R
        self._Rk = ks.vec(np.ascontiguousarray(self._R, dtype=np.float64).reshape(9))
        self._gate = chi2_3dof_ppf(config.gate_probability) if config.gate_enabled else None
        cur = ks.vector(kn.CUR_LEN)
        cur[kn.T] = cur[kn.TACC] = cur[kn.LOST_T] = cur[kn.LOST_TACC] = math.nan
        cur[kn.H] = 1.0 / config.rate_hz
        cur[kn.QV], cur[kn.QW], cur[kn.QZ] = config.q
        cur[kn.QFH], cur[kn.QFZ] = config.q_frame
        cur[kn.GATE] = _INF if self._gate is None else self._gate
        cur[kn.LOST] = config.lost_timeout_s
        cur[kn.DELAY] = config.delay_buffer_s
        self._cur = cur
        self._ring = ks.vector(kn.ring_rows(config.delay_buffer_s, config.rate_hz) * kn.ROW_LEN)
        self._meta = ks.index(3)
        self._ticks = array.array("d")   # queued predict_to times, not yet run
        self._tq = _LOWEST                # newest queued time: the filter time once they have run
        self._pending: _Meas | None = None
        self._tentative = False             # started, no accepted update yet (init_confirm)
        self._challenger: _Meas | None = None   # a gated measurement while tentative
        self._gated_run: list[_Meas] = []       # gated measurements in a row (restart_gated)
        self._resets_seen = 0
        self._last_reason: str | None = None

    def _bind(self, ks: kn.KernelSet) -> None:
        self._ks = ks
        self._run_ticks, self._measure, self._vec = ks.run_ticks, ks.measure, ks.vec

    def __getstate__(self):
        # copy.deepcopy / pickle: the buffers and queue, not the kernels (numba dispatchers)
        return {k: v for k, v in self.__dict__.items() if k not in _KERNEL_ATTRS}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind(_kernel_set(self.config.backend))

    # ---------------------------------------------------------------- queries
    @property
    def backend(self) -> str:
        """The backend in use: "python" or "numba" (module doc)."""
        return self._ks.name

    @property
    def t(self) -> float | None:
        """Filter time [s] (None before the first call)."""
        return self._tq if (self._ticks or not math.isnan(self._cur[kn.T])) else None

    @property
    def initialised(self) -> bool:
        self._flush()
        return self._cur[kn.INIT] != 0.0

    @property
    def gate(self) -> float | None:
        """NIS threshold in use (None: gating off)."""
        return self._gate

    @property
    def n_resets(self) -> int:
        """Resets so far (lost target and :meth:`reset`)."""
        self._flush()
        return int(self._meta[kn.RESETS])

    @property
    def last_reset_reason(self) -> str | None:
        self._flush()
        return self._last_reason

    def estimate(self) -> TargetEstimate | None:
        """The current estimate (new read-only arrays), or None while not initialised."""
        if self._ticks:
            self._flush()
        cur = self._cur
        if cur[kn.INIT] == 0.0:
            return None
        return self._estimate_from(self._tq, cur[0:kn.N_XP])

    def estimate_at(self, t: float) -> TargetEstimate | None:
        """Estimate at a past time ``t`` [s] given every measurement applied so far.

        The last buffered state at or before ``t``, predicted to ``t`` (not recorded):
        after a delayed measurement captured at ``t`` has been applied, this is its
        posterior at the capture time. None when not initialised or ``t`` is outside
        the buffered history ``[oldest, filter time]`` (``delay_buffer_s``).
        """
        self._flush()
        t = float(t)
        out = self._ks.vector(kn.N_XP)
        if self._ks.state_at(self._cur, self._ring, self._meta, t, out) != kn.OK:
            return None
        return self._estimate_from(t, out)

    @staticmethod
    def _estimate_from(t: float, xP) -> TargetEstimate:
        """The estimate at t from ``xP`` (56,) = [x, P] (list or array; copied)."""
        st = np.array(xP, dtype=np.float64)
        st.setflags(write=False)
        t3, v, w, vz = st[3:N_X].tolist()
        return _estimate(t, st[:3], t3, v, w, vz, st[N_X:].reshape(N_X, N_X))

    # ---------------------------------------------------------------- control
    def reset(self, reason: str = "reset requested") -> None:
        """Forget the state; the next two measurements initialise again."""
        self._flush()
        cur, meta = self._cur, self._meta
        cur[kn.INIT] = 0.0
        cur[kn.TACC] = math.nan
        meta[kn.HEAD] = meta[kn.COUNT] = 0
        meta[kn.RESETS] += 1
        self._resets_seen = int(meta[kn.RESETS])
        self._pending = None
        self._tentative, self._challenger = False, None
        self._gated_run = []
        self._last_reason = reason

    def predict_to(self, t: float) -> None:
        """Advance the filter to time ``t`` [s] in steps of at most ``1 / rate_hz``.

        Raises ValueError for a non-finite ``t`` or one before the filter time.
        Resets (lost target) when ``t`` is more than ``lost_timeout_s`` after the
        last accepted measurement. The steps run at the next read or update (module doc).
        """
        t = float(t)
        if not (self._tq <= t < _INF):
            self._bad_time(t)
        self._tq = t
        ticks = self._ticks
        ticks.append(t)
        if len(ticks) >= _FLUSH_AT:
            self._flush()

    def update(self, t_capture: float, z_W: np.ndarray, R: np.ndarray | None = None) -> UpdateResult:
        """Use the tag position ``z_W`` (3,) [m] in W captured at ``t_capture`` [s].

        ``R`` (3, 3) [m^2]: its covariance (default from the config). A capture time
        after the filter time predicts forward first; one before it is applied at
        its capture time by re-running the buffered steps (module doc). Never
        raises for bad data: the result says what was done and why.
        """
        try:
            tc = float(t_capture)
        except (TypeError, ValueError):
            return _result("invalid", f"t_capture: not a number ({t_capture!r})", math.nan)
        if not -_INF < tc < _INF:
            return _result("invalid", f"t_capture: non-finite time {tc!r}", tc)
        try:
            z = np.array(z_W, dtype=np.float64)
        except (TypeError, ValueError):
            return _result("invalid", "z_W: not a numeric array", tc)
        if z.shape != (3,):
            return _result("invalid", f"z_W: expected shape (3,), got {z.shape}", tc)
        if R is None:
            R, Rk = self._R, self._Rk
        else:
            R = np.array(R, dtype=np.float64)
            bad = self._bad_R(R)
            if bad:
                return _result("invalid", f"R: {bad}", tc)
            Rk = self._vec(R.reshape(9))
        if tc > self._tq:
            self._tq = tc
            self._ticks.append(tc)
        zk = self._vec(z)
        code, nis, k = self._measure(self._cur, self._ring, self._meta, self._ticks, tc, zk, Rk)
        if code == kn.OK:                 # the 20 Hz path: every tick ran, no reset, applied
            del self._ticks[:]
            self._tentative = False
            if self._gated_run:
                self._gated_run = []
            return _result("updated", "applied", tc, nis)
        return self._update_slow(code, nis, k, _Meas(tc, z, R), zk, Rk)

    # ---------------------------------------------------------------- internals
    def _update_slow(self, code: int, nis: float, k: int, m: _Meas, zk, Rk) -> UpdateResult:
        tc = m.t
        if code == kn.INVALID_Z:
            return _result("invalid", f"non-finite measurement: z_W[{k}] = {m.z[k]!r}", tc)
        while True:
            if k:
                del self._ticks[:k]
            if code != kn.FULL:
                break
            self._grow()
            code, nis, k = self._measure(self._cur, self._ring, self._meta, self._ticks, tc, zk, Rk)
        self._note_resets()
        code &= ~kn.RESET_FLAG
        if code == kn.OK:
            self._tentative, self._gated_run = False, []
            return _result("updated", "applied", tc, nis)
        if code == kn.NOT_INIT:
            return self._init_step(m)
        if code == kn.GATED:
            if self._tentative and self.config.init_confirm:
                return self._challenge(m, nis)
            if self.config.restart_gated:
                return self._gated_in_a_row(m, nis)
            return _result("gated", _gated_reason(nis, self._gate), tc, nis)
        if code == kn.TOO_OLD:
            t0 = float(self._ring[int(self._meta[kn.HEAD]) * kn.ROW_LEN])
            return _result("too_old", f"captured at t={tc!r} s, before the oldest buffered state "
                           f"(t={t0!r} s; delay_buffer_s = {self.config.delay_buffer_s} s, "
                           "or before initialisation)", tc)
        raise ValueError("S: innovation covariance is not positive definite")

    @staticmethod
    def _bad_R(R: np.ndarray) -> str:
        if R.shape != (3, 3):
            return f"expected shape (3, 3), got {R.shape}"
        if not np.isfinite(R).all():
            return "non-finite entries"
        if not np.allclose(R, R.T, rtol=1e-9, atol=1e-15):
            return "not symmetric"
        try:
            np.linalg.cholesky(R)
        except np.linalg.LinAlgError:
            return "not positive definite"
        return ""

    def _bad_time(self, t: float) -> None:
        if not math.isfinite(t):
            raise ValueError(f"t: non-finite time {t!r}")
        raise ValueError(f"t={t!r} s is before the filter time {self._tq!r} s; the filter does not "
                         "go back (pass delayed measurements to update(t_capture, ...))")

    def _flush(self) -> None:
        """Run the queued predict_to times (one kernel call unless the ring must grow)."""
        ticks = self._ticks
        if not ticks:
            return
        k = 0
        while True:
            code, k = self._run_ticks(self._cur, self._ring, self._meta, ticks, k)
            if code != kn.FULL:
                break
            self._grow()
        del ticks[:]
        self._note_resets()

    def _note_resets(self) -> None:
        """Word the reason of a lost-target reset done in the kernels."""
        n = int(self._meta[kn.RESETS])
        if n != self._resets_seen:
            self._resets_seen = n
            self._tentative, self._challenger = False, None
            t, t_acc = float(self._cur[kn.LOST_T]), float(self._cur[kn.LOST_TACC])
            self._last_reason = (f"lost target: no accepted measurement for {t - t_acc:.3f} s "
                                 f"(> lost_timeout_s = {self.config.lost_timeout_s} s) at t={t!r} s")

    def _grow(self) -> None:
        """Double the ring, its rows in use unwrapped to the front."""
        L, meta, ring = kn.ROW_LEN, self._meta, self._ring
        n, head, count = len(ring) // L, int(meta[kn.HEAD]), int(meta[kn.COUNT])
        first = min(count, n - head)         # rows head .. n-1, then 0 .. count-first-1
        new = self._ks.vector(2 * len(ring))
        new[:first * L] = ring[head * L:(head + first) * L]
        new[first * L:count * L] = ring[:(count - first) * L]
        self._ring = new
        meta[kn.HEAD] = 0

    def _challenge(self, m: _Meas, nis: float) -> UpdateResult:
        """A gated measurement while the start is tentative: the first is kept; a second
        consistent with it restarts the filter from the two (the initialisation's checks)."""
        c, self._challenger = self._challenger, m
        if c is not None and self._pair_problem(*sorted((c, m), key=lambda x: x.t)) is None:
            return self._restart(c, m, f"start not confirmed: measurements at t={c.t!r} s and t={m.t!r} s were "
                                       "gated and agree with each other")
        return _result("gated", _gated_reason(nis, self._gate) + " (start not yet confirmed)", m.t, nis)

    def _gated_in_a_row(self, m: _Meas, nis: float) -> UpdateResult:
        """A gated measurement of a confirmed filter: ``restart_gated`` of them in a row,
        the first and the last consistent, restart the filter from those two."""
        run = self._gated_run
        run.append(m)
        n = self.config.restart_gated
        if len(run) >= n:
            del run[:-n]
            a = min(run, key=lambda x: x.t)
            if a is not m and a.t < m.t and self._pair_problem(a, m) is None:
                return self._restart(a, m, f"{n} measurements in a row gated (t={a.t!r} to {m.t!r} s), "
                                           "consistent with each other: restarted from them")
        return _result("gated", _gated_reason(nis, self._gate), m.t, nis)

    def _restart(self, a: _Meas, m: _Meas, reason: str) -> UpdateResult:
        """Reset (``reason``) and start again from the kept ``a`` and the new ``m``."""
        self.reset(reason)
        self._pending = a
        return self._init_step(m)

    def _pair_problem(self, a: _Meas, b: _Meas) -> str | None:
        """Why measurements ``a`` and then ``b`` (``a.t <= b.t``) cannot start the filter
        (the newer one is kept), or None."""
        cfg = self.config
        dt = b.t - a.t
        if dt <= 0.0:
            return "same capture time as the kept measurement: replaced it"
        if dt > cfg.init_max_gap_s:
            return (f"{dt:.3f} s after the kept measurement (> init_max_gap_s = {cfg.init_max_gap_s} s): "
                    "kept the newer one")
        speed = float(np.linalg.norm(b.z - a.z)) / dt
        if speed > cfg.init_max_speed_mps:
            return f"implied speed {speed:.1f} m/s > init_max_speed_mps = {cfg.init_max_speed_mps}: kept the newer one"
        return None

    def _init_step(self, m: _Meas) -> UpdateResult:
        cfg = self.config
        p = self._pending
        if p is None:
            self._pending = m
            return _result("pending", "first measurement kept; the filter initialises from the next", m.t)
        a, b = (p, m) if p.t <= m.t else (m, p)
        why = self._pair_problem(a, b)
        if why is not None:
            self._pending = b   # (at equal times b is m, the new one)
            return _result("pending", why, m.t)
        dt = b.t - a.t
        x0, P0 = init_from_two(a.z, a.R, b.z, b.R, dt, cfg.init_sigma_omega)
        self._pending = None
        if kn.MARGIN > len(self._ring) // kn.ROW_LEN:
            self._grow()
        self._ks.start(self._cur, self._ring, self._meta, self._vec(np.concatenate([x0, P0.ravel()])), b.t)
        self._tentative, self._challenger = True, None
        return _result("initialised", f"initialised from measurements at t={a.t!r} s and t={b.t!r} s", m.t)


# --------------------------------------------------------------------------- filterpy adapter

_FILTERPY_CLASS = None


def _hx(x):
    return x[:3]


def _H_jacobian(x):
    return H


def _make_filterpy_class():
    from filterpy.kalman import ExtendedKalmanFilter

    class FilterpyTargetEKF(ExtendedKalmanFilter):
        """The target EKF on filterpy's ``ExtendedKalmanFilter`` (x is (7, 1) there).

        ``predict(dt)`` sets ``F`` (Jacobian at the prior state) and ``Q`` from this
        module's model and lets filterpy do ``P = F P F^T + Q``; ``predict_x`` is the
        nonlinear exact model instead of filterpy's linear ``F x``. ``update(z, R)``
        is filterpy's Joseph-form update with ``H = [I3 0]``, then wraps theta.
        """

        def __init__(self, q, R=None, x=None, P=None):
            super().__init__(dim_x=N_X, dim_z=3)
            self.q = tuple(float(e) for e in q)
            if R is not None:
                self.R = np.array(R, dtype=float)
            if x is not None:
                self.x = np.array(x, dtype=float).reshape(N_X, 1)
            if P is not None:
                self.P = np.array(P, dtype=float)
            self._dt = 0.0

        def predict_x(self, u=0):
            self.x = f_unicycle(self.x.ravel(), self._dt).reshape(N_X, 1)

        def predict(self, dt, u=0):  # noqa: D401 - filterpy's predict takes a control u only
            x = self.x.ravel()
            self._dt = float(dt)
            self.F = jacobian_F(x, self._dt)
            self.Q = process_noise_Q(x, self._dt, self.q)
            super().predict(u)

        def update(self, z, R=None):
            super().update(np.asarray(z, dtype=float).reshape(3, 1), _H_jacobian, _hx, R=R)
            self.x[3, 0] = wrap_angle(self.x[3, 0])

    return FilterpyTargetEKF


def __getattr__(name):
    global _FILTERPY_CLASS
    if name == "FilterpyTargetEKF":
        if _FILTERPY_CLASS is None:
            _FILTERPY_CLASS = _make_filterpy_class()
        return _FILTERPY_CLASS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
