"""Landing trajectory planner: the paper's 2-D optimal-control problem (eqs. 16-29).

Choi, Brown, Waslander, "Autonomous Quadrotor Landing on a Moving Platform in
Outdoor Environments", plan the descent as a 2-D point-mass problem in the vertical
plane through the platform's direction of travel, in a frame moving with the
platform. This module is CasADi's only adapter: its inputs and outputs are numpy
arrays and frozen dataclasses; CasADi types never leave it.

Frame L (landing frame)
    Origin at the tag centre on the deck top, predicted to move with the platform's
    constant velocity ``v_platform * e_heading``; x along the platform heading
    (forward), z up; the 2-D plane is x-z (the lateral y offset is left to the
    position PID). Coordinates are target-relative, so a re-plan from an updated
    estimate continues the previous plan: ``x, z`` are the quadrotor body origin's
    forward and vertical offset from the tag, ``xdot, zdot`` its velocity relative
    to the platform. :class:`LandingFrame` converts to and from W.

Model (the paper's, with drag on the quadrotor's *air* speed)
    State ``[x, xdot, z, zdot]``, inputs ``u = [a_z, theta]``: collective thrust
    acceleration [m/s^2] along the body z axis and pitch [rad]::

        xddot = a_z sin(theta) - d0 - c xdot
        zddot = a_z cos(theta) - g' - c_z zdot

    with ``g' = g + n_4 vp^4`` (:func:`g_model`: the body-frame drag's vertical part in
    level forward flight at the platform's air speed, held over the plan like ``d0``; 0.85
    m/s^2 at 20 m/s; held, it is off by its slope 4 n_4 vp^3 xdot, 0.14 m/s^2 at 2 m/s
    relative on a 14 m/s deck, 0.34 on a 20 m/s one, which the PID's integral takes; the
    crosswind's share is not in it either: the plan sees the air along the track), where
    ``d0 + c xdot`` is the horizontal drag ``(c_x + q_x |va|) va`` on the air
    speed ``va = xdot + v_platform``, linearised about the platform's speed
    (``d0 = (c_x + q_x |vp|) vp``, ``c = c_x + 2 q_x |vp|``): during a landing the
    relative speed is small (at 2 m/s relative on a 14 m/s platform the error is q_x 2^2,
    0.047 m/s^2 against 3.5 m/s^2 of drag: 1.3 %), and the
    model stays linear, so its flow stays exact (below).

    Sign convention: positive theta tilts the thrust forward (+x), i.e. a positive
    FLU pitch (rotation about the body's left-pointing y axis, nose down)
    accelerates forward, as in :func:`alight.scenes.quadrotor.attitude_from_acceleration`
    and :func:`alight.frames.rpy_to_R`. Drag acts on the velocity relative to the
    (still) air, ``xdot + v_platform``; the drag coefficients default to those of
    the plant (:mod:`alight.scenes.plant`).

Transcription: direct multiple shooting on N intervals of dt = T / N
    Decision vector, stage-interleaved for a banded KKT matrix:
    ``w = [X_0, U_0, X_1, U_1, ..., X_{N-1}, U_{N-1}, X_N]`` (6 N + 4 values).
    The inputs are held constant over each interval (zero-order hold), and for
    constant inputs the model is linear, so the shooting map is its *exact* flow
    (no integration error)::

        e = exp(-c dt),  phi1 = (1 - e) / c,  phi2 = (dt - phi1) / c
        v+ = e v + phi1 f,   p+ = p + phi1 v + phi2 f
        (c = 0:  phi1 = dt,  phi2 = dt^2 / 2)

    with ``c`` the linearised drag's slope and the forcing ``f = a_z sin(theta) - d0`` for x and
    ``f = a_z cos(theta) - g'`` for z (``g'``: :func:`g_model`). Constraints (eqs. 20-29): the defects
    ``X_{k+1} - F(X_k, U_k) = 0``; ``X_0`` = start and ``X_N`` = end (through equal
    bounds); ``a_z in [a_z_min, a_z_max]``, ``|theta| <= theta_max``,
    ``zdot >= zdot_min`` (descent speed) and ``z >= min(z_start, z_end)`` for the
    interior states.

Cost (eqs. 17-19), as time integrals so weights do not depend on N or T::

    J = dt * sum_{k=1}^{N-1} w_path d_k^2            d_k: distance of (x_k, z_k) from the
      + dt * sum_{k=0}^{N-1} w_input |f(u_k) - f_h|^2     straight start-end line
      + sum_{k=1}^{N-1} w_rate |u_k - u_{k-1}|^2 / dt

    The input cost (``input_cost = "thrust"``, the default since 2026-12-24) is the
    thrust vector's distance from the one that holds the platform's pace in the air:
    ``f(u) = a_z [sin theta, cos theta]``, ``f_h = [d0, g']`` (the drag at the air speed,
    and gravity with the drag's vertical part, :func:`g_model`; hover in still air on a still
    platform). The paper calls the term "input"
    and prints no form; this one is the choice of a careful engineer, measured: the
    alternative ``"hover"``, ``|[a_z - g, theta]|^2`` (the default before), charged a lower
    thrust but not a tilt, so its plans descended by TILTING (35 deg on the first step of a
    still-air 10 m/s landing, the thrust's vertical part lost sideways), made 83 % of its
    along-track way in the first second and went back 3 cm, and each re-plan reversed the
    last (+-0.7 m/s along the track in still air; measured in the loop, bench/RESULTS.md
    2026-12-24). The literal
    ``|u|^2`` (``"literal"``, kept for comparison) rewards dropping thrust, pulling a_z
    towards 0 against the dynamics, and scales far worse (bench/bench_planner.py).

Solvers
    Built once per N as parametrised ``nlpsol`` (parameters: line point and
    normal, dt, the three weights, v_platform). The problem has several local
    optima (mirror images exist; with the hover input cost, before 2026-12-24, the best
    plans tilted hard on the first step) and,
    without drag, ``theta = 0`` is a saddle point that SLSQP and a cold SQP stop
    on, so a cold solve starts Ipopt from a straight-line seed with a small tilt
    towards the goal (:func:`seed_guess`). A re-plan warm-starts ``sqpmethod``
    with ``qrqp`` from the previous plan (resampled in time) and its multipliers,
    with bound multipliers below 1e-6 zeroed (left at ~1e-9 they made qrqp
    100-550x slower); it falls back to a warm, then a cold Ipopt, and finally
    returns a :class:`Plan` with ``success=False`` and the reason, so the caller
    can keep tracking/hovering and log why. Every returned plan is re-checked in
    numpy (defects, bounds, endpoints) before it is called a success.

Baseline
    :func:`solve_slsqp` solves the same problem and transcription with
    ``scipy.optimize.minimize(method="SLSQP")``, as the authors' code did
    (finite-difference gradients, ``jac="2-point"``), or with exact gradients
    (``jac="analytic"``, CasADi's derivatives of the NLP) for a fairer comparison.

One definition
    The model, its exact flow and the cost are written once, over an array
    namespace (floats, numpy arrays, CasADi symbols): the NLP that Ipopt and
    sqpmethod solve, the numpy checks and plan sampling, and the SLSQP baseline
    all evaluate the same functions (section "the model, written once").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import numpy as np

from ..config import configclass, param

__all__ = [
    "NX",
    "NU",
    "PlannerConfig",
    "PlanRequest",
    "WarmStart",
    "Plan",
    "PlanSample",
    "LandingFrame",
    "Planner",
    "horizon_for",
    "seed_guess",
    "shoot",
    "shoot_jacobians",
    "rollout",
    "cost_terms",
    "check_plan",
    "plan_sample",
    "solve_slsqp",
]

NX = 4  #: state [x, xdot, z, zdot]
NU = 2  #: input [a_z, theta]
_NS = NX + NU


# --------------------------------------------------------------------------- config


@configclass
class PlannerConfig:
    """Planner settings; each doc says where its number came from. "Prototype" is a
    public script of this planner (scipy SLSQP on the same state and inputs, forward
    Euler at dt = 0.1 s, g = 10): a_z in [0, 20], |theta| <= 30 deg, zdot >= -0.5,
    drag 0.5 / 0.2. The brief gives the authors' bounds as a_z in [0, 20] m/s^2 and
    |theta| <= 60 deg."""

    n_steps: int = param(50, ge=2, le=1000, doc="N shooting intervals (the brief's N = 50)")
    g: float = param(9.81, gt=0.0, doc="[m/s^2] gravity")
    drag_x: float = param(0.087, ge=0.0, le=10.0,
                          doc="[1/s] linear drag on the horizontal air speed: the flight software's identified "
                              "model (control.pid.PositionControllerConfig.drag_xy: a fit to the plant's steady "
                              "level-flight thrust vector; a public prototype of this planner used a linear 0.5, "
                              "the paper prints no value)")
    drag_x_quad: float = param(0.0118, ge=0.0, le=10.0,
                               doc="[1/m] quadratic drag on the horizontal air speed (that fit), linearised about "
                                   "the platform's speed (module doc)")
    drag_down_x4: float = param(5.3e-6, ge=0.0, le=1.0,
                                doc="[s^2/m^3] the body-frame drag's vertical part in forward flight "
                                    "(PositionControllerConfig.drag_down_xy4, that fit): the model's gravity is "
                                    "g + drag_down_x4 v_platform^4 (at the platform's air speed, held over the "
                                    "plan: 0.85 m/s^2 at 20 m/s; :func:`g_model`)")
    drag_z: float = param(0.2, ge=0.0, le=10.0, doc="[1/s] linear drag on the vertical speed (the plant's body-z "
                                                   "linear drag; its quadratic part is left out: |zdot| <= 2 m/s)")
    a_z_min: float = param(0.0, ge=0.0, doc="[m/s^2] least thrust acceleration (authors, prototype: 0)")
    a_z_max: float = param(20.0, gt=0.0, le=100.0, doc="[m/s^2] most thrust acceleration (authors, prototype: 20, about 2 g)")
    theta_max_deg: float = param(35.0, gt=0.0, lt=90.0, doc="[deg] pitch bound |theta|: the M100's 35 deg tilt limit "
                                                              "(the authors per the brief: 60; the prototype used 30)")
    zdot_min: float = param(-2.0, lt=0.0, doc="[m/s] fastest descent, zdot >= zdot_min (chosen: 2 m/s; the prototype used "
                                                "0.5, which makes a 4 m descent take 8 s)")
    w_path: float = param(1.0, ge=0.0, doc="[1/(m^2 s)] weight of the squared distance from the start-end line "
                                          "(chosen here, the paper gives no numbers)")
    w_input: float = param(0.1, ge=0.0, doc="weight of the input cost (input_cost; chosen here; kept at the hover "
                                            "cost's 0.1 when the thrust cost came: a tilt now costs ~a_z^2 theta^2, "
                                            "~100x the hover cost's theta^2, on purpose: a tilt moves the thrust "
                                            "as much as a thrust change does)")
    w_rate: float = param(0.1, ge=0.0, doc="weight of |du/dt|^2 (chosen here)")
    input_cost: str = param("thrust", choices=("thrust", "hover", "literal"),
                            doc="input cost (module doc): the thrust vector's distance from the one holding the "
                                "platform's pace in the air (since 2026-12-24); |[a_z - g, theta]|^2 from hover "
                                "(before: its plans descended by tilting); or the literal |[a_z, theta]|^2 "
                                "(kept for comparison: bench/bench_planner.py)")
    seed_tilt_deg: float = param(3.0, ge=0.0, lt=30.0,
                                 doc="[deg] tilt towards the goal in the cold seed: theta = 0 is a saddle "
                                     "point without drag")
    feas_tol: float = param(1e-6, gt=0.0, le=1e-2, doc="[m, m/s] largest defect or bound violation of a successful plan")
    ipopt_tol: float = param(1e-8, gt=0.0, doc="Ipopt's tol")
    ipopt_max_iter: int = param(300, ge=1, doc="Ipopt iteration limit")
    sqp_max_iter: int = param(10, ge=1, doc="sqpmethod iteration limit for a warm re-plan: a good warm start "
                                            "takes 2-5; on a hard case (hover start, 44 deg first tilt) 15 "
                                            "iterations took 190 ms where falling back to Ipopt after 10 took "
                                            "24 ms in all (measured)")
    sqp_tol: float = param(1e-8, gt=0.0, doc="sqpmethod tol_pr and tol_du")
    lam_zero_below: float = param(1e-6, ge=0.0,
                                  doc="bound multipliers below this are zeroed before a warm qrqp start "
                                      "(measured: ~1e-9 left in made it 100-550x slower)")
    descent_speed: float = param(1.0, gt=0.0, doc="[m/s] nominal descent speed for horizon_for (half the bound)")
    approach_speed: float = param(2.0, gt=0.0, doc="[m/s] nominal relative horizontal speed for horizon_for")
    t_min: float = param(2.0, gt=0.0, doc="[s] shortest horizon from horizon_for")

    def __post_init__(self):
        if self.a_z_min >= self.a_z_max:
            raise ValueError(f"a_z_min ({self.a_z_min}) must be below a_z_max ({self.a_z_max})")
        if self.drag_x_quad > 0.0 and self.drag_x == 0.0:
            raise ValueError("drag_x_quad > 0 needs drag_x > 0 (the linearised drag's slope must stay positive)")

    @property
    def theta_max(self) -> float:
        return math.radians(self.theta_max_deg)


# --------------------------------------------------------------------------- inputs / outputs


def g_model(cfg: PlannerConfig, v_platform):
    """[m/s^2] the model's gravity at the platform's air speed ``v_platform`` [m/s] (a float or a
    CasADi symbol): ``g`` plus the body-frame drag's vertical part in forward flight,
    ``drag_down_x4 v_platform^4``, which the thrust holds as it holds gravity (linearised, as the
    horizontal drag is, about the platform's speed: the relative speed's share is left out)."""
    v2 = v_platform * v_platform
    return cfg.g + cfg.drag_down_x4 * v2 * v2


def _vec(name: str, v, n: int) -> np.ndarray:
    a = np.array(v, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} values, got shape {np.shape(v)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite value in {a.tolist()}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PlanRequest:
    """One planning problem in the landing frame L (module doc).

    start, end (4,): ``[x, xdot, z, zdot]`` [m, m/s, m, m/s] of the quadrotor body
    origin relative to the tag (end: the predicted deck position with matched
    velocity, ``[0, 0, h, 0]``). horizon [s]: T. v_platform [m/s]: platform speed
    (enters only the drag: the air speed along the heading where the wind is estimated,
    :func:`alight.control.landing.landing_request`). t0 [s]: time of ``start`` (plan times are t0 + k dt).
    weights: optional (w_path, w_input, w_rate) overriding the config's.
    """

    start: np.ndarray
    end: np.ndarray
    horizon: float
    v_platform: float = 0.0
    t0: float = 0.0
    weights: tuple[float, float, float] | None = None

    def __post_init__(self):
        object.__setattr__(self, "start", _vec("PlanRequest.start", self.start, NX))
        object.__setattr__(self, "end", _vec("PlanRequest.end", self.end, NX))
        if not (math.isfinite(self.horizon) and self.horizon > 0.0):
            raise ValueError(f"PlanRequest.horizon: must be a positive number of seconds, got {self.horizon!r}")
        for name in ("v_platform", "t0"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"PlanRequest.{name}: non-finite value {getattr(self, name)!r}")
        if self.weights is not None:
            w = tuple(float(x) for x in self.weights)
            if len(w) != 3 or any(not math.isfinite(x) or x < 0 for x in w):
                raise ValueError(f"PlanRequest.weights: need 3 finite values >= 0, got {self.weights!r}")
            object.__setattr__(self, "weights", w)


@dataclass(frozen=True, eq=False)
class WarmStart:
    """Opaque solver state of a plan for warm re-plans: primal ``w`` (6N+4,), and
    multipliers ``lam_x`` (6N+4,), ``lam_g`` (4N,)."""

    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned landing in frame L.

    t (N+1,) [s] node times (t0 + k dt); x, xdot, z, zdot (N+1,) node states
    [m, m/s]; a_z [m/s^2], theta [rad] (N,): inputs held over [t_k, t_k+1).
    cost: J; solver: "ipopt", "sqpmethod", "slsqp" or "none"; solve_time_s: wall
    time of the solve(s) [s] (fallbacks included); success: solver converged and
    the plan passed :func:`check_plan`; reason: "" or why not; iterations: solver
    iterations; max_violation: largest defect/bound/endpoint violation [m, m/s];
    v_platform, drag_x, drag_x_quad, drag_z, g: the model it was planned with (for sampling;
    ``g`` is the model's gravity :func:`g_model`, the forward-flight downforce included).
    """

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    a_z: np.ndarray
    theta: np.ndarray
    cost: float
    solver: str
    solve_time_s: float
    success: bool
    reason: str
    iterations: int = 0
    max_violation: float = float("nan")
    v_platform: float = 0.0
    drag_x: float = 0.0
    drag_x_quad: float = 0.0
    drag_z: float = 0.0
    g: float = 9.81
    request: PlanRequest | None = None
    warm: WarmStart | None = field(default=None, repr=False)

    @property
    def n_steps(self) -> int:
        return int(self.a_z.size)

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    @property
    def states(self) -> np.ndarray:
        """(N+1, 4) node states."""
        return np.column_stack([self.x, self.xdot, self.z, self.zdot])

    @property
    def inputs(self) -> np.ndarray:
        """(N, 2) inputs."""
        return np.column_stack([self.a_z, self.theta])


@dataclass(frozen=True)
class PlanSample:
    """The plan at one time: state in L [m, m/s], held inputs [m/s^2, rad], and the
    resulting acceleration in L ``xddot, zddot`` [m/s^2] (drag included)."""

    x: float
    xdot: float
    z: float
    zdot: float
    a_z: float
    theta: float
    xddot: float
    zddot: float


@dataclass(frozen=True)
class LandingFrame:
    """Frame L anchored at time ``t0`` [s]: tag centre ``p_W0`` (3,) [m] in W,
    platform heading [rad] and speed ``v_platform`` [m/s] (held constant)."""

    t0: float
    p_W0: tuple[float, float, float]
    heading: float
    v_platform: float

    @property
    def e_x(self) -> np.ndarray:
        return np.array([math.cos(self.heading), math.sin(self.heading), 0.0])

    def origin_W(self, t: float) -> np.ndarray:
        """Origin of L in W (3,) [m] at time t [s]."""
        return np.asarray(self.p_W0, dtype=float) + self.v_platform * (t - self.t0) * self.e_x

    def state_from_W(self, t: float, p_W: np.ndarray, v_W: np.ndarray) -> np.ndarray:
        """Planner state ``[x, xdot, z, zdot]`` (4,) of a body at p_W, v_W (3,) in W at t."""
        d = np.asarray(p_W, dtype=float) - self.origin_W(t)
        ex = self.e_x
        v = np.asarray(v_W, dtype=float)
        return np.array([d @ ex, v @ ex - self.v_platform, d[2], v[2]])

    def p_W(self, t: float, x: float, z: float) -> np.ndarray:
        """Point (x, z) of L in W (3,) [m] at time t (lateral offset 0)."""
        return self.origin_W(t) + x * self.e_x + np.array([0.0, 0.0, z])

    def v_W(self, xdot: float, zdot: float) -> np.ndarray:
        """Velocity (3,) [m/s] in W of a relative velocity (xdot, zdot) in L."""
        return (xdot + self.v_platform) * self.e_x + np.array([0.0, 0.0, zdot])


# --------------------------------------------------------------------------- the model, written once
#
# _accel (the model), _phis and _flow (its exact flow), _hold_thrust and _hold_inputs (its
# hover-and-drag thrust and inputs) and _cost (J) are the only definitions of the dynamics
# and the cost.
# They are written over an array namespace ``xp``: ``math`` for floats, :data:`_NP`
# for numpy arrays (shoot, rollout, cost_terms, check_plan, plan_sample, seed_guess,
# SLSQP's cost and defects), the ``casadi`` module for the NLP's symbols (:func:`_nlp`:
# Ipopt, sqpmethod, SLSQP's exact gradients, shoot_jacobians). Evaluating the CasADi
# expressions as a casadi.Function for the numpy uses instead was measured slower:
# 35-45 us a call for one state against 9.6 us (plan_sample, every control tick),
# 92 us against 19 us for 50 states (check_plan).

# numpy arrays; dt and the model constants stay floats, so the scalar functions are
# math's (np.exp rounds differently from math.exp in the last bit)
_NP = SimpleNamespace(sin=np.sin, cos=np.cos, hypot=np.hypot, atan2=np.arctan2, exp=math.exp, fabs=abs,
                      expm1=math.expm1, sumsqr=lambda v: float(v @ v))


def _xdrag(v_platform, cx: float, cq: float, xp):
    """``(c, d0)``: the horizontal drag on the air speed ``xdot + v_platform``,
    ``(cx + cq |va|) va``, linearised about the platform's speed (xdot = 0):
    ``d0 + c xdot`` with ``d0 = (cx + cq |vp|) vp`` and ``c = cx + 2 cq |vp|`` (module
    doc). Exact when ``cq = 0``."""
    if cq == 0.0:
        return cx, cx * v_platform
    s = xp.fabs(v_platform)
    return cx + 2.0 * cq * s, (cx + cq * s) * v_platform


def _accel(xdot, zdot, a_z, theta, v_platform, cx: float, cq: float, cz: float, g: float, xp):
    """The model (module doc): ``(xddot, zddot)`` [m/s^2] at relative velocity
    (xdot, zdot) [m/s] under inputs a_z [m/s^2], theta [rad]."""
    c, d0 = _xdrag(v_platform, cx, cq, xp)
    return a_z * xp.sin(theta) - d0 - c * xdot, a_z * xp.cos(theta) - g - cz * zdot


def _phis(c: float, dt, xp):
    """(e, phi1, phi2) of the exact ZOH flow of v' = f - c v over dt (module doc)."""
    if isinstance(c, (int, float)) and c == 0.0:   # (a CasADi symbol is never 0: cx > 0 when cq > 0)
        return 1.0, dt, 0.5 * dt * dt
    e = xp.exp(-c * dt)
    phi1 = -xp.expm1(-c * dt) / c
    return e, phi1, (dt - phi1) / c


def _flow(X, U, dt, v_platform, cx: float, cq: float, cz: float, g: float, xp):
    """Exact flow of the model over ``dt`` [s] with the inputs held (module doc).

    X = (x, xdot, z, zdot), U = (a_z, theta): components, elementwise (floats,
    numpy arrays or CasADi symbols). Returns the next state's four components.
    """
    x, xdot, z, zdot = X
    ex, p1x, p2x = _phis(_xdrag(v_platform, cx, cq, xp)[0], dt, xp)
    ez, p1z, p2z = _phis(cz, dt, xp)
    fx, fz = _accel(0.0, 0.0, U[0], U[1], v_platform, cx, cq, cz, g, xp)   # the forcing f: v' = f - c v
    return x + p1x * xdot + p2x * fx, ex * xdot + p1x * fx, z + p1z * zdot + p2z * fz, ez * zdot + p1z * fz


def _hold_thrust(xdot, zdot, v_platform, cx: float, cq: float, cz: float, g: float, xp):
    """The thrust vector ``(fx, fz)`` [m/s^2] (along x, along z) that holds the relative
    velocity (xdot, zdot) against gravity and drag (where :func:`_accel` is zero)."""
    c, d0 = _xdrag(v_platform, cx, cq, xp)
    return d0 + c * xdot, g + cz * zdot


def _hold_inputs(xdot, zdot, v_platform, cx: float, cq: float, cz: float, g: float, xp):
    """Inputs ``(a_z, theta)`` of :func:`_hold_thrust`'s thrust vector."""
    fx, fz = _hold_thrust(xdot, zdot, v_platform, cx, cq, cz, g, xp)
    return xp.hypot(fx, fz), xp.atan2(fx, fz)


def _cost(x, z, a_z, theta, line, dt, weights, u_ref, xp):
    """Terms ``(path, input, rate)`` of J (module doc) of the interior nodes' x, z
    (k = 1..N-1) and the inputs a_z, theta (k = 0..N-1); ``line`` = (point, normal)
    of the start-end line, ``weights`` = (w_path, w_input, w_rate), ``u_ref`` what the
    input cost is measured from (:func:`_u_ref`)."""
    (lx, lz), (nx_, nz_) = line
    w_path, w_input, w_rate = weights
    d = (x - lx) * nx_ + (z - lz) * nz_
    path = w_path * dt * xp.sumsqr(d)
    kind, r0, r1 = u_ref
    if kind == "thrust":   # the thrust vector [m/s^2] (along x, along z) from the trim's
        inp = w_input * dt * (xp.sumsqr(a_z * xp.sin(theta) - r0) + xp.sumsqr(a_z * xp.cos(theta) - r1))
    else:                  # the inputs (a_z [m/s^2], theta [rad]) from (r0, 0)
        inp = w_input * dt * (xp.sumsqr(a_z - r0) + xp.sumsqr(theta))
    rate = w_rate * (xp.sumsqr(a_z[1:] - a_z[:-1]) + xp.sumsqr(theta[1:] - theta[:-1])) / dt
    return path, inp, rate


def _shoot_raw(X, U, dt: float, v_platform: float, cx: float, cq: float, cz: float, g: float) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    nxt = _flow([X[..., i] for i in range(NX)], (U[..., 0], U[..., 1]), dt, v_platform, cx, cq, cz, g, _NP)
    out = np.empty(np.broadcast_shapes(X.shape, U.shape[:-1] + (NX,)))
    for i, c in enumerate(nxt):
        out[..., i] = c
    return out


def shoot(X: np.ndarray, U: np.ndarray, dt: float, v_platform: float, cfg: PlannerConfig) -> np.ndarray:
    """Exact flow over one interval for states X (..., 4) and held inputs U (..., 2); returns (..., 4)."""
    return _shoot_raw(X, U, dt, v_platform, cfg.drag_x, cfg.drag_x_quad, cfg.drag_z, g_model(cfg, v_platform))


def shoot_jacobians(U: np.ndarray, dt: float, cfg: PlannerConfig,
                    v_platform: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of :func:`shoot` at platform speed ``v_platform`` [m/s]: A = dF/dX (4, 4)
    (constant in X and U) and B = dF/dU (..., 4, 2),
    by CasADi's algorithmic derivatives of :func:`_flow`."""
    import casadi as ca

    U = np.asarray(U, dtype=float)
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    F = ca.vertcat(*_flow(ca.vertsplit(x), ca.vertsplit(u), dt, float(v_platform), cfg.drag_x, cfg.drag_x_quad,
                          cfg.drag_z, g_model(cfg, float(v_platform)), ca))
    jac = ca.Function("shoot_jacobians", [u], [ca.jacobian(F, x), ca.jacobian(F, u)])
    A = jac(np.zeros(NU))[0].full()
    B = np.array([jac(uk)[1].full() for uk in U.reshape(-1, NU)]).reshape(U.shape[:-1] + (NX, NU))
    return A, B


def rollout(x0: np.ndarray, U: np.ndarray, dt: float, v_platform: float, cfg: PlannerConfig) -> np.ndarray:
    """States (N+1, 4) from x0 (4,) under inputs U (N, 2) held over dt each."""
    X = [np.asarray(x0, dtype=float)]
    for u in np.asarray(U, dtype=float):
        X.append(shoot(X[-1], u, dt, v_platform, cfg))
    return np.array(X)


def _line(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point (2,) and unit normal (2,) of the start-end line in (x, z); zero normal
    when the two coincide (no path cost then)."""
    p0 = np.array([start[0], start[2]])
    d = np.array([end[0], end[2]]) - p0
    n = np.hypot(d[0], d[1])
    normal = np.array([-d[1], d[0]]) / n if n > 1e-9 else np.zeros(2)
    return p0, normal


def _u_ref(cfg: PlannerConfig, v_platform, xp) -> tuple:
    """What the input cost is measured from (``input_cost``; module doc): ``("thrust", d0,
    g)``, the thrust vector that holds the platform's pace in the air (the drag ``d0`` at
    the air speed ``v_platform``, and gravity); else ``("inputs", a_ref, 0)`` with a_ref g
    (hover) or 0 (literal)."""
    if cfg.input_cost == "thrust":
        return ("thrust", *_hold_thrust(0.0, 0.0, v_platform, cfg.drag_x, cfg.drag_x_quad, cfg.drag_z,
                                        g_model(cfg, v_platform), xp))
    return "inputs", (cfg.g if cfg.input_cost == "hover" else 0.0), 0.0


def _weights(req: PlanRequest, cfg: PlannerConfig) -> tuple[float, float, float]:
    return req.weights if req.weights is not None else (cfg.w_path, cfg.w_input, cfg.w_rate)


def cost_terms(X: np.ndarray, U: np.ndarray, req: PlanRequest, cfg: PlannerConfig) -> dict[str, float]:
    """Cost of states X (N+1, 4), inputs U (N, 2): ``{"path", "input", "rate", "total"}``."""
    X, U = np.asarray(X, float), np.asarray(U, float)
    N = U.shape[0]
    path, inp, rate = _cost(X[1:N, 0], X[1:N, 2], U[:, 0], U[:, 1], _line(req.start, req.end), req.horizon / N,
                            _weights(req, cfg), _u_ref(cfg, req.v_platform, _NP), _NP)
    return {"path": path, "input": inp, "rate": rate, "total": path + inp + rate}


def horizon_for(start: np.ndarray, end: np.ndarray, cfg: PlannerConfig = PlannerConfig()) -> float:
    """A horizon T [s] for going from ``start`` to ``end`` (4,) at the nominal speeds:
    ``max(t_min, |dz| / descent_speed, |dx| / approach_speed)`` (as the authors'
    code picked its number of steps from the platform speed and a descent rate)."""
    dx = abs(float(end[0]) - float(start[0]))
    dz = abs(float(end[2]) - float(start[2]))
    return max(cfg.t_min, dz / cfg.descent_speed, dx / cfg.approach_speed)


def _index(N: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions in w (stage-interleaved, module doc) of X (N+1, 4) and of U (N, 2)."""
    k = np.arange(N + 1)[:, None] * _NS
    return k + np.arange(NX), k[:N] + NX + np.arange(NU)


def _pack(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    N = U.shape[0]
    ix, iu = _index(N)
    w = np.empty(_NS * N + NX)
    w[ix] = X
    w[iu] = U
    return w


def _unpack(w: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    ix, iu = _index(N)
    w = np.asarray(w, dtype=float).reshape(-1)
    return w[ix], w[iu]


def seed_guess(req: PlanRequest, cfg: PlannerConfig, N: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cold-start guess (X (N+1, 4), U (N, 2)): positions on the straight line at
    constant speed, velocities blending from the start's to the line speed to the
    end's, and the inputs that hold the line speed against gravity and drag with a
    small extra tilt ``seed_tilt_deg`` towards the goal (theta = 0 is a saddle
    point without drag, and a tilt breaks the mirror symmetry)."""
    N = cfg.n_steps if N is None else N
    s = np.linspace(0.0, 1.0, N + 1)
    a, b = req.start, req.end
    T = req.horizon
    X = np.empty((N + 1, NX))
    X[:, 0] = a[0] + s * (b[0] - a[0])
    X[:, 2] = a[2] + s * (b[2] - a[2])
    vx, vz = (b[0] - a[0]) / T, (b[2] - a[2]) / T
    ramp = np.minimum(1.0, np.minimum(s, 1.0 - s) * 5.0)   # 0 at the ends, 1 after 20 %
    X[:, 1] = np.where(s < 0.5, a[1], b[1]) * (1 - ramp) + vx * ramp
    X[:, 3] = np.where(s < 0.5, a[3], b[3]) * (1 - ramp) + vz * ramp
    X[:, 3] = np.maximum(X[:, 3], cfg.zdot_min * 0.9)
    xm = 0.5 * (X[:-1] + X[1:])
    az, th = _hold_inputs(xm[:, 1], xm[:, 3], req.v_platform, cfg.drag_x, cfg.drag_x_quad, cfg.drag_z,
                          g_model(cfg, req.v_platform), _NP)
    direction = 1.0 if b[0] - a[0] >= 0.0 else -1.0
    th = np.clip(th + direction * math.radians(cfg.seed_tilt_deg), -0.9 * cfg.theta_max, 0.9 * cfg.theta_max)
    az = np.clip(az, cfg.a_z_min, cfg.a_z_max)
    U = np.column_stack([az, th])
    return X, U


def _bounds(req: PlanRequest, cfg: PlannerConfig, N: int) -> tuple[np.ndarray, np.ndarray]:
    inf = np.inf
    z_lo = min(req.start[2], req.end[2])
    xlo = np.array([-inf, -inf, z_lo, cfg.zdot_min])
    xhi = np.array([inf, inf, inf, inf])
    ulo = np.array([cfg.a_z_min, -cfg.theta_max])
    uhi = np.array([cfg.a_z_max, cfg.theta_max])
    lb = np.concatenate([np.tile(np.concatenate([xlo, ulo]), N), xlo])
    ub = np.concatenate([np.tile(np.concatenate([xhi, uhi]), N), xhi])
    lb[:NX] = ub[:NX] = req.start
    lb[_NS * N:] = ub[_NS * N:] = req.end
    return lb, ub


def check_plan(X: np.ndarray, U: np.ndarray, req: PlanRequest, cfg: PlannerConfig) -> float:
    """Largest violation [m, m/s, m/s^2, rad] of a candidate: defects, bounds, endpoints."""
    X, U = np.asarray(X, float), np.asarray(U, float)
    N = U.shape[0]
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
        return float("inf")
    dt = req.horizon / N
    defect = np.abs(X[1:] - shoot(X[:-1], U, dt, req.v_platform, cfg)).max()
    lb, ub = _bounds(req, cfg, N)
    w = _pack(X, U)
    bound = max(0.0, float(np.max(lb - w)), float(np.max(w - ub)))
    return max(float(defect), bound)


def plan_sample(plan: Plan, t: float) -> PlanSample:
    """The plan at absolute time ``t`` [s], evaluated with the exact flow inside the
    interval (so it is the continuous trajectory the plan's inputs produce). Before
    ``t[0]`` the start; after the end the end state, held, with the hover-and-drag inputs
    that hold its velocity (an end that descends: the caller goes on down from it, as
    :func:`alight.control.landing.landing_reference` does)."""
    N = plan.n_steps
    dt = plan.dt
    model = (plan.v_platform, plan.drag_x, plan.drag_x_quad, plan.drag_z, plan.g)
    if t >= plan.t[-1]:
        a_z, theta = _hold_inputs(float(plan.xdot[-1]), float(plan.zdot[-1]), *model, math)
        return PlanSample(float(plan.x[-1]), float(plan.xdot[-1]), float(plan.z[-1]), float(plan.zdot[-1]),
                          a_z, theta, 0.0, 0.0)
    tau = max(0.0, t - plan.t[0])
    k = min(int(math.floor(tau / dt + 1e-9)), N - 1)   # a node time selects its own interval
    h = max(0.0, tau - k * dt)
    X0 = np.array([plan.x[k], plan.xdot[k], plan.z[k], plan.zdot[k]])
    u = np.array([plan.a_z[k], plan.theta[k]])
    Xh = _shoot_raw(X0, u, h, *model) if h > 0.0 else X0
    xdd, zdd = _accel(Xh[1], Xh[3], u[0], u[1], *model, math)
    return PlanSample(float(Xh[0]), float(Xh[1]), float(Xh[2]), float(Xh[3]), float(u[0]), float(u[1]),
                      float(xdd), float(zdd))


def _make_plan(X, U, req: PlanRequest, cfg: PlannerConfig, solver: str, solve_time: float, ok: bool,
               reason: str, iters: int, warm: WarmStart | None) -> Plan:
    N = U.shape[0]
    viol = check_plan(X, U, req, cfg)
    if ok and viol > cfg.feas_tol:
        ok, reason = False, f"{solver}: converged but the plan violates constraints by {viol:.3g} > {cfg.feas_tol:g}"
    cost = cost_terms(X, U, req, cfg)["total"] if np.all(np.isfinite(X)) and np.all(np.isfinite(U)) else float("nan")
    t = req.t0 + np.arange(N + 1) * (req.horizon / N)
    return Plan(t=t, x=X[:, 0].copy(), xdot=X[:, 1].copy(), z=X[:, 2].copy(), zdot=X[:, 3].copy(),
                a_z=U[:, 0].copy(), theta=U[:, 1].copy(), cost=float(cost), solver=solver,
                solve_time_s=float(solve_time), success=bool(ok), reason=reason, iterations=int(iters),
                max_violation=float(viol), v_platform=float(req.v_platform), drag_x=cfg.drag_x,
                drag_x_quad=cfg.drag_x_quad, drag_z=cfg.drag_z, g=g_model(cfg, float(req.v_platform)), request=req, warm=warm if ok else None)


def _resample(previous: Plan, req: PlanRequest, N: int) -> tuple[np.ndarray, np.ndarray]:
    """The previous plan sampled on the new request's grid (warm-start primal)."""
    t = req.t0 + np.arange(N + 1) * (req.horizon / N)
    X = np.empty((N + 1, NX))
    U = np.empty((N, NU))
    for k, tk in enumerate(t):
        s = plan_sample(previous, float(tk))
        X[k] = (s.x, s.xdot, s.z, s.zdot)
        if k < N:
            U[k] = (s.a_z, s.theta)
    X[0] = req.start
    X[N] = req.end
    return X, U


# --------------------------------------------------------------------------- CasADi


def _params(req: PlanRequest, cfg: PlannerConfig) -> np.ndarray:
    """The NLP's parameter vector (9,) for ``req`` (layout: :func:`_nlp`)."""
    p0, n = _line(req.start, req.end)
    w1, w2, w3 = _weights(req, cfg)
    return np.array([p0[0], p0[1], n[0], n[1], req.horizon / cfg.n_steps, w1, w2, w3, req.v_platform])


def _nlp(cfg: PlannerConfig, N: int) -> dict:
    """The transcribed problem (module doc) as CasADi expressions: ``{"x": w, "p": p,
    "f": J, "g": defects}``, built from :func:`_flow` and :func:`_cost`.

    p = [line point (2), line normal (2), dt, w_path, w_input, w_rate, v_platform];
    the defects are ordered stage by stage (a banded KKT matrix), as w is.
    """
    import casadi as ca

    w = ca.SX.sym("w", _NS * N + NX)
    p = ca.SX.sym("p", 9)
    lx, lz, nx_, nz_, dt, w1, w2, w3, vp = ca.vertsplit(p)
    X = [w[i::_NS] for i in range(NX)]         # x, xdot, z, zdot at the nodes k = 0..N
    U = [w[NX + j::_NS] for j in range(NU)]    # a_z, theta over the intervals k = 0..N-1
    nxt = _flow([c[:-1] for c in X], U, dt, vp, cfg.drag_x, cfg.drag_x_quad, cfg.drag_z, g_model(cfg, vp), ca)
    defects = ca.horzcat(*[c[1:] - f for c, f in zip(X, nxt)])          # (N, 4)
    J = sum(_cost(X[0][1:N], X[2][1:N], U[0], U[1], ((lx, lz), (nx_, nz_)), dt, (w1, w2, w3), _u_ref(cfg, vp, ca), ca))
    return {"x": w, "p": p, "f": J, "g": ca.reshape(defects.T, -1, 1)}


class Planner:
    """Builds the parametrised NLP once (per N) and solves plans.

    ``plan(req)`` is a cold solve (Ipopt from :func:`seed_guess`); ``replan(req,
    previous)`` warm-starts SQP (qrqp) from ``previous`` and falls back to Ipopt.
    Neither raises on a failed solve: check ``Plan.success`` and ``Plan.reason``.
    The instance holds only the built solvers (not thread-safe: one per thread).
    """

    def __init__(self, cfg: PlannerConfig = PlannerConfig()):
        import casadi as ca  # imported here: the rest of alight never needs CasADi

        self.cfg = cfg
        self._ca = ca
        self._nlp = _nlp(cfg, cfg.n_steps)
        self._solvers: dict[str, object] = {}

    # -- construction ---------------------------------------------------------

    def _solver(self, kind: str):
        if kind in self._solvers:
            return self._solvers[kind]
        ca, cfg = self._ca, self.cfg
        common = {"print_time": False, "error_on_fail": False}
        if kind in ("ipopt", "ipopt-warm"):
            opts = dict(common)
            opts["ipopt"] = {"print_level": 0, "sb": "yes", "tol": cfg.ipopt_tol,
                             "max_iter": cfg.ipopt_max_iter}
            if kind == "ipopt-warm":
                opts["ipopt"].update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                                      "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-4})
            s = ca.nlpsol("landing_" + kind.replace("-", "_"), "ipopt", self._nlp, opts)
        elif kind == "sqp":
            opts = dict(common)
            # No convexification: "regularize" needed the full 30 iterations and
            # "eigen-clip" stopped early at worse costs on this problem (measured);
            # an indefinite QP that qrqp cannot solve falls back to Ipopt.
            opts.update({"qpsol": "qrqp", "hessian_approximation": "exact", "max_iter": cfg.sqp_max_iter,
                         "tol_pr": cfg.sqp_tol, "tol_du": cfg.sqp_tol,
                         "print_header": False, "print_iteration": False, "print_status": False,
                         "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                           "error_on_fail": False, "min_lam": cfg.lam_zero_below}})
            s = ca.nlpsol("landing_sqp", "sqpmethod", self._nlp, opts)
        else:  # pragma: no cover - programming error
            raise ValueError(kind)
        self._solvers[kind] = s
        return s

    # -- solving --------------------------------------------------------------

    def _run(self, kind: str, req: PlanRequest, w0: np.ndarray, lam_x=None, lam_g=None):
        N = self.cfg.n_steps
        lb, ub = _bounds(req, self.cfg, N)
        args = {"x0": w0, "p": _params(req, self.cfg), "lbx": lb, "ubx": ub, "lbg": 0.0, "ubg": 0.0}
        if lam_x is not None:
            args["lam_x0"] = lam_x
            args["lam_g0"] = lam_g
        solver = self._solver(kind)
        t0 = time.perf_counter()
        sol = solver(**args)
        dt = time.perf_counter() - t0
        st = solver.stats()
        w = np.asarray(sol["x"]).reshape(-1)
        X, U = _unpack(w, N)
        warm = WarmStart(w.copy(), np.asarray(sol["lam_x"]).reshape(-1).copy(),
                         np.asarray(sol["lam_g"]).reshape(-1).copy())
        ok = bool(st.get("success", False))
        status = str(st.get("return_status", "unknown"))
        iters = int(st.get("iter_count", 0) or 0)
        return X, U, dt, ok, status, iters, warm

    def plan(self, req: PlanRequest) -> Plan:
        """Cold solve: Ipopt from :func:`seed_guess`."""
        X0, U0 = seed_guess(req, self.cfg)
        return self._solve_chain(req, [("ipopt", _pack(X0, U0), None, None)])

    def replan(self, req: PlanRequest, previous: Plan | None) -> Plan:
        """Warm re-plan from ``previous`` (any plan of the same N; a failed or
        missing one gives a cold :meth:`plan`): SQP + qrqp, then warm Ipopt, then
        cold Ipopt, else a failed plan."""
        N = self.cfg.n_steps
        if previous is None or previous.n_steps != N or not previous.success:
            return self.plan(req)
        X, U = _resample(previous, req, N)
        w0 = _pack(X, U)
        attempts = []
        if previous.warm is not None:
            lam_x = previous.warm.lam_x.copy()
            lam_x[np.abs(lam_x) < self.cfg.lam_zero_below] = 0.0
            lam_g = previous.warm.lam_g.copy()
            attempts.append(("sqp", w0, lam_x, lam_g))
            attempts.append(("ipopt-warm", w0, lam_x, lam_g))
        else:
            attempts.append(("sqp", w0, None, None))
        Xs, Us = seed_guess(req, self.cfg)
        attempts.append(("ipopt", _pack(Xs, Us), None, None))
        return self._solve_chain(req, attempts)

    def _solve_chain(self, req: PlanRequest, attempts) -> Plan:
        total = 0.0
        reasons = []
        last = None
        for kind, w0, lam_x, lam_g in attempts:
            X, U, dt, ok, status, iters, warm = self._run(kind, req, w0, lam_x, lam_g)
            total += dt
            name = "sqpmethod" if kind == "sqp" else "ipopt"
            plan = _make_plan(X, U, req, self.cfg, name, total, ok, "" if ok else f"{kind}: {status}", iters, warm)
            if plan.success:
                if reasons:
                    plan = replace(plan, reason="fallback after " + "; ".join(reasons))
                return plan
            reasons.append(plan.reason)
            last = plan
        assert last is not None
        return replace(last, success=False, reason="no feasible plan: " + "; ".join(reasons), warm=None)


# --------------------------------------------------------------------------- SLSQP baseline


def solve_slsqp(req: PlanRequest, cfg: PlannerConfig = PlannerConfig(), jac: str = "2-point",
                x0: tuple[np.ndarray, np.ndarray] | None = None, maxiter: int = 500) -> Plan:
    """The same problem and transcription with ``scipy.optimize.minimize(method="SLSQP")``.

    The cost and the defects are :func:`_cost` and :func:`shoot` (numpy).
    ``jac="2-point"``: finite-difference gradients, as the authors' code used;
    ``jac="analytic"``: exact gradients of the cost and of the defects, CasADi's
    algorithmic derivatives of the NLP (:func:`_nlp`). ``x0`` = (X, U) overrides
    the seed (default :func:`seed_guess`). Returns a :class:`Plan` with
    ``solver="slsqp"``.
    """
    from scipy.optimize import minimize

    if jac not in ("2-point", "analytic"):
        raise ValueError(f"jac: {jac!r} is not one of ['2-point', 'analytic']")
    N = cfg.n_steps
    dt = req.horizon / N
    ix, iu = _index(N)
    terms = (_line(req.start, req.end), dt, _weights(req, cfg), _u_ref(cfg, req.v_platform, _NP), _NP)

    def f(w):
        X, U = w[ix], w[iu]
        return sum(_cost(X[1:N, 0], X[1:N, 2], U[:, 0], U[:, 1], *terms))

    def c(w):
        return (w[ix[1:]] - shoot(w[ix[:-1]], w[iu], dt, req.v_platform, cfg)).reshape(-1)

    cons = {"type": "eq", "fun": c}
    kw = {}
    if jac == "analytic":
        kw["jac"], cons["jac"] = _nlp_derivatives(req, cfg)
    X0, U0 = seed_guess(req, cfg) if x0 is None else x0
    lb, ub = _bounds(req, cfg, N)
    bounds = list(zip(np.where(np.isfinite(lb), lb, None), np.where(np.isfinite(ub), ub, None)))
    w0 = np.clip(_pack(X0, U0), lb, ub)
    t0 = time.perf_counter()
    res = minimize(f, w0, method="SLSQP", bounds=bounds, constraints=[cons],
                   options={"maxiter": maxiter, "ftol": 1e-10}, **kw)
    elapsed = time.perf_counter() - t0
    X, U = _unpack(res.x, N)
    reason = "" if res.success else f"slsqp: {res.message}"
    return _make_plan(X, U, req, cfg, "slsqp", elapsed, bool(res.success), reason, int(res.nit), None)


def _nlp_derivatives(req: PlanRequest, cfg: PlannerConfig):
    """Gradient of J (6N+4,) and Jacobian of the defects (4N, 6N+4) as functions of w
    (numpy in, numpy out), by CasADi's algorithmic derivatives of :func:`_nlp`."""
    import casadi as ca

    nlp = _nlp(cfg, cfg.n_steps)
    w, par = nlp["x"], _params(req, cfg)
    grad = _dense(ca.Function("grad_f", [w, nlp["p"]], [ca.gradient(nlp["f"], w)]), par)
    jac = _dense(ca.Function("jac_g", [w, nlp["p"]], [ca.jacobian(nlp["g"], w)]), par)
    return (lambda v: grad(v).reshape(-1)), jac


def _dense(fn, par: np.ndarray):
    """``v -> fn(v, par)`` as a dense numpy array: the output's nonzeros scattered
    into zeros (DM.full() took 2 ms for the 200 x 304 Jacobian, this 0.1 ms)."""
    rows, cols = fn.sparsity_out(0).get_triplet()
    shape = fn.size_out(0)

    def evaluate(v):
        out = np.zeros(shape)
        out[rows, cols] = fn(v, par).nonzeros()
        return out

    return evaluate
