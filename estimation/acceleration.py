"""The platform's forward acceleration, from the target EKF's speed or from the measured tag positions.

The EKF (:mod:`alight.estimation.ekf`) is the paper's two-wheel model: constant speed
between white-noise kicks, so it carries no acceleration, and a platform that brakes or
speeds up (stop-and-go) is followed by a speed that lags the truth. The controllers want
the acceleration as feed-forward (without it a position PID of gain kp lags an
accelerating target by a / kp: 0.8 m at 2.4 m/s^2 with kp = 3, enough to push a 0.5 m tag
out of a 70 deg camera's view at 3 m). :class:`AlongTrackAcceleration` estimates it as
the least-squares slope of the EKF's forward speed over the last ``window_s``, read as 0
unless it stands out of its own noise (``significance`` standard errors). The filter's
successive speeds are correlated (each update moves it part of the way), so the
independent-sample standard error of the slope is too small; with ``correlated`` it is
widened by the residuals' lag-1 autocorrelation (an effective sample size). Measured on
AR(1) speeds (r = 0.8): phantom slopes on a constant speed 0.55-0.72 times as often as
without; 10 samples estimate r with a downward bias, so not all of them go.

The slope's cost is lag: it estimates the acceleration at the window's middle
(``window_s / 2`` late), on top of the speed's own lag. :class:`KinematicAcceleration`
(``method = "kinematic"``) has less: a Kalman filter with the acceleration (and, by
default, the jerk: ``kinematic_order`` 3) in its state on the tag positions the EKF accepted, along
its heading: the along-track part of such a filter, run beside the paper's 7 states
(whose kernels, :mod:`alight.estimation.kernels`, are written out for them) instead of
inside them. Its lag is set by the noise intensity (order 2: a steady jerk leaves the
acceleration behind; order 3: it does not); no significance test
(``kinematic_significance = 0``) is what lets it see a braking onset at all (its
posterior std, which grows with the noise intensity, ``jerk_psd`` or ``snap_psd``, is no
noise floor). Measured on rendered stop-and-go landings at 10 m/s (bench/RESULTS.md): at
the last measurement before a blind final descent the window slope was off the platform's
acceleration by a median 1.09 m/s^2 (0.17-1.37), the order-2 kinematic filter by 0.61
(0.44-0.75, ``jerk_psd`` 10); the true acceleration there (an oracle, for the diagnosis
only) lands every one of those flights. Its posterior noise (~0.5 m/s^2 RMS at 1 cm, 20
Hz, order 2; ~0.3 order 3) on a platform at constant speed would be held over a blind
descent as an acceleration; ``model_weighting`` (on) weighs the estimate by the
probability that the platform accelerates at all. Flight software only: both read the
EKF's output and its accepted measurements, never the truth.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from ..config import configclass, param

__all__ = ["AccelerationConfig", "AlongTrackAcceleration", "KinematicAcceleration", "METHODS"]

METHODS = ("window", "kinematic")


@configclass
class AccelerationConfig:
    enabled: bool = param(True, doc="estimate the platform's forward acceleration for the controllers' "
                                    "feed-forward (False: 0, the constant-speed model alone)")
    method: str = param("kinematic", choices=METHODS,
                        doc="'kinematic': a Kalman filter with the acceleration (kinematic_order 2) and the jerk "
                            "(order 3, the default) in its state on the accepted tag positions along the track "
                            "(KinematicAcceleration; rendered stop-and-go at 10 m/s, order 2, landed 23 and "
                            "22 of 25 against the window's 10 and 19, bench/RESULTS.md); 'window': the slope of "
                            "the EKF's speed (AlongTrackAcceleration, the default before)")
    jerk_psd: float = param(10.0, gt=0.0, le=1e6,
                            doc="[m^2/s^5] 'kinematic', order 2: intensity of the white jerk driving the acceleration "
                                "(chosen: bench/bench_acceleration.py; a stop-and-go platform at 10 m/s jerks "
                                "up to 3.1 m/s^3)")
    kinematic_order: int = param(3, ge=2, le=3,
                                 doc="'kinematic': 3 (the default since 2026-12-22), a constant-jerk filter "
                                     "driven by white snap (snap_psd), whose acceleration does not lag a steady "
                                     "jerk (a braking onset; on the synthetic tracks of "
                                     "bench/bench_acceleration.py also the quieter one; geometric stop-and-go "
                                     "10 m/s 49/50 at 13.6 -> 7.6 cm, every other cell of the speed preset "
                                     "within one landing, bench/RESULTS.md); 2, a constant-acceleration one "
                                     "driven by white jerk (jerk_psd), the default before")
    snap_psd: float = param(10.0, gt=0.0, le=1e8,
                            doc="[m^2/s^7] 'kinematic', order 3: intensity of the white snap driving the jerk "
                                "(chosen: bench/bench_acceleration.py, against 3, 30, 100 and 300)")
    kinematic_significance: float = param(0.0, ge=0.0, le=100.0,
                                          doc="'kinematic': an acceleration within this many of the filter's "
                                              "posterior standard deviations of 0 reads as 0 (0: none; that std "
                                              "grows with jerk_psd and is no noise floor: at 2 a stop-and-go "
                                              "braking onset reads 0; chosen 0, bench/RESULTS.md)")
    model_weighting: bool = param(True,
                                  doc="'kinematic': weigh the filtered acceleration by the probability that the "
                                      "platform accelerates at all, against a constant-speed model run beside it "
                                      "on the same measurements (their innovations' likelihoods, a two-state "
                                      "Markov chain between them: KinematicAcceleration.model_probability): its "
                                      "posterior noise (~0.5 m/s^2 RMS at 1 cm) is no longer held over a blind "
                                      "descent as if the platform accelerated (on since 2026-12-22; the tiny "
                                      "rendered flight at 0.5 m/s landed 24 -> 29 of 30, bench/RESULTS.md); "
                                      "False: always kept, the behaviour before")
    constant_speed_psd: float = param(0.05, gt=0.0, le=1e3,
                                      doc="[m^2/s^3] model_weighting: intensity of the white acceleration of the "
                                          "constant-speed model (a car holding its speed; chosen)")
    model_switch_rate_hz: float = param(0.4, gt=0.0, le=100.0,
                                        doc="[1/s] model_weighting: the rate at which the platform switches between "
                                            "holding its speed and accelerating (chosen: 0.02 a measurement at 20 Hz)")
    initial_sigma_mps2: float = param(3.0, gt=0.0, le=50.0,
                                      doc="[m/s^2] 'kinematic': the acceleration's prior std at a (re)start "
                                          "(chosen: about the most a stop-and-go platform does, 0.4 g)")
    window_s: float = param(0.5, gt=0.0, le=10.0,
                            doc="[s] least-squares window over the EKF's speed (10 detections at 20 Hz: "
                                "shorter is noisier, longer lags more; chosen)")
    min_samples: int = param(5, ge=2, le=10_000, doc="samples in the window before a slope is reported")
    max_abs_mps2: float = param(6.0, gt=0.0, le=50.0,
                                doc="[m/s^2] clamp: about the most a road vehicle brakes (0.6 g)")
    hold_max_s: float = param(2.0, ge=0.0, le=60.0,
                              doc="[s] longest the acceleration is held over a gap in the measurements "
                                  "(TargetState.accelerated): the mission's commit_blind_s, the longest blind "
                                  "stretch it flies on purpose")
    significance: float = param(3.0, ge=0.0, le=100.0,
                                doc="a slope within this many of its standard errors (from the fit's "
                                    "residuals) of 0 reads as 0: the speed's noise alone must not become a "
                                    "feed-forward, least of all one held over a blind final descent "
                                    "(chosen: 3; 0 keeps every slope)")
    correlated: bool = param(True, doc="widen the slope's standard error for the residuals' lag-1 "
                                       "autocorrelation (an effective sample size n (1 - r) / (1 + r)): the "
                                       "filter's successive speeds are not independent, and a step in them "
                                       "(one outlying measurement) leaves runs of residuals that the "
                                       "independent-sample error reads as a significant slope (False: "
                                       "the independent-sample error)")
    max_correlation: float = param(0.9, ge=0.0, lt=1.0,
                                   doc="the lag-1 autocorrelation is clipped to [0, this] (a 10-sample "
                                       "estimate of r is itself uncertain; chosen)")


class AlongTrackAcceleration:
    """Least-squares slope of the forward speed over a sliding window (module doc).

    ``update(t, v) -> a``: add the speed ``v`` [m/s] estimated at time ``t`` [s]
    (increasing) and return the slope [m/s^2] over the samples of the last
    ``window_s`` (0 until ``min_samples``); call it only when a measurement has
    corrected the estimate (between measurements the filter's speed is held, which
    would read as no acceleration): ``value`` holds the last slope meanwhile;
    ``reset()`` when the estimate is lost."""

    def __init__(self, cfg: AccelerationConfig = AccelerationConfig()):
        self.cfg = cfg
        self._s: collections.deque = collections.deque()
        self.value = 0.0   # the last slope returned [m/s^2] (held while no measurement comes)

    def reset(self) -> None:
        self._s.clear()
        self.value = 0.0

    def update(self, t: float, v: float) -> float:
        cfg, s = self.cfg, self._s
        self.value = 0.0   # until a slope is found below (no stale slope comes back)
        if not cfg.enabled or not (math.isfinite(t) and math.isfinite(v)):
            return 0.0
        if s and t < s[-1][0]:
            s.clear()          # time went back (a new flight on the same object): start again
        s.append((float(t), float(v)))
        while s[0][0] < t - cfg.window_s - 1e-9:
            s.popleft()
        n = len(s)
        if n < cfg.min_samples:
            return 0.0
        tm = sum(p[0] for p in s) / n
        vm = sum(p[1] for p in s) / n
        stt = sum((p[0] - tm) ** 2 for p in s)
        if stt <= 0.0:
            return 0.0
        a = sum((p[0] - tm) * (p[1] - vm) for p in s) / stt
        if abs(a) <= cfg.significance * self._slope_error(a, tm, vm, stt):
            a = 0.0
        self.value = max(-cfg.max_abs_mps2, min(cfg.max_abs_mps2, a))
        return self.value

    def _slope_error(self, a: float, tm: float, vm: float, stt: float) -> float:
        """The slope's standard error from the fit's residuals; with ``correlated``, the
        residuals' lag-1 autocorrelation r shrinks the sample size in the residuals'
        variance to the effective n (1 - r) / (1 + r) of an AR(1) series (Santer et al.
        2000, J. Geophys. Res. 105(D6), 7337-7356; at most 1 degree of freedom is left)."""
        r = [p[1] - vm - a * (p[0] - tm) for p in self._s]
        n, res2 = len(r), sum(e * e for e in r)
        if not self.cfg.correlated or res2 <= 0.0:
            return math.sqrt(res2 / max(n - 2, 1) / stt)
        rho = sum(r[k] * r[k + 1] for k in range(n - 1)) / res2
        rho = min(max(rho, 0.0), self.cfg.max_correlation)
        n_eff = n * (1.0 - rho) / (1.0 + rho)
        return math.sqrt(res2 / max(n_eff - 2.0, 1.0) / stt)


class KinematicAcceleration:
    """The platform's forward acceleration from its measured positions: a constant-jerk
    Kalman filter (``kinematic_order`` 3, the default: state ``[s, v, a, j]`` along the
    track, white snap of intensity ``snap_psd``) or a constant-acceleration one (order 2:
    ``[s, v, a]``, white jerk of intensity ``jerk_psd``; Bar-Shalom et al. 2001, sec.
    6.2.3) on the tag positions the target EKF accepted.

    The paper's 7-state EKF has no acceleration, so its speed lags a braking platform and
    the window slope of that speed (:class:`AlongTrackAcceleration`) lags twice: at the
    moment a stop-and-go landing goes blind (the quadrotor's own shadow on the tag, the
    last 0.5-0.6 s) it read 0 in 8 of 10 flights, the platform braking at up to 1.4 m/s^2
    there (bench/RESULTS.md).
    This filter is the along-track part of the model with the acceleration in the state,
    run beside the 7-state filter on the same measurements, not a replacement of it.

    ``add(t, z_W, theta, var)``: a measurement captured at ``t`` [s] (increasing; an older
    one is ignored) of the tag at ``z_W`` (3,) [m] in W, the EKF's heading ``theta`` [rad]
    then and the measurement's variance ``var`` [m^2] along it. The track coordinate ``s``
    is summed from successive measurements' displacements along the heading, so a turning
    platform is followed along its arc. Returns ``value``: the filtered acceleration
    [m/s^2], with ``model_weighting`` (the default) multiplied by ``model_probability``,
    the probability that the platform accelerates at all against a constant-speed model
    on the same measurements (:meth:`_weigh`), read as 0 unless it stands
    ``kinematic_significance`` of its posterior standard deviations clear of 0 (by
    default always kept), clamped to ``max_abs_mps2``.
    ``speed``: the filter's forward speed then. ``reset()`` when the estimate is lost."""

    def __init__(self, cfg: AccelerationConfig = AccelerationConfig()):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.value = 0.0
        self._t: float | None = None
        self._z = (0.0, 0.0)       # the last measurement's (x, y) [m] in W
        self._s = 0.0              # the measured track coordinate [m] summed so far
        n = self.cfg.kinematic_order + 1
        self._x = np.zeros(n)      # [s, v, a] (order 2) or [s, v, a, j] (order 3)
        self._P = np.zeros((n, n))
        self._cv_x = np.zeros(2)   # the constant-speed model's [s, v] (model_weighting)
        self._cv_P = np.zeros((2, 2))
        self.model_probability = 1.0 if not self.cfg.model_weighting else 0.5   # P(accelerating)

    def add(self, t: float, z_W, theta: float, var: float) -> float:
        cfg = self.cfg
        if not cfg.enabled or not all(math.isfinite(float(u)) for u in (t, z_W[0], z_W[1], theta, var)):
            return self.value
        t, zx, zy = float(t), float(z_W[0]), float(z_W[1])
        if self._t is not None and t <= self._t:
            return self.value
        if self._t is None:    # s = 0 here; the speed from the next measurements (a flat prior)
            self._t, self._z, self._s = t, (zx, zy), 0.0
            n = cfg.kinematic_order + 1
            self._x = np.zeros(n)
            self._P = np.diag([var, 1e4, cfg.initial_sigma_mps2 ** 2, 10.0 ** 2][:n])   # (jerk: 10 m/s^3)
            self._cv_x, self._cv_P = np.zeros(2), np.diag([var, 1e4])
            return self.value
        self._s += math.cos(theta) * (zx - self._z[0]) + math.sin(theta) * (zy - self._z[1])
        dt = t - self._t
        self._predict(dt)
        ll_acc = self._update(self._s, var)
        if cfg.model_weighting:
            self._weigh(dt, ll_acc, self._constant_speed_step(dt, self._s, var))
        self._t, self._z = t, (zx, zy)
        a, sd = float(self._x[2]), math.sqrt(max(float(self._P[2, 2]), 0.0))
        a *= self.model_probability
        k = cfg.kinematic_significance
        self.value = 0.0 if abs(a) <= k * sd else max(-cfg.max_abs_mps2, min(cfg.max_abs_mps2, a))
        return self.value

    def _constant_speed_step(self, dt: float, s_meas: float, var: float) -> float:
        """The constant-speed model's predict and update (the two-state integrator chain,
        white acceleration of intensity ``constant_speed_psd``); returns its innovation's
        log-likelihood."""
        F, Q = _integrator_chain(2, dt, self.cfg.constant_speed_psd)
        self._cv_x, self._cv_P, ll = _position_update(F @ self._cv_x, F @ self._cv_P @ F.T + Q, s_meas, var)
        return ll

    def _weigh(self, dt: float, ll_acc: float, ll_const: float) -> None:
        """The probability that the platform accelerates: the two-state Markov chain's
        prediction over ``dt`` (switching at ``model_switch_rate_hz``), then Bayes with the
        two models' innovation log-likelihoods (an interacting-multiple-model filter's mode
        probabilities, Bar-Shalom et al. 2001 sec. 11.6.6, without its state mixing: each
        model keeps its own estimate)."""
        p_sw = 0.5 * (1.0 - math.exp(-2.0 * self.cfg.model_switch_rate_hz * dt))
        mu = self.model_probability
        mu = (1.0 - p_sw) * mu + p_sw * (1.0 - mu)
        la, lc = math.log(max(mu, 1e-300)) + ll_acc, math.log(max(1.0 - mu, 1e-300)) + ll_const
        m = max(la, lc)
        self.model_probability = math.exp(la - m) / (math.exp(la - m) + math.exp(lc - m))

    @property
    def speed(self) -> float | None:
        """The filter's forward speed [m/s] at the last measurement (None before two)."""
        return None if self._t is None or self._P[1, 1] > 1e3 else float(self._x[1])

    def _predict(self, dt: float) -> None:
        """The step of the order's integrator chain (:func:`_integrator_chain`)."""
        F, Q = _integrator_chain(len(self._x), dt, self.cfg.jerk_psd if len(self._x) == 3 else self.cfg.snap_psd)
        self._x = F @ self._x
        self._P = F @ self._P @ F.T + Q

    def _update(self, s_meas: float, var: float) -> float:
        """The update on the track coordinate (:func:`_position_update`); returns the
        innovation's log-likelihood (for model_weighting)."""
        self._x, self._P, ll = _position_update(self._x, self._P, s_meas, var)
        return ll


def _integrator_chain(n: int, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) of an ``n``-state integrator chain over ``dt`` [s] driven by white noise of
    intensity ``q`` on its last state, exactly discretised: ``Q_ij = q dt^(2n-1-i-j) /
    ((n-1-i)! (n-1-j)! (2n-1-i-j))`` (n = 3: filterpy's Q_continuous_white_noise(3, dt, q),
    written out: filterpy is imported only by ekf.py's adapter, its import costs ~1 s)."""
    F = np.eye(n)
    Q = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            if j > i:
                F[i, j] = dt ** (j - i) / math.factorial(j - i)
            e = 2 * n - 1 - i - j
            Q[i, j] = q * dt ** e / (math.factorial(n - 1 - i) * math.factorial(n - 1 - j) * e)
    return F, Q


def _position_update(x: np.ndarray, P: np.ndarray, z: float, var: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Joseph-form Kalman update of ``x``, ``P`` with a measurement ``z`` of the first state
    (H = [1, 0, ...]) of variance ``var``: (x, P, the innovation's log-likelihood)."""
    S = float(P[0, 0]) + var
    r = z - float(x[0])
    K = P[:, 0] / S
    H = np.zeros(len(x))
    H[0] = 1.0
    IKH = np.eye(len(x)) - np.outer(K, H)
    P = IKH @ P @ IKH.T + var * np.outer(K, K)
    return x + K * r, 0.5 * (P + P.T), -0.5 * (r * r / S + math.log(2.0 * math.pi * S))
