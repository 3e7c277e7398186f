"""The autopilot's wind estimate: a Kalman filter on its own horizontal velocity and the wind.

The position controllers compensate the airframe's drag (:func:`alight.control.pid.attitude_from_acceleration`)
on the velocity they know, the navigation's ground velocity; the drag acts on the AIR
velocity. In still air the two agree; in a 5 m/s headwind behind a 10 m/s platform the
drag is that of 15 m/s, twice the compensated one (0.42 g against 0.22 g), and the PID's
integral takes seconds to hold the difference off: the vehicle trails the plan, and the
planner, which models the drag on the platform's ground speed, budgets the lean for the
wrong air speed. Autopilots estimate the wind for this (PX4's EKF2 fuses a multirotor drag
model; DJI's flight controller reports wind speed): here a linear Kalman filter on the
state ``x = [v_x, v_y, w_x, w_y]`` (the vehicle's horizontal ground velocity and the wind
in W), with the controller's own drag model, predicted every control step from the thrust
it commanded along the body z axis the navigation reports::

    v' = T (R_WB e_z)_xy - d(v - w),   d(u) = (c + q |u|) u,   w' = white noise

linearised about the estimate for the covariance (``d``'s Jacobian ``(c + q|u|) I + q u
u^T / |u|``), corrected by the navigation's velocity (white noise ``vel_sigma_mps``).
Every modelling error the controller makes (the world-frame drag fit against the plant's
body-frame drag, the thrust, the navigation's attitude bias: 0.5 deg is 0.09 m/s^2, a
0.2 m/s wind error at 10 m/s) lands in the estimate, which is what the compensation
needs, and what the planner takes for air speed: a drag fitted to the tilt alone, which
misses the thrust the body-z drag takes at speed (1.17 g asked at 20 m/s where the plant
needs 1.27 g), read as a 1.1 m/s headwind in still air there and made most landing plans
infeasible (the controller's drag is fitted to the thrust vector since 2026-12-24:
:class:`alight.control.pid.PositionControllerConfig`). Vertical wind is not estimated. Only the flight software's own signals enter:
the navigation's velocity and attitude, and its commanded thrust.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import configclass, param

__all__ = ["WindEstimateConfig", "WindEstimator"]


@configclass
class WindEstimateConfig:
    """The autopilot's wind estimate (module doc); the noise levels are chosen."""

    enabled: bool = param(True, doc="estimate the wind and compensate the drag on the air speed it gives (the "
                                    "controllers and the planner); False: the drag on the ground speed, the "
                                    "integral holding the rest")
    accel_sigma: float = param(0.3, gt=0.0, le=20.0,
                               doc="[m/s^2] white process noise of the horizontal acceleration model (thrust, "
                                   "attitude and drag-model errors; chosen)")
    wind_walk: float = param(3.0, gt=0.0, le=20.0,
                             doc="[m/s/sqrt(s)] random walk of the wind: 3.0 gives the least error against the "
                                 "true wind in a 5 m/s mean with light Dryden turbulence (1.08 / 0.93 m/s RMS head- "
                                 "/ crosswind against 1.51 / 1.33 with 0.5, the value before 2026-12-24, and 1.47 / "
                                 "1.41 with 8; tests/control/test_wind.py), its gusts followed, not only the mean; "
                                 "in still air the estimate is noisier (the speed preset's still-air flights: a median 1.07 m/s RMS "
                                 "against the true wind, 0.74 before; the Dryden cells 1.44, 1.65 before; with the "
                                 "drag fitted to the thrust vector, 2026-12-24, 1.01 and 1.39: at 20 m/s 1.05, "
                                 "1.53 with the old fit's bias)")
    vel_sigma: float = param(0.1, gt=0.0, le=10.0,
                             doc="[m/s] the navigation velocity's noise (the GNSS preset's vel_sigma_mps)")
    wind_sigma0: float = param(5.0, gt=0.0, le=50.0, doc="[m/s] the wind's prior standard deviation (prior mean 0)")
    max_wind_mps: float = param(25.0, gt=0.0, le=100.0,
                                doc="[m/s] the estimate is clipped to this speed (an airframe that flies at all "
                                    "flies in less)")


class WindEstimator:
    """The filter (module doc). ``update(dt, v_W, R_WB, thrust)`` once a control step with
    the navigation's velocity ``v_W`` (3,) [m/s] and attitude ``R_WB`` (3, 3) now and the
    thrust [m/s^2] commanded over the last ``dt`` [s]; :attr:`wind_W` (3,) [m/s] is the
    estimate (z = 0). ``drag_lin`` [1/s] and ``drag_quad`` [1/m]: the controller's
    horizontal drag model."""

    def __init__(self, cfg: WindEstimateConfig, drag_lin: float, drag_quad: float):
        self.cfg = cfg
        self.c, self.q = float(drag_lin), float(drag_quad)
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self._f = np.zeros(2)

    @property
    def wind_W(self) -> np.ndarray:
        if self.x is None:
            return np.zeros(3)
        return np.array([self.x[2], self.x[3], 0.0])

    @property
    def wind_sigma(self) -> float:
        """[m/s] the larger standard deviation of the wind estimate's two axes (inf before the first update)."""
        return math.inf if self.P is None else float(math.sqrt(max(self.P[2, 2], self.P[3, 3])))

    def _drag(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d(u) (2,) and its Jacobian (2, 2) for the air velocity ``u`` (2,)."""
        s = float(math.hypot(u[0], u[1]))
        k = self.c + self.q * s
        J = k * np.eye(2) + (self.q * np.outer(u, u) / s if s > 1e-9 else 0.0)
        return k * u, J

    def update(self, dt: float, v_W, R_WB, thrust: float) -> np.ndarray:
        """Predict over ``dt`` [s] with the force of the last step, correct with ``v_W``, and
        keep the force ``thrust (R_WB e_z)_xy`` for the next step. Returns :attr:`wind_W`."""
        cfg = self.cfg
        z = np.asarray(v_W, dtype=float)[:2]
        if self.x is None:
            self.x = np.array([z[0], z[1], 0.0, 0.0])
            self.P = np.diag([cfg.vel_sigma ** 2] * 2 + [cfg.wind_sigma0 ** 2] * 2)
        else:
            if not (dt > 0.0 and math.isfinite(dt)):
                raise ValueError(f"WindEstimator.update: dt must be > 0, got {dt!r}")
            v, w = self.x[:2], self.x[2:]
            d, J = self._drag(v - w)
            F = np.eye(4)
            F[:2, :2] -= dt * J
            F[:2, 2:] = dt * J
            self.x = np.concatenate([v + dt * (self._f - d), w])
            Q = np.diag([cfg.accel_sigma ** 2 * dt] * 2 + [cfg.wind_walk ** 2 * dt] * 2)
            self.P = F @ self.P @ F.T + Q
            S = self.P[:2, :2] + cfg.vel_sigma ** 2 * np.eye(2)
            K = self.P[:, :2] @ np.linalg.inv(S)              # H = [I 0]: the velocity is measured
            self.x = self.x + K @ (z - self.x[:2])
            self.P = (np.eye(4) - K @ np.eye(2, 4)) @ self.P
            self.P = 0.5 * (self.P + self.P.T)
            sp = float(math.hypot(self.x[2], self.x[3]))
            if sp > cfg.max_wind_mps:
                self.x[2:] *= cfg.max_wind_mps / sp
        self._f = float(thrust) * np.asarray(R_WB, dtype=float)[:2, 2]
        return self.wind_W
