"""A radio link from a cooperative platform: its own forward acceleration, reported.

A landing vehicle that cooperates can tell the quadrotor what its own sensors read
(vehicle-to-vehicle messages; ETSI's Cooperative Awareness Messages carry a longitudinal
acceleration at 1-10 Hz, EN 302 637-2). Off by default: the paper's platform says nothing,
and no result of alight assumes one that does unless its config says ``[platform_link]
enabled = true`` (outputs label it). What the flight software receives
(:class:`PlatformLink`, its own seeded generator):

* every ``1 / rate_hz`` a report of the platform's forward acceleration measured at that
  instant, arriving ``latency_s`` later (radio, queueing, processing), or lost
  (probability ``loss``, independently);
* the value = truth + a slowly drifting bias (first-order Gauss-Markov, std
  ``accel_bias_sigma_mps2``, correlation time ``accel_bias_tau_s``: an IMU's bias and the
  road's grade, which an accelerometer reads as acceleration) + white noise
  (``accel_sigma_mps2``: the vibration left after the vehicle's own filtering).

Defaults are class figures, not one measured unit: 10 Hz (CAM's top rate), 0.1 s (CAM
latency budgets are 100 ms), 0.1 m/s^2 white and 0.1 m/s^2 of bias (an automotive MEMS
IMU: ~0.01 g; a 1% grade reads 0.1 m/s^2), 5% loss. The platform's position is not
reported (the camera measures it; a position report for the search is not modelled).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import configclass, param
from .navigation import gauss_markov_step

__all__ = ["PlatformLink", "PlatformLinkConfig", "PlatformReport"]


@configclass
class PlatformLinkConfig:
    """The cooperative platform's acceleration reports (module doc). Off by default."""

    enabled: bool = param(False, doc="the platform reports its forward acceleration over a radio link (a "
                                     "cooperative platform; off: the paper's, which reports nothing)")
    rate_hz: float = param(10.0, gt=0.0, le=1000.0, doc="[Hz] reports per second (ETSI CAM: 1-10 Hz)")
    latency_s: float = param(0.1, ge=0.0, le=5.0, doc="[s] from the platform's measurement to its arrival")
    loss: float = param(0.05, ge=0.0, le=1.0, doc="probability that a report is lost (independent)")
    accel_sigma_mps2: float = param(0.1, ge=0.0, le=20.0, doc="[m/s^2] white noise of a reported acceleration")
    accel_bias_sigma_mps2: float = param(0.1, ge=0.0, le=20.0,
                                         doc="[m/s^2] std of the slowly drifting bias (IMU bias, road grade)")
    accel_bias_tau_s: float = param(60.0, gt=0.0, le=1e5, doc="[s] the bias's correlation time")
    max_age_s: float = param(0.5, gt=0.0, le=60.0,
                             doc="[s] the flight software uses a report until it is this old (measured time), "
                                 "then its own estimate from the camera again")


@dataclass(frozen=True)
class PlatformReport:
    """One report: measured at ``t_measured`` [s], arrived at ``t_arrival`` [s], the
    platform's forward acceleration ``accel_mps2`` [m/s^2] as its sensors read it."""

    t_measured: float
    t_arrival: float
    accel_mps2: float


class PlatformLink:
    """The link's reports, drawn from ``rng``. ``step(t, accel_true)`` at non-decreasing
    times sends the reports due by ``t``; ``latest(t)`` is the newest report arrived by
    ``t`` (None: none yet)."""

    def __init__(self, cfg: PlatformLinkConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.period = 1.0 / cfg.rate_hz
        self.bias = cfg.accel_bias_sigma_mps2 * float(rng.standard_normal())
        self._t_bias = 0.0
        self._k = 0                                   # the next report's index (sent at k * period)
        self._queue: list[PlatformReport] = []        # sent, not yet arrived (arrival order = send order)
        self._latest: PlatformReport | None = None
        self.sent = self.lost = 0

    def due(self, t: float) -> bool:
        """A report is due by ``t`` [s] (then call :meth:`step` with the truth at ``t``)."""
        return self._k * self.period <= t + 1e-12

    def step(self, t: float, accel_true: float) -> None:
        """Send the reports due by ``t`` [s] (each with the true acceleration ``accel_true``
        [m/s^2] at ``t``: the link's period is longer than a physics step)."""
        c = self.cfg
        while self.due(t):
            ts = self._k * self.period
            self._k += 1
            if ts > self._t_bias:
                self.bias = float(gauss_markov_step(np.array([self.bias]), ts - self._t_bias,
                                                    np.array([c.accel_bias_sigma_mps2]), c.accel_bias_tau_s,
                                                    self.rng)[0])
                self._t_bias = ts
            noise = c.accel_sigma_mps2 * float(self.rng.standard_normal())
            self.sent += 1
            if float(self.rng.random()) < c.loss:
                self.lost += 1
                continue
            self._queue.append(PlatformReport(ts, ts + c.latency_s, accel_true + self.bias + noise))

    def latest(self, t: float) -> PlatformReport | None:
        """The newest report arrived by ``t`` [s]."""
        while self._queue and self._queue[0].t_arrival <= t + 1e-12:
            self._latest = self._queue.pop(0)
        return self._latest

    def acceleration(self, t: float) -> float | None:
        """The reported acceleration [m/s^2] the flight software uses at ``t`` [s]: the newest
        arrived report while it is at most ``max_age_s`` old; None otherwise."""
        r = self.latest(t)
        if r is None or t - r.t_measured > self.cfg.max_age_s:
            return None
        return r.accel_mps2
