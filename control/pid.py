"""PID position control and the acceleration -> attitude-and-thrust conversion.

PID (:func:`pid_step`, pure; vectorised over axes)
    ``u = kp e + ki I + kd (r_ff - dy_f/dt) + ff``, clamped to ``[out_min, out_max]``,
    where ``e`` is the error, ``y`` the measurement and ``r_ff`` a feed-forward of
    the reference's rate (the target's velocity: the paper's eq. 30, so the D
    term acts on ``v_target - v`` without differentiating a jumping reference).

    * Derivative on a filtered measurement: ``y_f`` follows ``y`` through a
      first-order low-pass of time constant ``tau_d``, discretised exactly for a
      held input, ``y_f += (1 - exp(-dt / tau_d)) (y - y_f)``; the derivative is
      ``(y_f[k] - y_f[k-1]) / dt``. The first call only initialises ``y_f = y``
      (no derivative kick). ``tau_d = 0`` differentiates the raw measurement.
    * Anti-windup, three ways: conditional integration (the integral is frozen on
      a step where the unclamped output is beyond a limit and the error would push
      it further), integral separation (frozen while ``|e| > i_band``) and clamping
      of the integral term ``|ki I| <= i_limit``.

Position controller (:class:`PositionController`, thin state around the PID)
    Acceleration command in W: ``a = PID(p_ref - p) + a_ff`` with the reference's
    velocity as rate feed-forward (the PID's output limits bound the correction,
    not the feed-forward), x and y sharing the horizontal gains and z its
    own. :func:`attitude_from_acceleration` turns an acceleration into the plant's
    :class:`~alight.control.command.AttitudeCommand`: thrust vector ``t = a + g e_z +
    D(v) v`` (gravity and the identified drag compensated), thrust along the body z
    axis, yaw from the target's heading (the geometry of
    :func:`alight.scenes.quadrotor.thrust_attitude`, which the datasets' approach
    attitudes use too), with the tilt and thrust limited.

Gains are chosen and tuned here (the paper gives no numbers), the same on every
axis: ``kp = 3, kd = 3, ki = 1`` places the poles of ``s^3 + kd s^2 + kp s + ki``
near the triple pole at -1 rad/s (with the plant's 0.1 s attitude lag: -5.4,
-3.1, -0.75 +- 0.2j), integral separation ``i_band = 0.6 m`` (so a transient does
not wind up, while a steady crosswind's drag is still integrated away), ``|ki I| <=
3 m/s^2``, correction limits +-8 m/s^2 horizontally and -6..+8 m/s^2 vertically.
Tuned on a 5 m/s target from a 1.2 m initial error, with the plant's earlier linear
0.5 1/s drag (not re-tuned for the M100's body-frame drag): 0.11 m after 5 s, 2 cm
after 8 s, < 1 mm after 13 s, with or without a 3 m/s crosswind (a softer kp = 1.5,
kd = 2.2, ki = 0.15 left 7 cm after 10 s, and 1 m in the crosswind).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .. import frames
from ..config import configclass, param
from ..scenes.motion import arc_step
from ..scenes.quadrotor import thrust_attitude
from .command import AttitudeCommand

__all__ = [
    "PIDGains",
    "HorizontalGains",
    "VerticalGains",
    "PIDState",
    "pid_init",
    "pid_step",
    "TargetState",
    "PositionControllerConfig",
    "PositionController",
    "attitude_from_acceleration",
]


@configclass
class PIDGains:
    """Gains and limits of one PID (applied to every axis it runs on)."""

    kp: float = param(1.0, ge=0.0, doc="proportional gain [output / error]")
    ki: float = param(0.0, ge=0.0, doc="integral gain [output / (error s)]")
    kd: float = param(0.0, ge=0.0, doc="derivative gain [output / (error / s)]")
    tau_d: float = param(0.05, ge=0.0, le=10.0, doc="[s] time constant of the measurement filter of the D term")
    i_limit: float | None = param(None, ge=0.0, doc="largest |ki * integral| [output units]; None: unlimited")
    i_band: float | None = param(None, gt=0.0, doc="integrate only while |error| <= i_band [error units] "
                                                   "(integral separation: a large transient error does not "
                                                   "wind up); None: always")
    out_min: float | None = param(None, doc="lower output limit; None: none")
    out_max: float | None = param(None, doc="upper output limit; None: none")

    def __post_init__(self):
        if self.out_min is not None and self.out_max is not None and self.out_min >= self.out_max:
            raise ValueError(f"out_min ({self.out_min}) must be below out_max ({self.out_max})")


@dataclass(frozen=True, eq=False)
class PIDState:
    """PID memory per axis: ``integral`` (n,) of the error [error s], ``y_f`` (n,)
    filtered measurement, ``initialized`` (False until the first step)."""

    integral: np.ndarray
    y_f: np.ndarray
    initialized: bool = False


def pid_init(n: int) -> PIDState:
    """Fresh state for ``n`` axes."""
    return PIDState(np.zeros(n), np.zeros(n), False)


def pid_step(state: PIDState, gains: PIDGains, error, measurement, dt: float, rate_ff=0.0,
             ff=0.0) -> tuple[PIDState, np.ndarray]:
    """One PID update (module doc). ``error``, ``measurement``, ``rate_ff``, ``ff``:
    (n,) or scalars; ``dt`` [s] > 0. Returns ``(new_state, output (n,))``."""
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"pid_step: dt must be > 0, got {dt!r}")
    n = state.integral.size
    e = np.broadcast_to(np.asarray(error, dtype=float), (n,))
    y = np.broadcast_to(np.asarray(measurement, dtype=float), (n,))
    if state.initialized:
        alpha = 1.0 if gains.tau_d == 0.0 else -math.expm1(-dt / gains.tau_d)
        y_f = state.y_f + alpha * (y - state.y_f)
        dy = (y_f - state.y_f) / dt
    else:
        y_f = y.copy()
        dy = np.zeros(n)
    base = gains.kp * e + gains.kd * (np.asarray(rate_ff, dtype=float) - dy) + np.asarray(ff, dtype=float)
    I = state.integral
    lo = -math.inf if gains.out_min is None else gains.out_min
    hi = math.inf if gains.out_max is None else gains.out_max
    unclamped = base + gains.ki * I
    # Conditional integration: freeze where the output is past a limit and the
    # error pushes it further out.
    freeze = ((unclamped >= hi) & (e > 0.0)) | ((unclamped <= lo) & (e < 0.0))
    if gains.i_band is not None:
        freeze |= np.abs(e) > gains.i_band
    I_new = np.where(freeze, I, I + e * dt)
    if gains.ki > 0.0 and gains.i_limit is not None:
        lim = gains.i_limit / gains.ki
        I_new = np.clip(I_new, -lim, lim)
    out = np.clip(base + gains.ki * I_new, lo, hi)
    return PIDState(I_new, y_f, True), out


# --------------------------------------------------------------------------- target

#: [m/s] below this the sign of an estimated speed is noise (TargetState.accelerated).
STOPPED_MPS = 0.3


@dataclass(frozen=True, eq=False)
class TargetState:
    """The landing target as the controllers see it: tag centre ``p_W`` (3,) [m] in
    W, heading ``theta`` [rad], forward speed ``v`` [m/s], yaw rate ``omega``
    [rad/s], vertical speed ``v_z`` [m/s] (the EKF's state) and forward acceleration
    ``a`` [m/s^2] (:class:`alight.estimation.acceleration.AlongTrackAcceleration` on the
    EKF's speed; 0 when unknown)."""

    p_W: np.ndarray
    theta: float
    v: float
    omega: float = 0.0
    v_z: float = 0.0
    a: float = 0.0

    def __post_init__(self):
        p = np.array(self.p_W, dtype=float).reshape(3)
        p.setflags(write=False)
        object.__setattr__(self, "p_W", p)

    @staticmethod
    def from_estimate(est, a: float = 0.0) -> "TargetState":
        """From an :class:`alight.estimation.ekf.TargetEstimate` (or anything with
        ``p_W, theta, v, omega, v_z``) and a forward acceleration ``a`` [m/s^2]."""
        return TargetState(est.p_W, float(est.theta), float(est.v), float(est.omega), float(est.v_z), float(a))

    @staticmethod
    def from_platform(ps, deck_height: float, a: float = 0.0) -> "TargetState":
        """True target from a :class:`alight.scenes.motion.PlatformState` (tag at the deck
        top), with its forward acceleration ``a`` [m/s^2]."""
        return TargetState((ps.x, ps.y, deck_height), float(ps.theta), float(ps.v), float(ps.omega), 0.0, float(a))

    @property
    def drive_sign(self) -> float:
        """The direction it drives, in the filter's sign of ``v``: -1 only when clearly
        reversing (below -STOPPED_MPS; nearer 0 the sign is noise and the heading's forward)."""
        return -1.0 if self.v < -STOPPED_MPS else 1.0

    @property
    def e_x(self) -> np.ndarray:
        """Heading unit vector (3,) in W."""
        return np.array([math.cos(self.theta), math.sin(self.theta), 0.0])

    @property
    def e_y(self) -> np.ndarray:
        """Left unit vector (3,) in W."""
        return np.array([-math.sin(self.theta), math.cos(self.theta), 0.0])

    @property
    def v_W(self) -> np.ndarray:
        return self.v * self.e_x + np.array([0.0, 0.0, self.v_z])

    @property
    def a_W(self) -> np.ndarray:
        """Acceleration (3,) [m/s^2] of the unicycle: forward ``a e_x`` plus centripetal
        ``v omega e_y``."""
        return self.a * self.e_x + self.v * self.omega * self.e_y

    def predict(self, dt: float, accelerate: bool = False, hold_s: float = math.inf) -> "TargetState":
        """Where the two-wheel (unicycle) model puts the target ``dt`` [s] later: constant
        speed and turn rate, an exact arc (the EKF's motion model), height at constant
        v_z, and no acceleration (a lost target's search must not run a stale
        acceleration on). ``accelerate``: the forward acceleration held too, for at most
        ``hold_s`` (short, blind horizons), by :meth:`accelerated`."""
        x, y, th = arc_step(float(self.p_W[0]), float(self.p_W[1]), self.theta, self.v, self.omega, dt)
        out = TargetState((x, y, float(self.p_W[2]) + self.v_z * dt), float(frames.wrap_angle(th)), self.v,
                          self.omega, self.v_z, self.a if accelerate else 0.0)
        return out.accelerated(dt, hold_s) if accelerate else out

    def accelerated(self, tau: float, hold_s: float = math.inf) -> "TargetState":
        """This constant-speed prediction, ``tau`` [s] after the speed was last known, moved
        by the forward acceleration ``a`` held over the first ``h = min(tau, hold_s)`` of
        it (then the speed reached): along the heading by ``s_a(h) + v(h) (tau - h) - v
        tau`` and at speed ``v(h)``. A road vehicle does not reverse: the
        speed never passes through 0 against the direction it drives (the sign of ``v``;
        within 0.3 m/s of 0, where the filter's sign is noise, the heading's forward),
        so braking ends stopped (then a = 0) and a stopped vehicle's lagging deceleration
        leaves it standing, while a positive one pulls it away. The arc's curvature over
        the extra displacement is neglected (tau is short: the caller caps it)."""
        v, a, tau = float(self.v), float(self.a), max(0.0, float(tau))
        if a == 0.0 or tau == 0.0:
            return self
        h = min(tau, max(0.0, float(hold_s)))
        sgn = self.drive_sign
        u, b = max(sgn * v, 0.0), sgn * a            # speed and acceleration along it
        t_stop = -u / b if b < 0.0 else math.inf
        if h >= t_stop:
            s_u, u1, b1 = u * t_stop + 0.5 * b * t_stop ** 2, 0.0, 0.0
        else:
            s_u, u1, b1 = u * h + 0.5 * b * h ** 2, u + b * h, b
        ds = sgn * (s_u + u1 * (tau - h)) - v * tau
        return TargetState(self.p_W + ds * self.e_x, self.theta, sgn * u1, self.omega, self.v_z, sgn * b1)

    def carried_W(self, r_P, v_rel_P=(0.0, 0.0, 0.0),
                  a_rel_P=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """W position, velocity and acceleration (3,) each of a point at ``r_P`` [m] in the
        target's axes (forward, left, up; from the tag) that moves in those axes at
        ``v_rel_P`` [m/s] and ``a_rel_P`` [m/s^2]. The axes turn with the heading at
        ``omega`` about up, so (rigid-body kinematics in a rotating frame) ``v = v_T +
        omega x r + v_rel`` and ``a = a_T + omega x (omega x r) + 2 omega x v_rel + a_rel``;
        the turn rate's own rate is not estimated (taken as 0). A set-point 5 m behind
        the tag on a 30 m circle at 10 m/s moves 1.7 m/s sideways: left out, the PID lags
        it."""
        r, vr, ar = (np.asarray(x, dtype=float).reshape(3) for x in (r_P, v_rel_P, a_rel_P))
        w = float(self.omega)
        v_P = vr + w * np.array([-r[1], r[0], 0.0])
        a_P = ar - w * w * np.array([r[0], r[1], 0.0]) + 2.0 * w * np.array([-vr[1], vr[0], 0.0])
        R = self._axes_W()
        return self.p_W + R @ r, self.v_W + R @ v_P, self.a_W + R @ a_P

    def point_W(self, offset_P) -> np.ndarray:
        """W position of ``offset_P`` (3,) [m] given in P's axes relative to the tag."""
        return self.p_W + self._axes_W() @ np.asarray(offset_P, dtype=float).reshape(3)

    def _axes_W(self) -> np.ndarray:
        """(3, 3): the target's axes (forward e_x, left e_y, up) as columns in W."""
        return np.column_stack([self.e_x, self.e_y, [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------- position control


# Subclasses carry the tuned defaults, so a partial TOML override of one gain
# keeps the others (a nested table is built from its annotated class). The axes
# share the tuning (module doc) and differ only in their output limits.
@configclass
class _TunedGains(PIDGains):
    """The position PID's tuned gains (module doc); output: acceleration [m/s^2]."""

    kp: float = param(3.0, ge=0.0, doc="[1/s^2] proportional gain (tuned here)")
    ki: float = param(1.0, ge=0.0, doc="[1/s^3] integral gain (tuned here)")
    kd: float = param(3.0, ge=0.0, doc="[1/s] derivative gain (tuned here)")
    tau_d: float = param(0.05, ge=0.0, le=10.0, doc="[s] D-term measurement filter (5 x the 100 Hz loop period)")
    i_limit: float | None = param(3.0, ge=0.0, doc="[m/s^2] largest integral term (a 6 m/s wind's drag)")
    i_band: float | None = param(0.6, gt=0.0, doc="[m] integrate only within this error (module doc)")


@configclass
class HorizontalGains(_TunedGains):
    """Horizontal (x, y in W) position PID; output: acceleration [m/s^2] (tuning: module doc)."""

    out_min: float | None = param(-8.0, doc="[m/s^2] correction limit (the feed-forward is added after)")
    out_max: float | None = param(8.0, doc="[m/s^2] correction limit")


@configclass
class VerticalGains(_TunedGains):
    """Vertical (z) position PID; output: acceleration [m/s^2] (tuning: module doc)."""

    out_min: float | None = param(-6.0, doc="[m/s^2] correction limit down (thrust cannot go below 0)")
    out_max: float | None = param(8.0, doc="[m/s^2] correction limit up")


@configclass
class PositionControllerConfig:
    """Position PID and the acceleration -> attitude conversion (gains: module doc)."""

    xy: HorizontalGains = field(default_factory=HorizontalGains)
    z: VerticalGains = field(default_factory=VerticalGains)
    g: float = param(9.81, gt=0.0, doc="[m/s^2] gravity")
    drag_xy: float = param(0.087, ge=0.0, doc="[1/s] linear horizontal drag compensated: with drag_quad_xy and "
                                              "drag_down_xy4 a world-frame fit, over 1-22 m/s, of the thrust vector "
                                              "the plant's body-frame drag needs in steady level flight (what a "
                                              "flight-log identification of steady runs gives): the horizontal force "
                                              "T sin(tilt) (this and drag_quad_xy) and the thrust beyond g that "
                                              "holds the height, T cos(tilt) - g (drag_down_xy4); within 0.4 deg "
                                              "of the tilt and 1.2 % of the thrust (at 22 m/s). Since "
                                              "2026-12-24 (sixth "
                                              "session): the fit before, 0.117 and 0.009 with no vertical term, "
                                              "matched the tilt but not the thrust (1.169 g against the plant's "
                                              "1.271 g at 20 m/s: the body-z drag at 31 deg pushes down), and the "
                                              "wind estimate read the missing horizontal force as a 1.1 m/s "
                                              "headwind in still air (bench/RESULTS.md)")
    drag_quad_xy: float = param(0.0118, ge=0.0, doc="[1/m] quadratic horizontal drag compensated (that fit)")
    drag_down_xy4: float = param(5.3e-6, ge=0.0,
                                 doc="[s^2/m^3] the body-frame drag's vertical part in level forward flight, "
                                     "compensated as thrust: drag_down_xy4 |v_xy|^4 [m/s^2] upwards (that fit; "
                                     "0.85 m/s^2 at 20 m/s of air: the M100 holds its height there on 1.27 g). "
                                     "A function of the "
                                     "speed, at the lean that holds it: the plant's comes from the body-z air "
                                     "flow of that lean, and a level airframe's drag is horizontal "
                                     "(drag_down_lean)")
    drag_down_lean: bool = param(True, doc="the drag's vertical part only as far as the tilt limit lets the "
                                           "vehicle lean into the drag: drag_down times min(1, tan(max tilt) / "
                                           "tan(the lean that holds the drag)), so a level-off (tilt limit 0) "
                                           "asks for no downforce (the plant at 20 m/s of air: 0.85 m/s^2 down "
                                           "at its 31.2 deg lean, 0 level, -0.15 to -0.19, up, at 5-10 deg); "
                                           "only a tilt limit below the lean (the level-off) changes anything. "
                                           "Off (before 2026-12-25): the level-off asked for the full 0.85 m/s^2 "
                                           "too much at 20 m/s, which slowed its descent (0.42 m/s at contact "
                                           "against the plan's 0.6). Alone it landed fewer at 20 m/s (34/50 "
                                           "against 38, tipped over 15: harder, less level contacts); with the "
                                           "level-off's flare (landing.level_flare_deg 3, the default with it) "
                                           "44/50 (geometric speed preset, seeds 0-49; bench/RESULTS.md)")
    drag_z: float = param(0.2, ge=0.0, doc="[1/s] linear vertical drag compensated (the plant's default)")
    drag_quad_z: float = param(0.0177, ge=0.0, doc="[1/m] quadratic vertical drag compensated (the plant's, rounded)")
    max_tilt_deg: float = param(35.0, gt=0.0, lt=90.0,
                                doc="[deg] tilt limit of the commands (DJI M100 spec: 35 deg)")
    integral_frame: str = param("path", choices=("world", "path"),
                                doc="horizontal integral held in W, or in the frame turning with the commanded "
                                    "heading (the target's path): a disturbance fixed in the path's frame "
                                    "(drag the identified model misses, on a turning platform) is then "
                                    "held exactly, one fixed in W (mean wind) turns away from it")
    thrust_min: float = param(2.0, gt=0.0, doc="[m/s^2] least thrust commanded (keeps attitude authority; > 0: the thrust axis needs a direction)")
    thrust_max: float = param(20.0, gt=0.0, doc="[m/s^2] most thrust commanded (the plant's limit)")

    def drag_gain_xy(self, vx: float, vy: float) -> float:
        """[1/s] the horizontal drag compensated per unit of (air) velocity at ``(vx, vy)``
        [m/s]: ``drag_xy + drag_quad_xy |v_xy|`` (the drag acceleration is this times v)."""
        return self.drag_xy + self.drag_quad_xy * math.hypot(vx, vy)

    def drag_down(self, vx: float, vy: float) -> float:
        """[m/s^2] the thrust beyond g that holds the height in level flight at the (air)
        velocity ``(vx, vy)`` [m/s]: ``drag_down_xy4 |v_xy|^4`` (the body-frame drag's vertical part)."""
        s2 = vx * vx + vy * vy
        return self.drag_down_xy4 * s2 * s2

    def drag_down_limited(self, vx: float, vy: float, max_tilt: float) -> float:
        """:meth:`drag_down` as far as a tilt limit ``max_tilt`` [rad] lets the vehicle lean
        into the drag (``drag_down_lean``): scaled by ``min(1, tan(max_tilt) / tan(lean))``,
        ``tan(lean) = drag_gain_xy |v_xy| / (g + drag_down)``, the lean that holds the drag;
        0 for a level-off (``max_tilt`` 0), the whole of it wherever the limit allows the lean;
        off, :meth:`drag_down` whatever the limit."""
        n = self.drag_down(vx, vy)
        if not self.drag_down_lean or n <= 0.0:
            return n
        held = self.drag_gain_xy(vx, vy) * math.hypot(vx, vy)
        if held <= 0.0:
            return n
        return n * min(1.0, math.tan(max_tilt) * (self.g + n) / held)


def attitude_from_acceleration(a_W, yaw: float, v_W=(0.0, 0.0, 0.0),
                               cfg: PositionControllerConfig = PositionControllerConfig(),
                               max_tilt: float | None = None) -> AttitudeCommand:
    """Attitude-and-thrust command producing acceleration ``a_W`` (3,) [m/s^2] at
    velocity ``v_W`` (3,) [m/s] (drag compensated: the air velocity where the wind is
    estimated, :class:`PositionController`) with heading ``yaw`` [rad].

    The thrust vector ``t = a + g e_z + D(v) v + n(v_xy) e_z`` (the drag in world axes, linear
    plus quadratic: ``D(v) = diag(c_xy + q_xy |v_xy|, same, c_z + q_z |v_z|)``, and the
    vertical part of the body-frame drag in forward flight ``n = drag_down_xy4 |v_xy|^4``, as far as
    ``max_tilt`` lets the vehicle lean into the drag,
    :meth:`PositionControllerConfig.drag_down_limited`; the plant's drag
    acts in body axes and on the true air speed, which the flight software knows only as
    its wind estimate, :mod:`alight.control.wind`), kept at least ``thrust_min`` up and
    its tilt limited to ``max_tilt`` [rad] (default ``cfg.max_tilt_deg``), gives roll
    and pitch by :func:`alight.scenes.quadrotor.thrust_attitude` (``yaw`` is the
    Z-Y-X Euler yaw, as the plant holds it); its norm is limited to ``thrust_max``.
    """
    a = np.asarray(a_W, dtype=float)
    v = np.asarray(v_W, dtype=float)
    kxy = cfg.drag_gain_xy(v[0], v[1])
    kz = cfg.drag_z + cfg.drag_quad_z * abs(v[2])
    mt = math.radians(cfg.max_tilt_deg) if max_tilt is None else max_tilt
    t = (a[0] + kxy * v[0], a[1] + kxy * v[1], a[2] + cfg.g + kz * v[2] + cfg.drag_down_limited(v[0], v[1], mt))
    roll, pitch, norm = thrust_attitude(t, yaw, mt, cfg.thrust_min)
    return AttitudeCommand(roll=roll, pitch=pitch, thrust=min(norm, cfg.thrust_max), yaw=float(yaw))


class PositionController:
    """Position PID in W (x, y: horizontal gains; z: vertical) producing attitude commands.

    ``update(dt, p_W, v_W, p_ref_W, v_ref_W, a_ff_W, yaw)`` returns the command and
    the acceleration it asked for. The quadrotor's velocity ``v_W`` is used only
    for the drag compensation; the D term differentiates the filtered position.
    """

    def __init__(self, cfg: PositionControllerConfig = PositionControllerConfig()):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._xy = pid_init(2)
        self._z = pid_init(1)
        self._yaw_I: float | None = None   # heading the xy integral was last turned to (integral_frame "path")

    def integral_accel(self) -> np.ndarray:
        """(3,) [m/s^2] in W: what the integral terms add now (``ki * integral``): the
        controller's estimate of the steady disturbance it has been holding off (wind,
        unmodelled drag and thrust)."""
        return np.concatenate([self.cfg.xy.ki * self._xy.integral, self.cfg.z.ki * self._z.integral])

    def preload(self, a_W) -> None:
        """Start the integral terms at ``a_W`` (3,) [m/s^2] (another controller's
        :meth:`integral_accel`, for a bumpless hand-over), within ``i_limit``; an axis
        without integral action keeps 0."""
        a = np.asarray(a_W, dtype=float)

        def integral(g: PIDGains, x: np.ndarray) -> np.ndarray:
            if g.ki <= 0.0:
                return np.zeros_like(x)
            if g.i_limit is not None:
                x = np.clip(x, -g.i_limit, g.i_limit)
            return x / g.ki

        self._xy = dataclasses.replace(self._xy, integral=integral(self.cfg.xy, a[:2]))
        self._z = dataclasses.replace(self._z, integral=integral(self.cfg.z, a[2:]))

    def _turn_integral(self, yaw: float) -> None:
        """Turn the xy integral with the heading since the last step (it lives in the path's frame)."""
        if self._yaw_I is not None:
            d = float(frames.wrap_angle(yaw - self._yaw_I))
            if d != 0.0:
                self._xy = dataclasses.replace(self._xy, integral=frames.rot_z(d)[:2, :2] @ self._xy.integral)
        self._yaw_I = yaw

    def update(self, dt: float, p_W, v_W, p_ref_W, v_ref_W, a_ff_W=(0.0, 0.0, 0.0), yaw: float = 0.0,
               max_tilt: float | None = None, wind_W=None) -> tuple[AttitudeCommand, np.ndarray]:
        """One control step of ``dt`` [s]; all vectors (3,) in W [m, m/s, m/s^2]; ``wind_W``:
        the wind estimate (:mod:`alight.control.wind`), the drag compensated on ``v_W - wind_W``
        (None: on ``v_W``)."""
        p = np.asarray(p_W, dtype=float)
        pr = np.asarray(p_ref_W, dtype=float)
        vr = np.asarray(v_ref_W, dtype=float)
        aff = np.asarray(a_ff_W, dtype=float)
        e = pr - p
        if self.cfg.integral_frame == "path":
            self._turn_integral(float(yaw))
        self._xy, axy = pid_step(self._xy, self.cfg.xy, e[:2], p[:2], dt, rate_ff=vr[:2])
        self._z, az = pid_step(self._z, self.cfg.z, e[2:], p[2:], dt, rate_ff=vr[2:])
        # The feed-forward is added after the PID's output limits: they bound the
        # correction, the tilt and thrust limits bound the total.
        a = np.array([axy[0], axy[1], az[0]]) + aff
        v_air = v_W if wind_W is None else np.asarray(v_W, dtype=float) - np.asarray(wind_W, dtype=float)
        return attitude_from_acceleration(a, yaw, v_air, self.cfg, max_tilt), a
