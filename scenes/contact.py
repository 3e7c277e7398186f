"""Touchdown that physics decides: landing-gear contact with the moving deck.

The flight plant (:mod:`alight.scenes.plant`) has no ground. When a foot of the landing
gear first reaches the deck top (or, beside the platform, the ground), the closed loop
hands the vehicle to :func:`settle`, which simulates it as a rigid body until it rests
on the deck or fails:

Rigid body
    Mass ``plant.mass_kg``, principal inertia ``plant.inertia_kgm2`` (body axes), CoM at
    the body origin. Forces: gravity, the thrust along z_B (decaying from its last value
    to the landing controller's contact thrust with the motors' time constant
    ``motor_tau_s``), the plant's body-frame drag on the air velocity (the wind held at
    its value at contact; its rotor part following the thrust, so it fades with the cut
    motors to the stopped rotors' floor: ``PlantConfig.rotor_drag``) and the feet's
    contact forces. Torques: the contacts' and the
    autopilot's attitude loop, levelling roll and pitch (PD with the plant's attitude
    time constant, ``wn = 1 / tau_attitude``, critically damped), its authority scaled by
    the thrust left (``min(1, |thrust| / g)``: a cut motor steers nothing; a reversed one,
    the landing controller's ``contact_thrust = "reverse"``, pushes the gear down and steers
    as much). The thrust is commanded to the contact thrust at once or over a linear ramp
    (:func:`contact_thrust_at`) and follows with the motors' lag. Semi-implicit
    Euler at ``rate_hz`` (2 kHz: 40x the gear's vertical natural frequency). The
    regularised friction is explicit: above ~54 N of total normal force (impacts peak at
    100-200 N) it chatters, by ~3 cm/s of slip and ~10 deg/s of rate, bounded (the friction
    saturates) and gone once the load is back to the weight. The body rate starts at zero
    at first contact (the flight plant's attitude is first-order, without a rate state).

Gear and contact
    Four feet at ``(+-gear_half_length, +-gear_half_width, -gear_height)`` in B (a skid
    gear's ends). A foot below the surface under it (the deck top if it is over the deck's
    outline, else the ground) feels a spring-damper normal force ``N = max(0, k d + c
    d')`` (d: penetration) and regularised Coulomb friction ``-mu N u / sqrt(|u|^2 +
    eps^2)`` against its velocity ``u`` relative to the deck point under it (the deck's
    speed, heading and yaw rate from the platform's motion, advanced every step: a
    braking or turning deck drags the vehicle). The regularisation lets a vehicle under a
    steady sideways load creep at ``eps * load / (mu N)`` (mm/s here), not stick.

Outcome (:class:`Touchdown`)
    Success: all four feet in contact, the body's velocity relative to the deck below
    ``settle_speed`` and its roll/pitch rate below ``settle_rate_deg`` for ``settle_hold_s``, with
    every foot inside the deck outline. Failures, each named (``failure_mode``):
    ``missed the deck`` (first contact with the ground), ``too hard`` / ``too fast
    sideways`` (first-contact speed relative to the deck past the gear's stated limits),
    ``tipped over`` (roll or pitch relative to the deck past the tip-over angle of the
    gear geometry, ``atan(half track / gear_height)``, by ``tip_margin_deg``: the CoM
    clearly beyond the feet), ``off the edge`` (a foot over the
    edge at rest, or below the deck top: fallen off), ``bounced off`` (no foot in contact
    for ``bounce_s`` after the first), ``did not settle`` (within ``max_settle_s``). There
    is no tilt-to-the-horizon rule: a vehicle leaning forward to hold its speed against
    drag lands if its gear and the deck's friction hold it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .. import frames
from ..config import configclass, param
from . import motion as _motion
from .motion import PlatformState
from .plant import body_drag

__all__ = ["TouchdownConfig", "Touchdown", "DeckLike", "feet_B", "tip_over_angles", "first_contact", "placed_on_deck",
           "settle"]


@configclass
class TouchdownConfig:
    """Landing gear, contact and settling (DJI M100-class skid gear; DJI publishes neither
    the gear's geometry nor its limits, so every number is chosen and says so)."""

    gear_height: float = param(0.2, gt=0.0, le=2.0, doc="[m] body origin (CoM) to the feet (chosen, M100-class gear)")
    gear_half_length: float = param(0.16, gt=0.0, le=2.0, doc="[m] feet's half spacing along body x (chosen)")
    gear_half_width: float = param(0.19, gt=0.0, le=2.0, doc="[m] feet's half spacing along body y (chosen)")
    stiffness_n_per_m: float = param(1500.0, gt=0.0, le=1e6,
                                     doc="[N/m] per foot (chosen: 5 mm static deflection at 2.9 kg)")
    damping_ns_per_m: float = param(20.0, ge=0.0, le=1e5, doc="[N s/m] per foot (chosen: damping ratio ~0.25)")
    friction_mu: float = param(0.6, ge=0.0, le=3.0,
                               doc="foot-deck Coulomb friction (chosen: rubber feet on a painted steel deck, 0.5-0.8)")
    friction_eps: float = param(0.01, gt=0.0, le=1.0, doc="[m/s] friction regularisation speed (chosen)")
    max_descent_speed: float = param(1.0, gt=0.0,
                                     doc="[m/s] gear limit: vertical speed relative to the deck at first contact "
                                         "(chosen: a firm but safe touchdown for skid gear)")
    max_horizontal_speed: float = param(1.0, gt=0.0,
                                        doc="[m/s] gear limit: horizontal speed relative to the deck at first "
                                            "contact (chosen: above it a skid snags)")
    motor_tau_s: float = param(0.05, gt=0.0, le=2.0, doc="[s] thrust decay time constant after contact (chosen)")
    settle_speed: float = param(0.05, gt=0.0, doc="[m/s] at rest: body speed relative to the deck below this")
    settle_rate_deg: float = param(5.0, gt=0.0, doc="[deg/s] at rest: roll/pitch rate below this")
    settle_hold_s: float = param(0.3, gt=0.0, doc="[s] at rest this long")
    tip_margin_deg: float = param(10.0, ge=0.0, le=45.0,
                                  doc="[deg] tipped over: roll or pitch relative to the deck past the gear's tip-over "
                                      "angle by this much (chosen: the CoM clearly beyond the support, no way back)")
    bounce_s: float = param(0.3, gt=0.0, doc="[s] no foot in contact this long after the first contact: bounced off")
    max_settle_s: float = param(3.0, gt=0.0, le=60.0, doc="[s] give up settling after this long")
    rate_hz: float = param(2000.0, ge=500.0, le=100_000.0, doc="[Hz] contact integration rate")


class DeckLike:
    """What touchdown needs of the platform's deck (``scenes.scenario.PlatformConfig``
    fits): ``deck_size`` [m] (length along P x, width along P y) and ``deck_height`` [m]
    (deck top above the ground, P's origin), and the deck's ``motion``."""

    deck_size: tuple[float, float]
    deck_height: float


@dataclass(frozen=True, eq=False)
class Touchdown:
    """A touchdown: the first contact and how it ended.

    At first contact: on_deck (the first foot met the deck, else the ground); offset_P
    (2,) [m]: body origin relative to the tag/deck centre in P (x forward, y left);
    v_rel_W (3,) [m/s]: body velocity relative to the deck point below it;
    descent_speed = -v_rel_z [m/s]; horizontal_speed [m/s]; tilt [rad] (from vertical);
    roll, pitch [rad]; yaw_rel [rad] (body yaw relative to the platform heading);
    penetration [m] (of the lowest foot, one physics step's worth).
    After it: success; failure_mode (None on success) and reasons (its explanation);
    settle_time_s (first contact to rest, None unless at rest); peak_force_n [N] (the
    largest total normal force); rest_offset_P (2,) [m] (offset at the end);
    t_end [s] (when the verdict was reached).
    """

    t: float
    on_deck: bool
    success: bool
    reasons: tuple[str, ...]
    offset_P: np.ndarray
    v_rel_W: np.ndarray
    descent_speed: float
    horizontal_speed: float
    tilt: float
    roll: float
    pitch: float
    yaw_rel: float
    penetration: float
    failure_mode: str | None = None
    settle_time_s: float | None = None
    peak_force_n: float = 0.0
    rest_offset_P: np.ndarray | None = None
    t_end: float | None = None


def feet_B(cfg: TouchdownConfig) -> np.ndarray:
    """The four feet (4, 3) [m] in B: front-left, front-right, rear-left, rear-right."""
    lx, ly, h = cfg.gear_half_length, cfg.gear_half_width, cfg.gear_height
    return np.array([[lx, ly, -h], [lx, -ly, -h], [-lx, ly, -h], [-lx, -ly, -h]])


def tip_over_angles(cfg: TouchdownConfig) -> tuple[float, float]:
    """(roll, pitch) [rad] past which the CoM leaves the support polygon of the feet."""
    return math.atan2(cfg.gear_half_width, cfg.gear_height), math.atan2(cfg.gear_half_length, cfg.gear_height)


def _deck_local(p_W: np.ndarray, ps: PlatformState) -> np.ndarray:
    """Points (n, 3) in W -> their (x, y) (n, 2) in P."""
    c, s = math.cos(ps.theta), math.sin(ps.theta)
    dx, dy = p_W[:, 0] - ps.x, p_W[:, 1] - ps.y
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def _over_deck(off: np.ndarray, deck) -> np.ndarray:
    return (np.abs(off[:, 0]) <= 0.5 * deck.deck_size[0]) & (np.abs(off[:, 1]) <= 0.5 * deck.deck_size[1])


def _deck_velocity(ps: PlatformState, rx: float, ry: float, c: float, s: float) -> tuple[float, float]:
    """Horizontal velocity [m/s] in W of the deck point at ``(rx, ry)`` [m] from P's origin
    (``c``, ``s``: cos and sin of the heading): v e_theta + omega x r (level: no vertical)."""
    return ps.v * c - ps.omega * ry, ps.v * s + ps.omega * rx


def _feet_over(p_W, R_WB, feet: np.ndarray, ps: PlatformState, deck):
    """Feet (4, 3) [m] in W of a body at ``p_W`` (3,), ``R_WB`` (3, 3); whether each is over
    the deck's outline (4,); the surface height under each (4,) (the deck top or the ground)."""
    f = np.asarray(p_W, dtype=float) + feet @ np.asarray(R_WB, dtype=float).T
    over = _over_deck(_deck_local(f, ps), deck)
    return f, over, np.where(over, deck.deck_height, 0.0)


def placed_on_deck(q, deck, cfg: TouchdownConfig):
    """The plant state ``q`` (a :class:`~alight.scenes.plant.QuadState`) moved up or down so that
    its lowest foot (under its attitude) is just touching the deck top, 1 um into it (what
    :func:`first_contact` reports as a contact); its velocity, attitude and thrust kept."""
    lowest = float((feet_B(cfg) @ np.asarray(q.R_WB, dtype=float).T)[:, 2].min())
    p = np.array(q.p_W, dtype=float)
    p[2] = deck.deck_height - lowest - 1e-6
    return dataclasses.replace(q, p_W=p)


def first_contact(p_W, R_WB, ps: PlatformState, deck, cfg: TouchdownConfig) -> bool:
    """Whether a foot of a body at ``p_W`` (3,), ``R_WB`` (3, 3) is at or below the surface under it."""
    reach = math.sqrt(cfg.gear_half_length ** 2 + cfg.gear_half_width ** 2 + cfg.gear_height ** 2)
    if float(p_W[2]) - reach > max(deck.deck_height, 0.0):
        return False   # no foot can reach the surface (the loop asks at every physics step)
    f, _, surface = _feet_over(p_W, R_WB, feet_B(cfg), ps, deck)
    return bool(np.any(f[:, 2] <= surface))


def _first_report(q, ps: PlatformState, deck, cfg: TouchdownConfig) -> Touchdown:
    """The first-contact part of the report (and, past the gear's limits, its verdict)."""
    p = np.asarray(q.p_W, dtype=float)
    f, over, surf = _feet_over(p, q.R_WB, feet_B(cfg), ps, deck)
    low = int(np.argmin(f[:, 2] - surf))
    on_deck = bool(over[low])   # (by the outline: a deck at ground level is still the deck)
    off = _deck_local(p[None], ps)[0]
    deck_v = _deck_velocity(ps, p[0] - ps.x, p[1] - ps.y, math.cos(ps.theta), math.sin(ps.theta))
    v_rel = np.asarray(q.v_W, dtype=float) - np.array([deck_v[0], deck_v[1], 0.0])
    descent, horiz = float(-v_rel[2]), float(math.hypot(v_rel[0], v_rel[1]))
    mode, why = None, ()
    if not on_deck:
        mode, why = "missed the deck", (f"missed the deck: centre at ({off[0]:+.2f}, {off[1]:+.2f}) m in P, deck is "
                                        f"{deck.deck_size[0]:.2f} x {deck.deck_size[1]:.2f} m",)
    elif descent > cfg.max_descent_speed:
        mode, why = "too hard", (f"too hard: descent {descent:.2f} m/s > gear limit {cfg.max_descent_speed:.2f} m/s",)
    elif horiz > cfg.max_horizontal_speed:
        mode, why = "too fast sideways", (f"too fast sideways: {horiz:.2f} m/s relative to the deck > gear limit "
                                          f"{cfg.max_horizontal_speed:.2f} m/s",)
    off.setflags(write=False)
    v_rel.setflags(write=False)
    return Touchdown(t=q.t, on_deck=on_deck, success=False, reasons=why, offset_P=off, v_rel_W=v_rel,
                     descent_speed=descent, horizontal_speed=horiz, tilt=q.tilt, roll=float(q.rpy[0]),
                     pitch=float(q.rpy[1]), yaw_rel=float(frames.wrap_angle(q.rpy[2] - ps.theta)),
                     penetration=float(surf[low] - f[low, 2]), failure_mode=mode, t_end=q.t if mode else None)


# The settling loop runs ~2000 steps a second of contact on a 3-vector state: it works on
# Python floats (tuples, R as its three rows), ~10x cheaper here than numpy's small-array
# calls; the math is the numpy version's, term for term.


def _mv(R, x):
    """R @ x for R as rows (3 tuples), x (3,)."""
    return (R[0][0] * x[0] + R[0][1] * x[1] + R[0][2] * x[2],
            R[1][0] * x[0] + R[1][1] * x[1] + R[1][2] * x[2],
            R[2][0] * x[0] + R[2][1] * x[1] + R[2][2] * x[2])


def _mtv(R, x):
    """R^T @ x for R as rows, x (3,)."""
    return (R[0][0] * x[0] + R[1][0] * x[1] + R[2][0] * x[2],
            R[0][1] * x[0] + R[1][1] * x[1] + R[2][1] * x[2],
            R[0][2] * x[0] + R[1][2] * x[1] + R[2][2] * x[2])


def _rotate_by(R, w):
    """R @ exp([w]x) (Rodrigues) for R as rows, w (3,) [rad]."""
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    a, b = (1.0, 0.0) if th < 1e-12 else (math.sin(th) / th, (1.0 - math.cos(th)) / (th * th))
    x, y, z = w
    # I + a K + b K^2, K = [w]x, K^2 = w w^T - |w|^2 I
    M = ((1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z),
         (a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z),
         (-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)))
    return tuple(tuple(r[0] * M[0][j] + r[1] * M[1][j] + r[2] * M[2][j] for j in range(3)) for r in R)


@dataclass
class _Body:
    """The rigid body's state while settling: p, v (3,) in W, R_WB as its rows, w_B (3,) body rate."""

    p: tuple
    v: tuple
    R: tuple
    w: tuple


def _contact_forces(b: _Body, ps: PlatformState, deck, cfg: TouchdownConfig, feet):
    """(force_W (3,), torque_B (3,), normal forces (4,), each foot over the deck (4,), the
    feet's heights [m] (4,)) of the feet ``feet`` (4 rows of (3,) in B)."""
    R, p, v = b.R, b.p, b.v
    wx, wy, wz = _mv(R, b.w)
    c, s = math.cos(ps.theta), math.sin(ps.theta)
    hx, hy = 0.5 * deck.deck_size[0], 0.5 * deck.deck_size[1]
    k, d, mu, eps2 = cfg.stiffness_n_per_m, cfg.damping_ns_per_m, cfg.friction_mu, cfg.friction_eps ** 2
    Fx = Fy = Fz = tx = ty = tz = 0.0
    normals, over, heights = [], [], []
    for foot in feet:
        rx, ry, rz = _mv(R, foot)
        fz = p[2] + rz
        dx, dy = p[0] + rx - ps.x, p[1] + ry - ps.y
        on = abs(c * dx + s * dy) <= hx and abs(-s * dx + c * dy) <= hy
        pen = (deck.deck_height if on else 0.0) - fz
        # the foot's velocity v + w x r; its slip against the deck point (v e_theta + omega x r)
        n = max(0.0, k * pen - d * (v[2] + wx * ry - wy * rx)) if pen > 0.0 else 0.0
        dvx, dvy = _deck_velocity(ps, dx, dy, c, s)
        ux = v[0] + wy * rz - wz * ry - dvx
        uy = v[1] + wz * rx - wx * rz - dvy
        f = -mu * n / math.sqrt(ux * ux + uy * uy + eps2)
        gx, gy = f * ux, f * uy
        Fx, Fy, Fz = Fx + gx, Fy + gy, Fz + n
        tx, ty, tz = tx + (ry * n - rz * gy), ty + (rz * gx - rx * n), tz + (rx * gy - ry * gx)
        normals.append(n)
        over.append(on)
        heights.append(fz)
    return (Fx, Fy, Fz), _mtv(R, (tx, ty, tz)), normals, over, heights


def _aero_and_thrust(b: _Body, thrust: float, wind_W, plant):
    """Mass-normalised thrust plus body-frame drag (the plant's model) [m/s^2] in W."""
    dx, dy, dz = body_drag(*_mtv(b.R, (b.v[0] - wind_W[0], b.v[1] - wind_W[1], b.v[2] - wind_W[2])), plant.drag,
                           thrust)
    return _mv(b.R, (-dx, -dy, thrust - dz))


def _attitude_torque(b: _Body, thrust: float, plant):
    """The autopilot levelling roll and pitch (module doc) [N m] in B: the error
    e = vee(Rd^T R - R^T Rd) / 2 against Rd = Rz(yaw), written out."""
    R = b.R
    yaw = math.atan2(R[1][0], R[0][0])
    cy, sy = math.cos(yaw), math.sin(yaw)
    ex = 0.5 * (R[2][1] + sy * R[0][2] - cy * R[1][2])
    ey = 0.5 * (cy * R[0][2] + sy * R[1][2] - R[2][0])
    wn = 1.0 / plant.tau_attitude
    J = plant.inertia_kgm2
    auth = min(1.0, abs(thrust) / plant.g)   # reversed motors steer as well
    return (auth * J[0] * (-wn * wn * ex - 2.0 * wn * b.w[0]), auth * J[1] * (-wn * wn * ey - 2.0 * wn * b.w[1]), 0.0)


def _verdict(b: _Body, deck, cfg: TouchdownConfig, over, heights, tip: tuple[float, float]) -> str | None:
    """A failure seen now, or None."""
    if any(not o and z < deck.deck_height - 0.05 for o, z in zip(over, heights)):
        return "off the edge"
    # The deck is level: the body's roll and pitch relative to it are those of the deck's
    # normal seen from the body, z_B . e_z etc. (magnitudes are what the tip-over test needs).
    z_up_B = b.R[2]                      # world z in body axes
    roll = math.atan2(z_up_B[1], z_up_B[2])
    pitch = math.atan2(-z_up_B[0], math.hypot(z_up_B[1], z_up_B[2]))
    m = math.radians(cfg.tip_margin_deg)
    if abs(roll) > tip[0] + m or abs(pitch) > tip[1] + m:
        return "tipped over"
    return None


def contact_thrust_at(t: float, t0_thrust: float, contact_thrust: float, ramp_s: float, tau: float) -> float:
    """The motors' thrust [m/s^2] ``t`` [s] after first contact: first order (``tau``) behind a
    command that steps (``ramp_s`` = 0) or ramps linearly over ``ramp_s`` from ``t0_thrust``
    to ``contact_thrust`` (exact solutions of the lag, so the step is the old closed form)."""
    if ramp_s <= 0.0:
        return contact_thrust + (t0_thrust - contact_thrust) * math.exp(-t / tau)
    slope = (t0_thrust - contact_thrust) / ramp_s
    tr = min(t, ramp_s)
    y = t0_thrust - slope * tr + slope * tau * (1.0 - math.exp(-tr / tau))
    if t <= ramp_s:
        return y
    return contact_thrust + (y - contact_thrust) * math.exp(-(t - ramp_s) / tau)


def settle(q, ps: PlatformState, motion: _motion.MotionConfig, deck, plant, cfg: TouchdownConfig,
           wind_W=(0.0, 0.0, 0.0), contact_thrust: float = 0.0, ramp_s: float = 0.0) -> Touchdown:
    """Simulate from the first contact (plant state ``q``: a :class:`~alight.scenes.plant.QuadState`,
    platform ``ps``) until the vehicle rests on the deck or fails (module doc).

    ``motion`` moves the deck on; ``plant`` (a PlantConfig) gives mass, inertia, drag and
    the attitude loop; ``wind_W`` (3,) [m/s] is held; the thrust [m/s^2] goes from
    ``q.thrust`` to ``contact_thrust`` (the landing controller's: 0 cuts the motors), at once
    or, with ``ramp_s`` > 0, commanded down linearly over ``ramp_s`` (:func:`contact_thrust_at`).
    """
    first = _first_report(q, ps, deck, cfg)
    if first.failure_mode is not None:
        return first
    R0 = np.asarray(q.R_WB, dtype=float)
    b = _Body(tuple(float(x) for x in q.p_W), tuple(float(x) for x in q.v_W),
              tuple(tuple(float(x) for x in r) for r in R0), (0.0, 0.0, 0.0))
    feet, tip = tuple(tuple(float(x) for x in f) for f in feet_B(cfg)), tip_over_angles(cfg)
    J = tuple(float(x) for x in plant.inertia_kgm2)
    wind = tuple(float(x) for x in wind_W)
    h, m, g = 1.0 / cfg.rate_hz, plant.mass_kg, plant.g
    peak = rest = airborne = 0.0
    mode = None
    n_steps = int(math.ceil(cfg.max_settle_s * cfg.rate_hz))
    for k in range(1, n_steps + 1):
        thrust = contact_thrust_at(k * h, q.thrust, contact_thrust, ramp_s, cfg.motor_tau_s)
        F, tq, n, over, heights = _contact_forces(b, ps, deck, cfg, feet)
        peak = max(peak, sum(n))
        at = _aero_and_thrust(b, thrust, wind, plant)
        ta = _attitude_torque(b, thrust, plant)
        a = (at[0] + F[0] / m, at[1] + F[1] / m, at[2] + F[2] / m - g)
        b.v = tuple(vi + h * ai for vi, ai in zip(b.v, a))
        b.p = tuple(pi + h * vi for pi, vi in zip(b.p, b.v))
        w = b.w
        Jw = (J[0] * w[0], J[1] * w[1], J[2] * w[2])
        gyro = (w[1] * Jw[2] - w[2] * Jw[1], w[2] * Jw[0] - w[0] * Jw[2], w[0] * Jw[1] - w[1] * Jw[0])
        b.w = tuple(wi + h * (qi + ai - gi) / Ji for wi, qi, ai, gi, Ji in zip(w, tq, ta, gyro, J))
        b.R = _rotate_by(b.R, (h * b.w[0], h * b.w[1], h * b.w[2]))
        ps = _motion.advance(motion, ps, h, substep=h)
        mode = _verdict(b, deck, cfg, over, heights, tip)
        if mode is not None:
            break
        airborne = airborne + h if not any(x > 0.0 for x in n) else 0.0
        if airborne >= cfg.bounce_s:
            mode = "bounced off"
            break
        rest = rest + h if _at_rest(b, ps, n, cfg) else 0.0
        if rest >= cfg.settle_hold_s:
            break
    return _outcome(first, b, ps, deck, cfg, mode, rest, peak, q.t + k * h)


def _at_rest(b: _Body, ps: PlatformState, normals, cfg: TouchdownConfig) -> bool:
    """All feet loaded, the body still relative to the deck point under it, its roll and
    pitch rates small."""
    if not all(x > 0.0 for x in normals):
        return False
    dvx, dvy = _deck_velocity(ps, b.p[0] - ps.x, b.p[1] - ps.y, math.cos(ps.theta), math.sin(ps.theta))
    vx, vy = b.v[0] - dvx, b.v[1] - dvy
    return (math.sqrt(vx * vx + vy * vy + b.v[2] * b.v[2]) < cfg.settle_speed
            and math.hypot(b.w[0], b.w[1]) < math.radians(cfg.settle_rate_deg))


def _outcome(first: Touchdown, b: _Body, ps: PlatformState, deck, cfg: TouchdownConfig,
             mode: str | None, rest: float, peak: float, t_end: float) -> Touchdown:
    p, R = np.array(b.p), np.array(b.R)
    off = _deck_local(p[None], ps)[0]
    off.setflags(write=False)
    settle_time = None
    if mode is None and rest >= cfg.settle_hold_s:
        settle_time = t_end - first.t - cfg.settle_hold_s
        inside = _feet_over(p, R, feet_B(cfg), ps, deck)[1]
        if not np.all(inside):
            mode = "off the edge"
    elif mode is None:
        mode = "did not settle"
    why = {None: (), "off the edge": (f"off the edge: at ({off[0]:+.2f}, {off[1]:+.2f}) m in P a foot is past the "
                                      f"{deck.deck_size[0]:.2f} x {deck.deck_size[1]:.2f} m deck",),
           "tipped over": (f"tipped over: roll or pitch relative to the deck past the gear's tip-over angles "
                           f"({', '.join(f'{math.degrees(a):.0f}' for a in tip_over_angles(cfg))} deg) by "
                           f"{cfg.tip_margin_deg:.0f} deg",),
           "bounced off": (f"bounced off: no foot on the deck for {cfg.bounce_s:.2f} s",),
           "did not settle": (f"did not settle within {cfg.max_settle_s:.1f} s",)}[mode]
    return Touchdown(**{**first.__dict__, "success": mode is None, "reasons": why, "failure_mode": mode,
                        "settle_time_s": settle_time, "peak_force_n": peak, "rest_offset_P": off, "t_end": t_end})
