"""The quadrotor's navigation sensor: what its GNSS/INS tells the flight software about itself.

The plant's state (:mod:`alight.scenes.plant`) is the truth, for the physics, the renderer
and the scoring. The flight software (measurement chain, controllers, mission) sees only
the navigation estimate :class:`NavState` = truth + errors, drawn by
:class:`NavigationSensor` from its own seeded generator:

=============  =====================================================================
position       ``b_p + j_p``: a slowly drifting bias per axis (stationary std
               ``pos_bias_sigma_m`` (h, h, v), correlation time ``pos_bias_tau_s``) plus a
               faster jitter (``pos_jitter_sigma_m``, ``pos_jitter_tau_s``), both smooth
               second-order Gauss-Markov processes (:class:`SmoothGaussMarkov`): an INS
               blends its GNSS fixes into a smooth output; neither white noise nor a
               first-order process (whose increments grow as sqrt(dt): 1.9 cm per 5 ms step
               for 1.5 m at 60 s) is what it delivers, and a position controller's
               derivative term turns such roughness into attitude chatter
velocity       the position error's rate plus white noise per axis (std ``vel_sigma_mps``)
attitude       roll, pitch, yaw: a Gauss-Markov bias (``att_bias_sigma_deg``,
               ``att_bias_tau_s``) plus white noise (``att_white_sigma_deg``)
gimbal         the gimbal's reported residual angles: white encoder noise
               (``gimbal_sigma_deg``)
time stamps    an image is stamped ``camera_time_offset_s`` (a latency the flight software
               does not compensate) plus a per-frame jitter (std ``camera_time_jitter_s``)
               after its true capture, so the chain reads the pose of the wrong instant
=============  =====================================================================

The attitude bias is a first-order Gauss-Markov process ``b' = -b / tau + sigma sqrt(2 /
tau) w(t)``, stepped exactly, ``b+ = b e^{-dt/tau} + sigma sqrt(1 - e^{-2 dt/tau}) N(0,
1)`` (:func:`gauss_markov_step`); the position errors are critically damped second-order
processes ``b'' = -2 w b' - w^2 b + sqrt(4 w^3) sigma w(t)``, ``w = 1 / tau``, stepped exactly
(Van Loan); every process starts from its stationary distribution, so its std is
``sigma`` at every instant.

Presets (``NavigationConfig.preset``; every number can be overridden):

* ``perfect``: no error at all. An idealisation (the flight software knows its true
  state), labelled so in every output.
* ``rtk``: RTK GNSS + INS. Position 1 cm horizontal / 2 cm vertical (u-blox ZED-F9P data
  sheet, RTK fix: 0.01 m + 1 ppm CEP; DJI D-RTK: 1 cm + 1 ppm horizontal, 2 cm + 1 ppm
  vertical), as a slow bias plus a 5 mm jitter; velocity 0.03 m/s (ZED-F9P: 0.05 m/s);
  roll/pitch 0.3 deg and yaw 1 deg (an RTK-aided MEMS INS with magnetometer yaw); a
  hardware-triggered camera, 1 ms time-stamp offset, 0.5 ms jitter.
* ``gnss`` (the default): consumer GNSS + MEMS INS without RTK, a DJI Matrice 100-class
  autopilot. Position bias 1.5 m per horizontal axis and 0.5 m vertical (DJI M100
  specification, hovering accuracy in GPS mode: 2.5 m horizontal, 0.5 m vertical; u-blox
  NEO-M8N: 2.5 m CEP), drifting with a 60 s correlation time (multipath and atmosphere),
  plus a 2 cm horizontal / 3 cm vertical jitter of the fused output (1 s correlation);
  velocity 0.1 m/s; roll/pitch 0.5 deg and yaw 2 deg biases (MEMS INS class, magnetometer
  yaw) with 0.1 / 0.2 deg white noise; gimbal encoders 0.1 deg; a software-time-stamped
  camera whose mean pipeline delay is compensated but for 5 ms, with 2 ms jitter. These are class figures from the cited data sheets, not one measured unit.

What this exposes: the position bias moves the quadrotor's own estimate and the target's
world estimate (made from the quadrotor's position) together, so most of it cancels in
the quadrotor-to-target relative position that landing needs; attitude, gimbal and
time-stamp errors do not cancel (an angle error e at range rho moves the tag by rho e).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .. import frames
from ..config import configclass, param
from .faults import OutageDrift
from .plant import QuadState

__all__ = ["NAV_PRESETS", "NavigationConfig", "NavParams", "NavState", "NavigationSensor", "SmoothGaussMarkov",
           "gauss_markov_step"]


@dataclass(frozen=True)
class NavParams:
    """Resolved navigation error parameters (see the module doc for each)."""

    pos_bias_sigma_m: tuple[float, float, float]
    pos_bias_tau_s: float
    pos_jitter_sigma_m: tuple[float, float, float]
    pos_jitter_tau_s: float
    vel_sigma_mps: float
    att_bias_sigma_deg: tuple[float, float, float]
    att_bias_tau_s: float
    att_white_sigma_deg: tuple[float, float, float]
    gimbal_sigma_deg: float
    camera_time_offset_s: float
    camera_time_jitter_s: float

    @property
    def is_perfect(self) -> bool:
        return not any(np.any(np.asarray(getattr(self, f)) != 0.0) for f in
                       ("pos_bias_sigma_m", "pos_jitter_sigma_m", "vel_sigma_mps", "att_bias_sigma_deg",
                        "att_white_sigma_deg", "gimbal_sigma_deg", "camera_time_offset_s", "camera_time_jitter_s"))


NAV_PRESETS = {
    "perfect": NavParams((0.0, 0.0, 0.0), 60.0, (0.0, 0.0, 0.0), 0.5, 0.0, (0.0, 0.0, 0.0), 30.0, (0.0, 0.0, 0.0),
                         0.0, 0.0, 0.0),
    "rtk": NavParams((0.01, 0.01, 0.02), 60.0, (0.005, 0.005, 0.005), 1.0, 0.03, (0.3, 0.3, 1.0), 30.0,
                     (0.05, 0.05, 0.1), 0.05, 0.001, 0.0005),
    "gnss": NavParams((1.5, 1.5, 0.5), 60.0, (0.02, 0.02, 0.03), 1.0, 0.1, (0.5, 0.5, 2.0), 30.0,
                      (0.1, 0.1, 0.2), 0.1, 0.005, 0.002),
}

_FIELDS = tuple(NavParams.__dataclass_fields__)


@configclass
class NavigationConfig:
    """The navigation sensor: a preset (module doc) and optional overrides of its numbers."""

    preset: str = param("gnss", choices=tuple(NAV_PRESETS),
                        doc="'gnss' consumer GNSS + INS (the default: the realistic case), 'rtk' RTK GNSS + "
                            "INS, 'perfect' no error (an idealisation, labelled in every output)")
    pos_bias_sigma_m: tuple[float, float, float] | None = param(None, ge=0.0, le=100.0,
                                                                doc="[m] position bias std (x, y, z); None: preset")
    pos_bias_tau_s: float | None = param(None, gt=0.0, le=1e5, doc="[s] position bias correlation time; None: preset")
    pos_jitter_sigma_m: tuple[float, float, float] | None = param(None, ge=0.0, le=100.0,
                                                                  doc="[m] position jitter std; None: preset")
    pos_jitter_tau_s: float | None = param(None, gt=0.0, le=1e5, doc="[s] position jitter correlation time; None: preset")
    vel_sigma_mps: float | None = param(None, ge=0.0, le=100.0, doc="[m/s] velocity white noise std; None: preset")
    att_bias_sigma_deg: tuple[float, float, float] | None = param(None, ge=0.0, le=90.0,
                                                                  doc="[deg] roll, pitch, yaw bias std; None: preset")
    att_bias_tau_s: float | None = param(None, gt=0.0, le=1e5, doc="[s] attitude bias correlation time; None: preset")
    att_white_sigma_deg: tuple[float, float, float] | None = param(None, ge=0.0, le=90.0,
                                                                   doc="[deg] roll, pitch, yaw white noise std; "
                                                                       "None: preset")
    gimbal_sigma_deg: float | None = param(None, ge=0.0, le=90.0, doc="[deg] gimbal angle noise std; None: preset")
    camera_time_offset_s: float | None = param(None, ge=-1.0, le=1.0,
                                               doc="[s] image time stamp minus true capture time (the "
                                                   "uncompensated part of the camera's latency); None: preset")
    camera_time_jitter_s: float | None = param(None, ge=0.0, le=1.0,
                                               doc="[s] std of the per-frame time-stamp jitter; None: preset")

    def params(self) -> NavParams:
        """The preset's numbers with this config's overrides."""
        base = NAV_PRESETS[self.preset]
        return NavParams(**{f: getattr(self, f) if getattr(self, f) is not None else getattr(base, f)
                            for f in _FIELDS})

    @property
    def label(self) -> str:
        """How outputs name the navigation (an idealisation says so)."""
        if self.params().is_perfect:
            return f"{self.preset} (TRUE own state given to the flight software; an idealisation)"
        custom = any(getattr(self, f) is not None for f in _FIELDS)
        return f"{self.preset}{' (with overrides)' if custom else ''}"


@dataclass(frozen=True, eq=False)
class NavState:
    """The flight software's estimate of the quadrotor at ``t`` [s]: body origin ``p_W`` (3,)
    [m] and velocity ``v_W`` (3,) [m/s] in W, attitude ``rpy`` (3,) [rad] (Z-Y-X), and the
    gimbal's reported residual angles ``gimbal_roll``, ``gimbal_pitch`` [rad] relative to BP;
    ``p_sigma_m`` (3,) [m] the position std the navigation reports of itself (the bias and
    jitter stds; grown during a GNSS outage) and ``gnss_ok`` (False during an outage)."""

    t: float
    p_W: np.ndarray
    v_W: np.ndarray
    rpy: np.ndarray
    gimbal_roll: float
    gimbal_pitch: float
    p_sigma_m: np.ndarray | None = None   # (3,) [m] the position 1-sigma the navigation reports (x, y, z)
    gnss_ok: bool = True                  # False during a GNSS outage (the INS dead-reckons)

    @property
    def R_WB(self) -> np.ndarray:
        return frames.rpy_to_R(*self.rpy)

    @property
    def yaw(self) -> float:
        return float(self.rpy[2])


def gauss_markov_step(b: np.ndarray, dt: float, sigma: np.ndarray, tau: float, rng: np.random.Generator) -> np.ndarray:
    """Exact step over ``dt`` [s] of first-order Gauss-Markov processes ``b`` (n,) of
    stationary std ``sigma`` (n,) and correlation time ``tau`` [s]."""
    a = math.exp(-dt / tau)
    return b * a + sigma * math.sqrt(max(0.0, 1.0 - a * a)) * rng.standard_normal(b.shape)


class SmoothGaussMarkov:
    """Independent critically damped second-order Gauss-Markov processes, one per axis:
    ``b'' = -2 w b' - w^2 b + sqrt(4 w^3) sigma n(t)``, ``w = 1 / tau``, so that ``std(b) =
    sigma`` and ``std(b') = w sigma`` (module doc). ``value`` (n,) and ``rate`` (n,) are the
    current process and its derivative; :meth:`step` advances them exactly over ``dt``."""

    def __init__(self, sigma, tau: float, rng: np.random.Generator):
        self.sigma = np.asarray(sigma, dtype=float)
        self.w = 1.0 / tau
        self.rng = rng
        self.value = self.sigma * rng.standard_normal(self.sigma.shape)
        self.rate = self.w * self.sigma * rng.standard_normal(self.sigma.shape)
        self._dt: float | None = None

    def _discretise(self, dt: float) -> None:
        from scipy.linalg import expm

        w = self.w
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
        Qc = np.array([[0.0, 0.0], [0.0, 4.0 * w ** 3]])    # unit sigma
        M = expm(np.block([[-A, Qc], [np.zeros((2, 2)), A.T]]) * dt)   # Van Loan
        self._Phi = M[2:, 2:].T
        Qd = self._Phi @ M[:2, 2:]
        self._L = np.linalg.cholesky(0.5 * (Qd + Qd.T) + 1e-30 * np.eye(2))
        self._dt = dt

    def step(self, dt: float) -> None:
        """Advance every axis by ``dt`` [s] (exact for any step)."""
        if dt <= 0.0:
            return
        if self._dt is None or abs(self._dt - dt) > 1e-9 * dt:   # steps differ by rounding of accumulated times
            self._discretise(dt)
        n = self.rng.standard_normal((2, self.sigma.size))
        x = self._Phi @ np.vstack([self.value, self.rate]) + (self._L @ n) * self.sigma
        self.value, self.rate = x[0], x[1]


class NavigationSensor:
    """Truth + errors (module doc). ``measure(q, gimbal_roll, gimbal_pitch)`` at the plant's
    time ``q.t`` advances the error processes to it and returns the estimate; times must
    not decrease. ``pos_bias`` is the position bias now (for scoring only). ``outage``: the
    GNSS outages' dead-reckoning drift (:class:`alight.scenes.faults.OutageDrift`, with its
    own generator), added to the estimate and to its reported sigma; None: no outage."""

    def __init__(self, cfg: NavigationConfig, rng: np.random.Generator, outage: OutageDrift | None = None):
        self.cfg = cfg
        self.outage = outage
        self.p = p = cfg.params()
        sig = np.hypot(np.asarray(p.pos_bias_sigma_m, dtype=float), np.asarray(p.pos_jitter_sigma_m, dtype=float))
        sig.setflags(write=False)
        self._p_sigma = sig
        self.rng = rng
        self._att_sigma = np.radians(np.asarray(p.att_bias_sigma_deg, dtype=float))
        self._att_white = np.radians(np.asarray(p.att_white_sigma_deg, dtype=float))
        self._gimbal = math.radians(p.gimbal_sigma_deg)
        self.perfect = p.is_perfect
        self._bias = SmoothGaussMarkov(p.pos_bias_sigma_m, p.pos_bias_tau_s, rng)
        self._jitter = SmoothGaussMarkov(p.pos_jitter_sigma_m, p.pos_jitter_tau_s, rng)
        self.att_bias = self._att_sigma * rng.standard_normal(3)
        self._t: float | None = None

    def stamp(self, t_capture: float) -> float:
        """The time stamp [s] the flight software gives an image captured at ``t_capture``."""
        if self.perfect:
            return t_capture
        return t_capture + self.p.camera_time_offset_s + self.p.camera_time_jitter_s * float(self.rng.standard_normal())

    @property
    def pos_bias(self) -> np.ndarray:
        """The slowly drifting part of the position error now (3,) [m] (truth, for scoring)."""
        return self._bias.value

    @property
    def pos_bias_rate(self) -> np.ndarray:
        """Its rate (3,) [m/s]: the navigation frame's drift velocity (truth, for scoring)."""
        return self._bias.rate

    def measure(self, q: QuadState, gimbal_roll: float, gimbal_pitch: float) -> NavState:
        """The estimate of the true state ``q`` (and the gimbal's true residual angles [rad])."""
        nav = self._measure(q, gimbal_roll, gimbal_pitch)
        if self.outage is None:
            return nav
        o = self.outage
        o.advance(q.t)
        sigma = np.hypot(self._p_sigma, o.sigma)
        sigma.setflags(write=False)
        return dataclasses.replace(nav, p_W=nav.p_W + o.e_p, v_W=nav.v_W + o.e_v, p_sigma_m=sigma,
                                   gnss_ok=not o.in_outage)

    def _measure(self, q: QuadState, gimbal_roll: float, gimbal_pitch: float) -> NavState:
        if self.perfect:   # no draws, no arithmetic: the estimate IS the truth, bit for bit
            return NavState(q.t, q.p_W, q.v_W, q.rpy, gimbal_roll, gimbal_pitch, self._p_sigma)
        if self._t is not None and q.t > self._t:
            dt = q.t - self._t
            self._bias.step(dt)
            self._jitter.step(dt)
            self.att_bias = gauss_markov_step(self.att_bias, dt, self._att_sigma, self.p.att_bias_tau_s, self.rng)
        self._t = q.t
        n = self.rng.standard_normal(8)
        p = q.p_W + self._bias.value + self._jitter.value
        v = q.v_W + self._bias.rate + self._jitter.rate + self.p.vel_sigma_mps * n[0:3]
        rpy = q.rpy + self.att_bias + self._att_white * n[3:6]
        rpy[2] = frames.wrap_angle(rpy[2])
        return NavState(q.t, p, v, rpy, gimbal_roll + self._gimbal * n[6], gimbal_pitch + self._gimbal * n[7],
                        self._p_sigma)
