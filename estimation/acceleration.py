"""The platform's forward acceleration, from the target EKF's speed estimate.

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
without; 10 samples estimate r with a downward bias, so not all of them go (the
acceleration in the filter's state, below, is the full answer).

Why a slope of the estimate and not an eighth state: the filter's kernels
(:mod:`alight.estimation.kernels`) are written out for the paper's 7 states, twice
compiled and tested against their references; an acceleration state (a constant-
acceleration arc, its Jacobians and Van Loan noise) is the better model and the next step.
The slope's cost is lag: it estimates the acceleration at the window's middle
(``window_s / 2`` late), on top of the speed's own lag; for the default 0.5 s window on
a stop-and-go cycle of 8 s that is a phase lag of ~11 deg. Flight software only: it reads
the EKF's output, never the truth.
"""

from __future__ import annotations

import collections
import math

from ..config import configclass, param

__all__ = ["AccelerationConfig", "AlongTrackAcceleration"]


@configclass
class AccelerationConfig:
    enabled: bool = param(True, doc="estimate the platform's forward acceleration for the controllers' "
                                    "feed-forward (False: 0, the constant-speed model alone)")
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
