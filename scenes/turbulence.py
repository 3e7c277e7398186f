"""Dryden turbulence at low altitude (MIL-F-8785C, as MIL-HDBK-1797 restates it), seeded.

Continuous turbulence as seen by a vehicle moving through a frozen field (Taylor's
hypothesis: a spatial separation ``xi`` becomes the time lag ``tau = xi / V`` at airspeed
``V``). Low-altitude model (below 1000 ft), altitude ``h`` in ft (MIL-F-8785C, 3.7.2):

- scale lengths: ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``;
- intensities: ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``
  with ``W20`` the wind speed at 20 ft: light 15 kt, moderate 30 kt, severe 45 kt;
- axes: ``u`` along the mean wind's horizontal direction (East when calm), ``v`` the
  horizontal normal to it, ``w`` vertical (up, ENU);
- shaping filters (unit white noise in): ``H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)``
  and ``H_{v,w}(s) = sigma sqrt(L / (pi V)) (1 + sqrt(3) T s) / (1 + T s)^2``, ``T = L / V``,
  whose autocorrelations are Dryden's ``sigma^2 e^{-xi/L}`` (longitudinal) and
  ``sigma^2 (1 - xi / (2 L)) e^{-xi/L}`` (transverse).

Each filter is discretised exactly for its white-noise input (Van Loan's method: the
state's transition and its noise covariance over ``dt``), and its
output scaled so that the stationary variance is ``sigma^2`` to machine precision; the
state starts from its stationary distribution. ``V`` is the vehicle's airspeed, floored at
``airspeed_min_mps`` (the frozen-field picture fails for a vehicle at rest in the air;
chosen: 1 m/s), and taken in 5% steps (the discretisation is computed once per step
value and time step, and shared).
Choices (the handbook leaves them to the user): a fixed reference altitude for the scales
and intensities (``altitude_m``, 5 m: the tracking height; below 10 ft the handbook's
formulas are used at 10 ft), no rotational turbulence terms (a point-mass plant has no
use for them). Not modelled: the platform vehicle's own airflow.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..config import configclass, param

__all__ = ["DrydenConfig", "DrydenTurbulence", "dryden_parameters", "W20_KT"]

#: Wind speed at 20 ft per intensity [kt] (MIL-F-8785C, low altitude).
W20_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
_FT = 0.3048
_KT = 0.514444


@configclass
class DrydenConfig:
    """Dryden continuous turbulence (module doc); off by default."""

    enabled: bool = param(False, doc="add Dryden turbulence to the wind")
    intensity: str = param("light", choices=tuple(W20_KT), doc="W20 of MIL-F-8785C: light 15 kt, moderate 30 kt, "
                                                               "severe 45 kt (wind speed at 20 ft)")
    w20_mps: float | None = param(None, ge=0.0, le=60.0, doc="[m/s] wind speed at 20 ft instead of the intensity's")
    altitude_m: float = param(5.0, gt=0.0, le=300.0, doc="[m] reference altitude of the scale lengths and "
                                                         "intensities (chosen: the tracking height; >= 10 ft used)")
    airspeed_min_mps: float = param(1.0, gt=0.0, le=50.0, doc="[m/s] floor of the airspeed V in T = L / V (chosen)")


def dryden_parameters(cfg: DrydenConfig) -> dict:
    """Scale lengths [m] and intensities [m/s] of ``cfg`` (module doc's formulas)."""
    h = max(cfg.altitude_m / _FT, 10.0)
    w20 = cfg.w20_mps if cfg.w20_mps is not None else W20_KT[cfg.intensity] * _KT
    k = 0.177 + 0.000823 * h
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / k ** 0.4
    L_uv = h / k ** 1.2 * _FT
    return {"L_u": L_uv, "L_v": L_uv, "L_w": h * _FT, "sigma_u": sigma_uv, "sigma_v": sigma_uv, "sigma_w": sigma_w}


def _filter(T: float, transverse: bool):
    """Continuous (A, B, C) of 1 / (1 + T s) or (1 + sqrt(3) T s) / (1 + T s)^2."""
    if not transverse:
        return np.array([[-1.0 / T]]), np.array([[1.0]]), np.array([[1.0 / T]])
    A = np.array([[0.0, 1.0], [-1.0 / T ** 2, -2.0 / T]])
    return A, np.array([[0.0], [1.0]]), np.array([[1.0 / T ** 2, math.sqrt(3.0) / T]])


@lru_cache(maxsize=256)
def _discretise(T: float, transverse: bool, sigma: float, dt: float):
    """(A_d, chol(Q_d), C scaled to stationary std ``sigma``, stationary covariance)."""
    from scipy.linalg import expm, solve_discrete_lyapunov

    A, B, C = _filter(T, transverse)
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))   # Van Loan: exp([[-A, B B^T], [0, A^T]] dt)
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, B @ B.T, A.T
    E = expm(M * dt)
    Ad = E[n:, n:].T
    Qd = Ad @ E[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    P = solve_discrete_lyapunov(Ad, Qd)
    C = C * (sigma / math.sqrt((C @ P @ C.T).item()))
    return Ad, np.linalg.cholesky(Qd), C, P


class DrydenTurbulence:
    """Turbulence velocity (3,) [m/s] in W, advanced step by step (module doc)."""

    def __init__(self, cfg: DrydenConfig, mean_W, rng: np.random.Generator):
        self.cfg = cfg
        self.p = dryden_parameters(cfg)
        self._rng = rng
        m = np.asarray(mean_W, dtype=float)
        heading = math.atan2(m[1], m[0]) if math.hypot(m[0], m[1]) > 1e-9 else 0.0
        c, s = math.cos(heading), math.sin(heading)
        self.R_WT = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])   # columns: u, v, w axes in W
        self._key = None   # (airspeed step, dt) of the models in self._m
        self._m: list = []
        self._x: list[np.ndarray] | None = None

    def _models(self, V: float, dt: float):
        bucket = round(math.log(V) / math.log(1.05))   # V in 5% steps
        key = (bucket, dt)
        if key != self._key:
            self._key = key
            Vb = 1.05 ** bucket
            self._m = [_discretise(self.p[f"L_{a}"] / Vb, a != "u", self.p[f"sigma_{a}"], dt) for a in "uvw"]
        return self._m

    def advance(self, dt: float, airspeed_mps: float) -> np.ndarray:
        """Move the turbulence on by ``dt`` [s] at airspeed ``airspeed_mps``; its velocity in W."""
        V = max(float(airspeed_mps), self.cfg.airspeed_min_mps)
        models = self._models(V, dt)
        if self._x is None:   # the stationary distribution
            self._x = [np.linalg.cholesky(P) @ self._rng.standard_normal(len(P))
                       for _, _, _, P in models]
        else:
            self._x = [Ad @ x + L @ self._rng.standard_normal(len(x)) for (Ad, L, _, _), x in zip(models, self._x)]
        uvw = np.array([(C @ x)[0] for (_, _, C, _), x in zip(models, self._x)])
        return self.R_WT @ uvw
