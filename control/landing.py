"""Landing controller: follow a planned descent relative to the moving target.

The plan (:mod:`alight.control.planner`) is target-relative: at time t it gives the
quadrotor's offset from the tag ``(x, z)`` along the platform's heading and up, its
relative velocity ``(xdot, zdot)`` and its acceleration ``(xddot, zddot)`` in the
moving frame L. The reference in W is formed from the *current* target state
(estimate or truth), so a target that speeds up, slows down or turns drags the
reference with it: the plan is followed in the platform's path frame, whose axes
turn with the heading at the yaw rate omega (:meth:`~alight.control.pid.TargetState.carried_W`)::

    p_ref = p_tag + x e_x + z e_z              e_x: target heading, e_z: up
    v_ref = v_tag + xdot e_x + zdot e_z + (omega x) e_y      (lateral offset 0)
    a_ff  = xddot e_x + zddot e_z + a_tag + (2 omega xdot) e_y - (omega^2 x) e_x

with ``a_tag`` the target's forward and centripetal ``v omega e_y`` acceleration. Before
the level-off (:meth:`LandingController.lead_P`) the reference also leads by the
speed the level-off will lose to the drag, and the plan then ends behind the tag by what
that lead carries the vehicle ahead (:func:`level_carry`), not at the tag centre; with
``level_across`` (the default) the lead goes across the path too, counting the deck's
centripetal acceleration, is carried into W with the frame's turn, and the reference aims
outside the turn by what it carries the vehicle across (:meth:`LandingController.aim_across`). The
plan itself is solved in the x-z plane without the frame's rotation terms (its dynamics
do not see them: at 10 m/s on a 30 m circle the Coriolis term 2 omega xdot is
0.7 m/s^2 at 1 m/s of relative speed, which the feed-forward above supplies and the
PID holds); they vanish at the touchdown, where x and xdot go to 0.

and a position PID (:class:`alight.control.pid.PositionController`) corrects the
error ``p_ref - p`` around the feed-forward ``a_ff`` (the plan's thrust and pitch,
rotated into W by the platform heading: the thrust vector ``a_ff + g e_z + D v + n e_z``,
``n`` the drag's vertical part in forward flight, equals the plan's
``a_z [sin theta e_x + cos theta e_z]`` when the model holds).
Yaw follows the target heading. After the plan's end the reference keeps descending at
``final_descent_speed`` relative to the deck until touchdown, so a plan that ends just
above the deck still lands. By default the plan ends at rest 0.1 m up, below the gear's
0.2 m, so the gear meets the deck inside the plan's flare (0.2-1.0 m/s measured; in a
5 m/s headwind the fast contacts, the vehicle lagging the flare, tipped over); with
``end_descending`` it ends descending at ``final_descent_speed`` (the `speed` preset's:
0.3 m up, 10 cm above the contact height, at 0.6 m/s, on the nested pad, whose small tag
stays readable down to the deck) and the contact comes at that steady speed, the vehicle
level.

:func:`landing_request` builds the planning problem from the current state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..config import configclass, param
from .command import AttitudeCommand
from .pid import PositionController, PositionControllerConfig, TargetState
from .planner import LandingFrame, Plan, PlannerConfig, PlanRequest, PlanSample, horizon_for, plan_sample

__all__ = [
    "LandingConfig",
    "LandingReference",
    "landing_frame",
    "landing_request",
    "landing_reference",
    "LandingController",
]


@configclass
class LandingConfig:
    """Landing-controller settings (chosen here; the paper gives no numbers)."""

    position: PositionControllerConfig = field(default_factory=PositionControllerConfig)
    max_tilt_deg: float = param(35.0, gt=0.0, lt=90.0,
                                doc="[deg] tilt limit while landing: the plan's pitch bound (the M100's 35 deg), "
                                    "so the feed-forward is never cut")
    end_height: float = param(0.1, ge=-1.0, le=10.0,
                              doc="[m] planned end height of the body origin above the deck top: 0.1 m, half "
                                  "the gear's 0.2 m, so that, the plan ending at rest, the gear touches shortly "
                                  "before the plan ends while still descending (measured 0.2-1.0 m/s at contact; 0 "
                                  "gave 0.7-1.0 against the gear's 1 m/s limit). The speed preset, with end_descending, "
                                  "sets 0.3 m, 10 cm above the gear, where the plan hands over to the constant final "
                                  "descent")
    final_descent_speed: float = param(0.3, gt=0.0, le=2.0,
                                       doc="[m/s] descent relative to the deck after the plan ends (with "
                                           "end_descending also at its end; the speed preset sets 0.6, measured "
                                           "against 0.5 and 0.7 "
                                           "in the headwind, at 18 m/s, on the circle and stop-and-go: bench/RESULTS.md "
                                           "2026-12-24)")
    end_descending: bool = param(False, doc="the plan ends at end_height descending at final_descent_speed, and the "
                                            "reference goes on down at that speed to the contact: the contact comes "
                                            "at a known, steady descent, the level-off complete (with end_height 0.3, "
                                            "final_descent_speed 0.6: the `speed` preset's, on the nested pad). Off "
                                            "by default: the final 0.6 m are slower, and with the single 0.5 m tag, "
                                            "which overfills the view there, the fast scenario slid off 2 of 8 "
                                            "(measured, bench/RESULTS.md 2026-12-24); False: the plan ends at rest")
    contact_thrust: str = param("cut", choices=("cut", "idle", "reverse"),
                                doc="on contact (the autopilot's landing detection): cut the motors, idle them "
                                    "at idle_thrust of hover (keeps some attitude authority while settling), or "
                                    "reverse them to press the gear down with reverse_thrust (DART's reverse "
                                    "thrust at contact, Tunney et al. 2025; needs reversible ESCs, which the "
                                    "M100 does not have: a what-if, never the default)")
    reverse_thrust: float = param(0.3, ge=0.0, le=2.0,
                                  doc="[g] downward thrust of 'reverse' (chosen: reversed propellers give a "
                                      "fraction of their forward thrust; DART publishes no number)")
    level_lead_s: float = param(0.15, ge=0.0, le=2.0,
                                doc="[s] level off this long before the predicted contact: the tilt is "
                                    "limited to 0 once the lowest foot's (the gear under the reported attitude) "
                                    "predicted contact (contact_prediction) is this near (DART's 'level "
                                    "just before touchdown', Tunney et al. "
                                    "2025: all feet meet the deck together; latched for the attempt; 0: land at "
                                    "the flight tilt)")
    contact_prediction: str = param("plan", choices=("descent", "plan"),
                                    doc="how the level-off predicts the contact "
                                        "(:meth:`LandingController.contact_in`): along the plan's descent, which "
                                        "flares at its end unless end_descending (since 2026-12-24), or the lowest foot's height over the descent speed now (before: traced in a "
                                        "headwind it levelled 0.41 s before the contact instead of 0.15 s and lost "
                                        "the pace of 0.4 s of unopposed drag)")
    contact_error: str = param("split", choices=("hold", "pid", "split"),
                               doc="with contact_prediction 'plan': the vehicle's vertical error from the "
                                   "reference in the prediction: its speed error held ('hold'), or taken out as "
                                   "the position PID's closed loop does (kp, kd of position.z: 'pid'), or 'pid' "
                                   "for the lead's latch and 'hold' for the level-off's start ('split': a "
                                   "vehicle descending faster than its plan never levels late); held, a "
                                   "vehicle 0.2 m/s faster than its plan 0.6 s out was predicted to touch 0.3 s "
                                   "early, and the lead latched then was held that much longer (measured on the "
                                   "circle)")
    level_tilt_deg: float = param(0.0, ge=0.0, lt=90.0,
                                  doc="[deg] the tilt limit of the level-off (0: level)")
    level_flare_deg: float = param(3.0, ge=0.0, le=15.0,
                                   doc="[deg] with level_tilt_deg 0: the level-off aims the thrust this far "
                                       "back of vertical along the heading (nose up, the height held), so "
                                       "the attitude passes level sooner and what is left of it at the contact "
                                       "is nose up: the rear feet meet the deck first (at 20 m/s of air a "
                                       "contact 3 deg nose down tips over once 0.6 m/s behind the deck, one 3-6 "
                                       "deg nose up never: bench/bench_tipping.py); its deceleration, g "
                                       "tan(flare), is led and aimed for with the drag's (level_carry_P, "
                                       ":meth:`LandingController.level_loss`). Chosen 3 (2026-12-25; 0, level, "
                                       "before): with position.drag_down_lean the geometric speed preset's 20 "
                                       "m/s 38 -> 44 of 50 at 7.4 cm, every other cell within a flight and "
                                       "0.5 cm; 2 / 4 deg without drag_down_lean 33 / 40 of 50 "
                                       "(bench/RESULTS.md)")
    level_compensate: bool = param(True, doc="before the level-off, lead the reference by what the level-off "
                                              "will lose: once level the thrust holds no drag, the vehicle falls "
                                              "behind the deck by the drag it was holding (the drag model on the "
                                              "air speed and the PID's integral) over the level-off's real length "
                                              "(level_lead_s plus the lifted front foot's descent), so it gains that "
                                              "speed over the ramp first (level_ramp_s, :func:`lead_ramp`; "
                                              ":meth:`LandingController.level_lead`; on "
                                              "since 2026-12-24, off before)")
    level_ramp_s: float = param(0.5, gt=0.0, le=5.0,
                                doc="[s] the lead's speed is gained over this long before the level-off (chosen); "
                                    "with level_ramp_max_s above it, longer where the tilt margin cannot gain it "
                                    "in this long (:func:`lead_ramp`)")
    level_ramp_max_s: float = param(0.5, gt=0.0, le=5.0,
                                    doc="[s] with level_cap: where the tilt margin cannot gain the whole lead over "
                                        "level_ramp_s, the ramp is lengthened to the shortest that can, at most "
                                        "this (:func:`lead_ramp`; 18 m/s of air: ~0.7 s, 20 m/s: this); the "
                                        "default, level_ramp_s's 0.5 (or any value not above level_ramp_s), never "
                                        "lengthens it; the ramp is taken afresh each step until the lead latches, "
                                        "so a noisy force held can latch a ramp other than the plan's end counted. "
                                        "Measured (geometric, "
                                        "seeds 0-49, 2026-12-24): at 20 m/s 0.5 / 1.0 / 2.0 landed 36 / 42 / 43 of "
                                        "50 at median offsets of 6.5 / 10.2 / 15.2 cm (the contacts -0.69 / -0.49 / "
                                        "-0.24 m/s at the median: the longer lead meets the deck nearer its "
                                        "speed), but at 18 m/s 50 / 48 / 46 of 50 at 5.0 / 12.7 / 11.2 cm: the "
                                        "longer lead, near the tilt limit, is followed late, and the plan's end, "
                                        "which counts it as flown, ends the contacts 0.1 m further behind the tag "
                                        "(bench/RESULTS.md)")
    level_cap: bool = param(True, doc="with level_compensate: cap the lead within the airframe's tilt margin "
                                      "(level_authority, :func:`lead_cap`); off: uncapped (before 2026-12-24)")
    level_authority: float = param(0.8, gt=0.0, le=1.0,
                                   doc="with level_cap: the share of the airframe's tilt margin the "
                                       "lead may use (:func:`lead_cap`): the lead's speed gained over "
                                       "the ramp R (:func:`lead_ramp`) and held needs a forward acceleration of "
                                       "dv / R plus the drag of dv, from what max_tilt_deg leaves beyond the force "
                                       "held ((g + n) tan(max tilt) - |a_d|, n the drag's vertical part); a lead "
                                       "past it is scaled down and the plan's "
                                       "end (level_aim) carries the scaled lead. At 20 m/s the M100 holds "
                                       "31 of its 35 deg and cannot gain the 1 m/s the level-off loses in "
                                       "0.5 s (measured, geometric, uncapped: contacts a median 0.26 m behind "
                                       "the tag, the 10th percentile 0.50 m, the plan ending 0.38 m behind for "
                                       "a lead that saturated). 1.0 (the whole margin) measured worse at 20 m/s "
                                       "(bench/RESULTS.md)")
    level_aim: bool = param(True, doc="with level_compensate: the plan ends behind the tag by what the lead will "
                                      "carry the vehicle ahead (:func:`level_carry`), so the contact is at the "
                                      "tag, not ahead of it; with level_across the reference also aims across "
                                      "(:meth:`LandingController.aim_across`)")
    level_across: bool = param(True, doc="with level_compensate: the level-off's loss is led across the path "
                                          "too, and the deck's centripetal acceleration (v omega, which the "
                                          "reference feeds forward and the level vehicle no longer follows) "
                                          "counted in it; with level_aim the reference is moved across by what "
                                          "that lead carries the vehicle (:func:`level_carry_P`), blended in over "
                                          "level_ramp_s from the landing's start. Off: across the path the loss "
                                          "is left to the PID (on a 30 m circle at 10 m/s the contacts came "
                                          "0.6-0.8 m/s sideways)")
    contact_descent_mps: float = param(0.5, gt=0.0, le=3.0,
                                       doc="[m/s] the descent speed at contact :func:`level_carry` assumes for the "
                                           "lifted foot's time when the plan ends at rest (end_descending off; "
                                           "measured: a median 0.5-0.6 m/s at first contact in the headwind cell); "
                                           "with end_descending the contact comes at final_descent_speed, which is "
                                           "used (a median 0.60 m/s measured)")
    attitude_tau_s: float = param(0.1, gt=0.0, le=2.0,
                                  doc="[s] the autopilot's attitude time constant the level-off's loss is predicted "
                                      "with (its own airframe's: the M100 plant's tau_attitude)")
    contact_ramp_s: float = param(0.0, ge=0.0, le=5.0,
                                  doc="[s] on contact the thrust is commanded down to the contact thrust "
                                      "linearly over this long (0: at once)")
    idle_thrust: float = param(0.1, ge=0.0, lt=1.0, doc="idle thrust as a fraction of hover (chosen)")

    def contact_thrust_accel(self, g: float) -> float:
        """Thrust acceleration [m/s^2] along body z commanded on contact (negative: reversed)."""
        return {"cut": 0.0, "idle": self.idle_thrust * g, "reverse": -self.reverse_thrust * g}[self.contact_thrust]


@dataclass(frozen=True, eq=False)
class LandingReference:
    """Reference at one time: ``p_W`` [m], ``v_W`` [m/s], ``a_ff_W`` [m/s^2] (3,) in W;
    the plan sample it came from; ``phase`` "plan" or "final" (after the plan)."""

    p_W: np.ndarray
    v_W: np.ndarray
    a_ff_W: np.ndarray
    sample: PlanSample
    phase: str


def landing_frame(t: float, target: TargetState) -> LandingFrame:
    """Frame L anchored at the target at time ``t`` [s] (origin the tag centre)."""
    return LandingFrame(float(t), tuple(float(x) for x in target.p_W), float(target.theta), float(target.v))


def landing_request(t: float, p_W, v_W, target: TargetState, cfg: LandingConfig = LandingConfig(),
                    planner_cfg: PlannerConfig = PlannerConfig(), horizon: float | None = None,
                    wind_W=None, feet_B=None, integral_W=None) -> PlanRequest:
    """The planning problem from the quadrotor at ``p_W``, ``v_W`` (3,) [m, m/s] in W
    at time ``t`` [s] to the deck: end ``[-c, 0, end_height, 0]`` (zero relative velocity;
    with ``end_descending`` the vertical one ``-final_descent_speed``;
    ``c`` 0, the tag centre, unless the level-off's lead will carry the vehicle ahead:
    :func:`level_carry`, with the gear's ``feet_B`` (n, 3) [m] and the position PID's
    integral ``integral_W`` (3,) [m/s^2], the disturbance it holds, which the level-off
    loses too); ``horizon`` [s] defaults to
    :func:`horizon_for`. The plan's drag acts on the platform's speed less the wind
    estimate ``wind_W`` (3,) [m/s] along its heading (None: still air): a headwind's drag is
    budgeted in the plan's lean."""
    frame = landing_frame(t, target)
    start = frame.state_from_W(t, p_W, v_W)
    v_air = float(target.v) - (0.0 if wind_W is None else float(np.asarray(wind_W, dtype=float) @ target.e_x))
    held = 0.0 if integral_W is None else float(np.asarray(integral_W, dtype=float)[:2] @ target.e_x[:2])
    lead = cfg.level_compensate and cfg.level_aim and cfg.level_lead_s > 0.0
    if lead and cfg.level_across:   # the lean and the level-off's length from the force across too
        carry = float(level_carry_P(cfg, held_force_P(cfg, target, wind_W, integral_W), feet_B,
                                    air_P(target, wind_W))[0])
    else:
        carry = level_carry(cfg, v_air, feet_B, held) if lead else 0.0
    end = np.array([-carry, 0.0, cfg.end_height, -cfg.final_descent_speed if cfg.end_descending else 0.0])
    T = horizon_for(start, end, planner_cfg) if horizon is None else float(horizon)
    return PlanRequest(start=start, end=end, horizon=T, v_platform=v_air, t0=float(t))


def level_carry(cfg: LandingConfig, v_air: float, feet_B=None, held: float = 0.0) -> float:
    """[m] how far ahead of the plan's end the level-off's lead carries the vehicle along the
    track by the contact, in steady flight at the air speed ``v_air`` [m/s] along it, the
    lead's speed gained over exactly the ramp R (:func:`lead_ramp`) and followed: the force
    held, ``a_d = drag_gain(v_air) v_air + held`` (the PID's integral along the track
    [m/s^2]), leans the vehicle ``atan(a_d / (g + n))`` (``n`` the drag's vertical part at
    ``v_air``; pitch only; a crosswind's roll left out), so that
    levelling lifts its lowest foot (of ``feet_B`` (n, 3) [m] in B; none: no lift) and the
    level-off lasts ``T = level_lead_s + lift / v_c`` (the descent speed at contact:
    ``final_descent_speed`` with ``end_descending``, else the assumed ``contact_descent_mps``;
    :meth:`LandingController.level_loss` predicts it along the plan); it
    loses ``dv`` (:func:`_level_off_loss`), gained over R first: carried
    ``dv R / 2`` during the gain and ``dv T`` less the position lost while it is lost (21 cm
    in 15 m/s of air, 18 cm at 14 m/s, with the speed preset's 0.6 m/s contact descent; 23 and 20 cm
    with the default end's assumed 0.5; the lead capped by :func:`lead_cap` where the tilt runs short)."""
    a_d = cfg.position.drag_gain_xy(v_air, 0.0) * v_air + float(held)
    # nose down into the drag: the front feet lower
    return float(level_carry_P(cfg, (a_d, 0.0), feet_B, (v_air, 0.0))[0])


def air_P(target: TargetState, wind_W=None) -> np.ndarray:
    """(2,) [m/s] the air speed along and across the track of a vehicle moving with the deck:
    the deck's velocity less the wind estimate ``wind_W`` (3,) (None: still air)."""
    w = np.zeros(2) if wind_W is None else np.asarray(wind_W, dtype=float)[:2]
    return np.array([float(target.v) - float(w @ target.e_x[:2]), -float(w @ target.e_y[:2])])


def _g_held(cfg: LandingConfig, u_air_P) -> float:
    """[m/s^2] what the thrust holds up in level flight at the air speed ``u_air_P`` (2,) [m/s]:
    g and the drag's vertical part (``PositionControllerConfig.drag_down``)."""
    u = np.asarray(u_air_P, dtype=float).reshape(2)
    return cfg.position.g + cfg.position.drag_down(float(u[0]), float(u[1]))


def _tilt_margin(cfg: LandingConfig, a_d_P, u_air_P) -> tuple[float, float]:
    """([m/s^2] the forward acceleration the tilt limit leaves beyond the force held
    ``a_d_P`` (2,), [1/s] the drag's slope at the air speed ``u_air_P`` (2,)): :func:`lead_cap`."""
    pc = cfg.position
    # at the tilt limit the thrust holds the height against g and the drag's vertical part
    margin = (_g_held(cfg, u_air_P) * math.tan(math.radians(cfg.max_tilt_deg))
              - float(np.hypot(*np.asarray(a_d_P, dtype=float))))
    return margin, pc.drag_xy + 2.0 * pc.drag_quad_xy * float(np.hypot(*np.asarray(u_air_P, dtype=float)))


def _ramp_from(cfg: LandingConfig, n: float, margin: float, slope: float) -> float:
    """[s] :func:`lead_ramp` for a lead of ``n`` [m/s] and the tilt margin's ``margin``
    [m/s^2] and drag slope ``slope`` [1/s] (:func:`_tilt_margin`)."""
    R0 = cfg.level_ramp_s
    if cfg.level_ramp_max_s <= R0 or n <= 0.0 or margin <= 0.0:
        return R0
    k = cfg.level_authority * margin / n - slope     # 1/R that gains exactly |dv|
    if k >= 1.0 / R0:
        return R0
    return cfg.level_ramp_max_s if k <= 1.0 / cfg.level_ramp_max_s else 1.0 / k


def lead_cap_ramp(cfg: LandingConfig, a_d_P, u_air_P, loss_P) -> tuple[float, float]:
    """(:func:`lead_cap`, :func:`lead_ramp`) of the lead ``loss_P`` (2,) [m/s], from one tilt
    margin: the factor on the lead and the ramp [s] it is gained over."""
    if not cfg.level_cap:
        return 1.0, cfg.level_ramp_s
    n = float(np.hypot(*np.asarray(loss_P, dtype=float)))
    margin, slope = _tilt_margin(cfg, a_d_P, u_air_P)
    R = _ramp_from(cfg, n, margin, slope)
    dv_max = cfg.level_authority * max(0.0, margin) / (1.0 / R + slope)
    return (1.0 if n <= dv_max else dv_max / n), R


def lead_ramp(cfg: LandingConfig, a_d_P, u_air_P, loss_P) -> float:
    """[s] how long the level-off's lead ``loss_P`` (2,) [m/s] is gained over: ``level_ramp_s``,
    or, with ``level_cap`` where the tilt margin cannot gain it that fast (:func:`lead_cap`),
    the shortest ramp R that can, ``share margin / (1/R + k') = |dv|``, at most
    ``level_ramp_max_s`` (``a_d_P`` (2,) [m/s^2] the force held, ``u_air_P`` (2,) [m/s] the air
    speed). No margin at all: ``level_ramp_s`` (no lead to gain)."""
    return lead_cap_ramp(cfg, a_d_P, u_air_P, loss_P)[1]


def lead_cap(cfg: LandingConfig, a_d_P, u_air_P, loss_P) -> float:
    """The factor in [0, 1] on the level-off's lead ``loss_P`` (2,) [m/s] that the airframe
    can gain over the ramp R (:func:`lead_ramp`: ``level_ramp_s``, longer up to
    ``level_ramp_max_s`` where the margin is short) and hold (``level_authority``; 1 without ``level_cap``;
    0 where the force held already needs the whole tilt; ~0 at 22 m/s, the M100's top speed, where
    the fit, 0.4 deg short of the plant's 35 deg there, leaves 0.11 m/s^2 and 0.03 m/s): holding
    the force ``a_d_P`` (2,) [m/s^2] leaves ``(g + n) tan(max_tilt_deg) - |a_d|`` of forward
    acceleration at the tilt limit (``n`` the drag's vertical part at the air speed,
    ``PositionControllerConfig.drag_down``, which the thrust holds too); gaining ``dv`` in R
    and holding it takes ``dv / R +
    k' dv`` (``k'`` the drag's slope ``drag_xy + 2 drag_quad_xy |u|`` at the air speed
    ``u_air_P`` (2,) [m/s]), so ``dv <= share * margin / (1/R + k')``. For the M100's fit:
    14 m/s of air allows 1.15 m/s (the level-off loses ~0.5), 18 m/s 0.60, 20 m/s 0.31 (it
    loses ~1.0)."""
    return lead_cap_ramp(cfg, a_d_P, u_air_P, loss_P)[0]


def level_carry_P(cfg: LandingConfig, a_d_P, feet_B=None, u_air_P=None) -> np.ndarray:
    """(2,) [m] how far ahead along and across the track (P's x, y) the level-off's lead
    carries the vehicle by the contact when it holds the horizontal force ``a_d_P`` (2,)
    [m/s^2] (along, across: the drag on the air speed, the PID's integral and, across, the
    deck's centripetal acceleration; see :func:`level_carry`, whose sums this is, per axis):
    the vehicle leans along ``a_d_P`` (pitch and roll), so that levelling lifts its lowest
    foot by the combined lean and the level-off lasts ``T = level_lead_s + lift / v_c``; each
    axis carries ``a (c dv_per (R/2 + T) - dx_per)`` (:func:`_level_off_loss`), ``c`` the
    lead's cap (:func:`lead_cap`) and R its ramp (:func:`lead_ramp`), at the air speed
    ``u_air_P`` (2,) [m/s]; without it ``c`` 1, R ``level_ramp_s`` and the lean against g
    alone: the position lost during the level-off is lost whether or not it was led. With
    ``level_flare_deg`` the flare's deceleration along (``g tan(flare)``) is lost with ``a``."""
    pc = cfg.position
    a = np.asarray(a_d_P, dtype=float).reshape(2)
    lift = 0.0
    if feet_B is not None:
        feet = np.asarray(feet_B, dtype=float).reshape(-1, 3)
        gz = pc.g if u_air_P is None else _g_held(cfg, u_air_P)
        up = np.array([-a[0], -a[1], gz]) / math.sqrt(a[0] ** 2 + a[1] ** 2 + gz ** 2)
        lift = _lowest_foot_z(feet) - _lowest_foot_z(feet, up)   # leaning into the force lowers those feet
    v_c = cfg.final_descent_speed if cfg.end_descending else cfg.contact_descent_mps
    T = cfg.level_lead_s + max(0.0, lift) / v_c
    dv_per, dx_per = _level_off_loss(T, cfg.attitude_tau_s)
    lost = a + np.array([_flare_decel(cfg), 0.0])   # the flare's deceleration is lost with the force held
    if u_air_P is None:
        c, R = 1.0, cfg.level_ramp_s
    else:
        c, R = lead_cap_ramp(cfg, a, u_air_P, lost * dv_per)
    return lost * (c * dv_per * (0.5 * R + T) - dx_per)


def held_force_P(cfg: LandingConfig, target: TargetState, wind_W=None, integral_W=None) -> np.ndarray:
    """(2,) [m/s^2] the horizontal force (along, across the track) a vehicle moving with the
    deck holds and loses once level (:func:`level_carry_P`): the drag model on its air speed
    (the deck's velocity less the wind estimate ``wind_W``), the PID's integral
    ``integral_W`` (3,) and, across, the deck's centripetal acceleration ``v omega``."""
    ex, ey = target.e_x[:2], target.e_y[:2]
    u = air_P(target, wind_W)
    held = np.zeros(2) if integral_W is None else np.asarray(integral_W, dtype=float)[:2]
    a = cfg.position.drag_gain_xy(u[0], u[1]) * u + np.array([held @ ex, held @ ey])
    return a + np.array([0.0, float(target.v) * float(target.omega)])


def _flare_decel(cfg: LandingConfig) -> float:
    """[m/s^2] the deceleration along the heading of the level-off's flare (``level_flare_deg``)."""
    return cfg.position.g * math.tan(math.radians(cfg.level_flare_deg))


def _level_off_loss(T: float, tau: float) -> tuple[float, float]:
    """([s], [s^2]) per unit of the drag held [m/s^2]: the velocity and the position a vehicle
    loses against the deck over a level-off of ``T`` [s] while its attitude follows the level
    command at the time constant ``tau`` [s]: ``T - tau (1 - e^(-T/tau))`` and ``T^2/2 - tau T
    + tau^2 (1 - e^(-T/tau))``."""
    e = -math.expm1(-T / tau)
    return T - tau * e, 0.5 * T * T - tau * T + tau * tau * e


def _pd_error(e0: float, ev: float, s, kp: float, kd: float) -> np.ndarray:
    """[m] the error ``e(s)`` of ``e'' + kd e' + kp e = 0`` (a PD loop's, the plant's lags
    and the integral neglected) from ``e(0) = e0`` [m], ``e'(0) = ev`` [m/s] at the times
    ``s`` [s] (array): a speed error does not persist, the loop takes it out (kp 3, kd 3:
    wn 1.7 rad/s, damping 0.87; 0.6 s on, a speed error has moved the vehicle 0.23 s of it,
    against 0.6 s held)."""
    s = np.asarray(s, dtype=float)
    wn = math.sqrt(max(kp, 1e-12))
    zeta = kd / (2.0 * wn)
    decay = np.exp(-zeta * wn * s)
    if abs(zeta - 1.0) < 1e-6:
        return decay * (e0 + (ev + wn * e0) * s)
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        return decay * (e0 * np.cos(wd * s) + (ev + zeta * wn * e0) / wd * np.sin(wd * s))
    r = wn * math.sqrt(zeta * zeta - 1.0)
    return decay * (e0 * np.cosh(r * s) + (ev + zeta * wn * e0) / r * np.sinh(r * s))


def _lowest_foot_z(feet_B: np.ndarray, up_B=None) -> float:
    """[m] the lowest foot's height relative to the body origin, the feet ``feet_B`` (n, 3) in
    B turned by the attitude whose world-up row is ``up_B`` (3,) (R_WB's last row; None:
    level)."""
    return float(np.min(feet_B[:, 2] if up_B is None else feet_B @ np.asarray(up_B, dtype=float)))


def landing_reference(plan: Plan, t: float, target: TargetState,
                      cfg: LandingConfig = LandingConfig(), lead_P=None) -> LandingReference:
    """Reference in W at time ``t`` [s] from ``plan`` and the current ``target`` (module doc).
    ``lead_P``: (position, velocity, acceleration) (3,) each [m, m/s, m/s^2] added to the
    plan's relative motion in the target's axes (forward, left, up) before it is carried
    into W, so that a lead across a turning deck gets its rotating-frame terms (on a 30 m
    circle at 10 m/s a 0.5 m/s lead's Coriolis term is 0.33 m/s^2)."""
    s = plan_sample(plan, t)
    phase = "plan"
    if t >= plan.t_end:
        phase = "final"
        dz = cfg.final_descent_speed * (t - plan.t_end)
        s = PlanSample(s.x, 0.0, s.z - dz, -cfg.final_descent_speed, s.a_z, s.theta, 0.0, 0.0)
    r, vr, ar = np.array([s.x, 0.0, s.z]), np.array([s.xdot, 0.0, s.zdot]), np.array([s.xddot, 0.0, s.zddot])
    if lead_P is not None:
        r, vr, ar = (x + np.asarray(d, dtype=float) for x, d in zip((r, vr, ar), lead_P))
    p, v, a = target.carried_W(r, vr, ar)
    return LandingReference(p, v, a, s, phase)


class LandingController:
    """Follows a plan with PID correction; holds the PID state across re-plans.

    ``update(t, dt, p_W, v_W, target)`` returns ``(command, reference, error_W)``
    where ``error_W = p_ref - p`` (3,) [m] is what the mission's abort check uses.
    """

    def __init__(self, plan: Plan, cfg: LandingConfig = LandingConfig(), integral_accel=None,
                 gear_height: float = 0.0, feet_B=None):
        if not plan.success:
            raise ValueError(f"LandingController: the plan failed ({plan.reason}); keep tracking instead")
        self.cfg = cfg
        self.plan = plan
        self.gear_height = float(gear_height)
        # the gear's feet (n, 3) [m] in B (its own airframe's geometry), else one foot gear_height below
        self.feet_B = (np.array([[0.0, 0.0, -self.gear_height]]) if feet_B is None
                       else np.asarray(feet_B, dtype=float).reshape(-1, 3))
        self._levelled = False   # this attempt's level-off has begun (latched)
        # (start time [s], speed along, across the path [m/s], ramp [s]) of the level-off's lead (latched)
        self._lead = None
        self._aim = None    # (first update's time [s], latched across aim [m] or None) with level_across
        self._applied = (np.zeros(3), np.zeros(3))   # the lead (position, velocity) of the last update
        self._pc = PositionController(cfg.position)
        if integral_accel is not None:   # the tracker's held-off disturbance (wind): a bumpless hand-over
            self._pc.preload(integral_accel)

    def integral_accel(self) -> np.ndarray:
        """(3,) [m/s^2]: the position PID's integral terms now (hand back on a go-around)."""
        return self._pc.integral_accel()

    def unled(self, p_W, v_W) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) (3,) each in W less the level-off's lead the last update applied
        (:meth:`lead_P`, with the aim across and the turning frame's terms; :meth:`level_lead`
        with ``level_across`` off): where a re-plan must start from, so that the plan plus the lead
        stays where the plan alone was (a re-plan from the led state planned the lead's surplus
        away, and the lead was added on top again: measured, the lead was lost)."""
        dp, dv = self._applied
        return np.asarray(p_W, dtype=float) - dp, np.asarray(v_W, dtype=float) - dv

    def set_plan(self, plan: Plan) -> None:
        """Switch to a re-plan; a failed plan raises ValueError and the current one is kept.
        The level-off's lead stays latched across re-plans: plan them from :meth:`unled`."""
        if not plan.success:
            raise ValueError(f"LandingController.set_plan: the plan failed ({plan.reason})")
        self.plan = plan

    def update(self, t: float, dt: float, p_W, v_W, target: TargetState, R_WB=None,
               wind_W=None) -> tuple[AttitudeCommand, LandingReference, np.ndarray]:
        """One step; ``R_WB`` (3, 3): the attitude the navigation reports (for the level-off's
        lowest foot; None: the feet straight below); ``wind_W`` (3,): the wind estimate the
        drag is compensated with (None: still air). The reference returned, and the error
        against it, include the level-off's lead while it is applied (with ``level_across``
        :meth:`lead_P` and :meth:`aim_across` in the target's axes, carried into W by
        :func:`landing_reference`; without, :meth:`level_lead` added in W)."""
        ref = landing_reference(self.plan, t, target, self.cfg)
        if not self._levelled:   # latched: once begun, this attempt stays level to the contact
            contact_s = self.contact_in(p_W, v_W, target, R_WB, t, self._error("level"))   # once a step
            self._levelled = self.levelling(p_W, v_W, target, R_WB, t, contact_s=contact_s)
            if self._lead is None and self._error("lead") != self._error("level"):   # latched: not needed
                contact_s = self.contact_in(p_W, v_W, target, R_WB, t, self._error("lead"))
        level = self._levelled
        self._applied = (np.zeros(3), np.zeros(3))
        if self.cfg.level_compensate and not level and self.cfg.level_lead_s > 0.0:
            if self.cfg.level_across:   # in the path's axes, carried with the deck's turn
                dp, dv, da = self.lead_P(t, p_W, v_W, target, R_WB, wind_W, contact_s=contact_s)
                if self.cfg.level_aim:
                    ap, av = self.aim_across(t, target, wind_W)
                    dp, dv = dp + ap, dv + av
                led = landing_reference(self.plan, t, target, self.cfg, lead_P=(dp, dv, da))
                self._applied = (led.p_W - ref.p_W, led.v_W - ref.v_W)
                ref = led
            else:
                dp, dv, da = self.level_lead(t, p_W, v_W, target, R_WB, wind_W, contact_s=contact_s)
                ref = LandingReference(ref.p_W + dp, ref.v_W + dv, ref.a_ff_W + da, ref.sample, ref.phase)
                self._applied = (dp, dv)
        max_tilt = math.radians(self.cfg.level_tilt_deg if level else self.cfg.max_tilt_deg)
        cmd, _ = self._pc.update(dt, p_W, v_W, ref.p_W, ref.v_W, ref.a_ff_W, yaw=target.theta, max_tilt=max_tilt,
                                 wind_W=wind_W)
        if level and self.cfg.level_flare_deg > 0.0 and self.cfg.level_tilt_deg == 0.0:
            f = math.radians(self.cfg.level_flare_deg)   # nose up along the heading, the vertical thrust kept
            cmd = dataclasses.replace(cmd, pitch=-f, thrust=min(cmd.thrust / math.cos(f), self._pc.cfg.thrust_max))
        return cmd, ref, ref.p_W - np.asarray(p_W, dtype=float)

    def level_loss(self, p_W, v_W, target: TargetState, R_WB=None, wind_W=None,
                   t: float | None = None) -> np.ndarray:
        """(2,) [m/s] the horizontal velocity (W) the level-off will lose against the deck. Once
        level, the thrust no longer holds the horizontal force the controller was applying
        against the drag: the drag model on the air speed ``v - wind`` plus the PID's
        integral and, with ``level_across``, the deck's centripetal acceleration ``v omega``
        across, ``a_d`` (2,) [m/s^2] (its forward acceleration, fed forward as well, is left
        out: led with it, stop-and-go's noisy estimate doubled its offsets, measured). The level-off lasts ``T``: ``level_lead_s`` plus the
        time the lowest foot takes to descend by what levelling lifts it (a vehicle leaning
        20 deg brings its front feet 3.6-4.3 cm lower than level: ~0.08 s more at 0.5 m/s,
        0.07 s at the speed preset's 0.6;
        the two contacts predicted by :meth:`contact_in`, at the time ``t`` [s]);
        with the attitude following the level command at ``attitude_tau_s`` (tau) the vehicle
        loses ``a_d (T - tau (1 - e^(-T/tau)))`` (:func:`_level_off_loss`; 0.58 m/s in 16 m/s of air at T 0.22 s, 0.68
        at T 0.245 s: a 23.5 deg lean's front feet 4.7 cm lower, at 0.5 m/s)."""
        return self._loss_held(p_W, v_W, target, R_WB, wind_W, t)[0]

    def _loss_held(self, p_W, v_W, target: TargetState, R_WB=None, wind_W=None,
                   t: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(:meth:`level_loss`, and the force held and air speed of :meth:`_held_now` it came from)."""
        cfg = self.cfg
        e = self._error("lead")
        T = cfg.level_lead_s + max(0.0, self.contact_in(p_W, v_W, target, None, t, e) -
                                   self.contact_in(p_W, v_W, target, R_WB, t, e))
        a_d, u = self._held_now(v_W, target, wind_W)
        lost = a_d + _flare_decel(cfg) * target.e_x[:2]   # the flare's deceleration lost with the drag's
        return lost * _level_off_loss(T, cfg.attitude_tau_s)[0], a_d, u

    def _held_now(self, v_W, target: TargetState, wind_W=None) -> tuple[np.ndarray, np.ndarray]:
        """((2,) [m/s^2], (2,) [m/s]) in W: the horizontal force the vehicle holds now (the drag
        model on its air speed, the PID's integral, with ``level_across`` the deck's
        centripetal acceleration) and that air speed (:meth:`level_loss`)."""
        u = np.asarray(v_W, dtype=float)[:2] - (0.0 if wind_W is None else np.asarray(wind_W, dtype=float)[:2])
        a_d = self._pc.cfg.drag_gain_xy(u[0], u[1]) * u + self._pc.integral_accel()[:2]
        if self.cfg.level_across:   # the deck turns away from a level vehicle: its centripetal acceleration
            a_d = a_d + float(target.v) * float(target.omega) * target.e_y[:2]
        return a_d, u

    def aim_across(self, t: float, target: TargetState, wind_W=None) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) (3,) each in the target's axes (forward, left, up): with
        ``level_across``, the reference moved across the path against what the level-off's
        lead will carry the vehicle across (:func:`level_carry_P` on :func:`held_force_P`: the
        drag across, the PID's integral and the deck's centripetal acceleration; on a 30 m
        circle at 10 m/s the lead carries it 26 cm inwards with the `speed` preset's end, 30
        cm with the default end, and the reference aims that far outside), so the contact is
        at the tag: the plan (x-z) has no lateral end to move. Blended in over
        ``level_ramp_s`` from this controller's first update by a smoothstep (continuous in
        position and velocity: a jump, or a linear blend's velocity steps, would kick the PID);
        followed from the estimate until the lead latches (:meth:`lead_P`), then held."""
        if self._aim is None:
            self._aim = (float(t), None)
        t0, c = self._aim
        if c is None:
            a = held_force_P(self.cfg, target, wind_W, self._pc.integral_accel())
            c = float(level_carry_P(self.cfg, a, self.feet_B, air_P(target, wind_W))[1])
            if self._lead is not None:
                self._aim = (t0, c)
        R = self.cfg.level_ramp_s
        u = min(1.0, max(0.0, float(t) - t0) / R)
        w, rate = u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) / R
        return np.array([0.0, -c * w, 0.0]), np.array([0.0, -c * rate, 0.0])

    def level_lead(self, t: float, p_W, v_W, target: TargetState, R_WB=None, wind_W=None,
                   contact_s: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration) (3,) each in W: :meth:`lead_P` turned into W by the
        target's axes (without the rotating frame's terms, which :func:`landing_reference`
        adds with ``level_across``)."""
        axes = np.column_stack([target.e_x, target.e_y, [0.0, 0.0, 1.0]])
        dp, dv, da = self.lead_P(t, p_W, v_W, target, R_WB, wind_W, contact_s)
        return axes @ dp, axes @ dv, axes @ da

    def lead_P(self, t: float, p_W, v_W, target: TargetState, R_WB=None, wind_W=None,
               contact_s: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration) (3,) each [m, m/s, m/s^2] in the target's axes
        (forward, left, up) that the reference leads by before the level-off, so that the
        vehicle meets it with the speed it will lose (:meth:`level_loss`) in hand and touches
        down at the deck's speed. Once the level-off is predicted within the ramp R
        (:func:`lead_ramp`: ``level_ramp_s``, longer where the tilt margin is short),
        the loss's component along the path (and, with ``level_across``, across it) ``dv`` is
        latched in the path's axes (it turns with the deck) and gained at a constant rate: ``s`` seconds
        after that the lead is ``dv s^2 / (2 R)``, ``dv s / R`` and ``dv / R``; then held
        (``dv (s - R/2)``, ``dv``, 0) while the level-off has not come, for at most another R,
        and given back over a third R if it still has not (the lead then stays at ``2 R dv``):
        position, velocity and acceleration consistent with each other so that the position
        PID does not fight them (a velocity lead alone, without its integral, was pulled
        back: measured), and bounded when the level-off comes late. The lead and the surplus
        carry the vehicle ahead, which the plan's end takes back (:func:`level_carry`). Across
        the path (a crosswind's drag: 0.1-0.15 m/s in 5 m/s of it) the loss is left to the
        PID unless ``level_across`` (then led across too, with the deck's centripetal
        acceleration, and aimed by :meth:`aim_across`): led without an aim there, the
        touchdowns moved 8 cm upwind (measured).
        ``contact_s``: :meth:`contact_in` at these arguments when the caller has it."""
        zero = np.zeros(3)
        if self._lead is None:
            if contact_s is None:
                contact_s = self.contact_in(p_W, v_W, target, R_WB, t, self._error("lead"))
            longest = (max(self.cfg.level_ramp_s, self.cfg.level_ramp_max_s) if self.cfg.level_cap
                       else self.cfg.level_ramp_s)
            if contact_s - self.cfg.level_lead_s > longest:
                return zero, zero, zero
            loss, a_d, u = self._loss_held(p_W, v_W, target, R_WB, wind_W, t)
            if not self.cfg.level_across:   # only the loss along is led (and capped): across, the PID
                loss = float(loss @ target.e_x[:2]) * target.e_x[:2]
            c, R = lead_cap_ramp(self.cfg, a_d, u, loss)
            if contact_s - self.cfg.level_lead_s > R:
                return zero, zero, zero
            loss = loss * c   # what the tilt allows
            across = float(loss @ target.e_y[:2]) if self.cfg.level_across else 0.0
            self._lead = (float(t), float(loss @ target.e_x[:2]), across, R)
        t0, along, across, R = self._lead
        dv = np.array([along, across, 0.0])   # latched in the path's axes: turns with the deck
        u = max(0.0, float(t) - t0) / R
        if u <= 1.0:     # gaining the speed
            return dv * (R * u * u / 2.0), dv * u, dv / R
        if u <= 2.0:     # holding it (the level-off predicted within R came late)
            return dv * (R * (u - 0.5)), dv, zero
        if u <= 3.0:     # still not level: give it back, so the lead stops at 2 R dv
            w = u - 2.0
            return dv * (R * (1.5 + w - w * w / 2.0)), dv * (1.0 - w), -dv / R
        return dv * (2.0 * R), zero, zero

    @staticmethod
    def _descent(v_W, target: TargetState) -> float:
        """[m/s] the descent speed relative to the deck, at least 0.1 m/s (:meth:`levelling`)."""
        return max(0.1, float(target.v_W[2]) - float(v_W[2]))

    def levelling(self, p_W, v_W, target: TargetState, R_WB=None, t: float | None = None,
                  contact_s: float | None = None) -> bool:
        """Whether contact is predicted within ``level_lead_s`` (:meth:`contact_in`, at the time
        ``t`` [s]; without it from the descent speed): of the lowest foot (own estimate minus
        the target's height; the feet turned by the attitude ``R_WB`` (3, 3) when given: a
        vehicle leaning 20 deg forward brings its front feet 4.3 cm lower than level; the
        descent speed at least 0.1 m/s, so a hover just above the deck levels too).
        ``contact_s``: :meth:`contact_in` at these arguments when the caller has it."""
        lead = self.cfg.level_lead_s
        if contact_s is None:
            contact_s = self.contact_in(p_W, v_W, target, R_WB, t, self._error("level"))
        return lead > 0.0 and contact_s <= lead

    def _error(self, use: str) -> str:
        """The vertical error model ("hold" or "pid") of ``contact_error`` for ``use``: "level"
        (the level-off's start) or "lead" (the lead's latch and the loss's length)."""
        e = self.cfg.contact_error
        return e if e != "split" else ("hold" if use == "level" else "pid")

    def contact_in(self, p_W, v_W, target: TargetState, R_WB=None, t: float | None = None,
                   error: str | None = None) -> float:
        """[s] predicted time to contact of the lowest foot (the feet turned by ``R_WB``), by
        ``contact_prediction``: "descent", its height above the deck over the descent speed
        relative to it (at least 0.1 m/s); "plan" (with the time ``t`` [s]), when it
        reaches the deck descending as the plan's reference does from now on (its node
        heights, then ``final_descent_speed``) plus the vehicle's vertical error from the
        reference, by ``error`` (default: ``contact_error``'s for the level-off's start):
        "hold", the speed error held (a vehicle descending faster than its plan must not level
        late), or "pid", the error decaying as the PID's closed loop takes it out
        (:func:`_pd_error`; 80 % of the held one 0.15 s out, 39 % 0.6 s out). A plan ending at rest
        (``end_descending`` off) flares the descent, so its last 0.4 m took twice as long as
        the descent speed says (traced in a headwind: levelled at a predicted 0.15 s, the
        contact came 0.41 s later); one ending descending does not. Without ``t``, or with no
        contact along the plan within 3 s (a climb), the descent-speed rule."""
        up = None if R_WB is None else np.asarray(R_WB, dtype=float)[2]
        h = float(p_W[2]) - float(target.p_W[2]) + _lowest_foot_z(self.feet_B, up)
        if self.cfg.contact_prediction == "plan" and t is not None:
            tc = self._plan_contact_in(float(t), h, float(v_W[2]) - float(target.v_W[2]),
                                       float(p_W[2]) - float(target.p_W[2]), error or self._error("level"))
            if tc is not None:
                return tc
        return h / self._descent(v_W, target)

    def _plan_contact_in(self, t: float, h: float, vz: float, z_now: float | None = None,
                         error: str = "hold") -> float | None:
        """[s] when a foot ``h`` [m] above the deck now, descending at ``vz`` [m/s] (up
        positive, relative to the deck), reaches it along the plan's reference from ``t`` on
        with the speed error held (``error`` "hold"), or ("pid", with the body's height above
        the tag ``z_now`` [m]) with the error from the reference decaying as the position
        PID's closed loop does (:func:`_pd_error`) (None: not within 3 s)."""
        plan, step = self.plan, 0.01
        ts = t + np.arange(0.0, 3.0, step)
        after = ts >= plan.t_end
        z = np.where(after, float(plan.z[-1]) - self.cfg.final_descent_speed * (ts - plan.t_end),
                     np.interp(ts, plan.t, plan.z))
        zdot_ref = -self.cfg.final_descent_speed if after[0] else float(np.interp(t, plan.t, plan.zdot))
        if error == "pid" and z_now is not None:   # the error from the reference the PID follows
            if not after[0]:
                now = plan_sample(plan, t)
                z0, zdot_ref = float(now.z), float(now.zdot)
            else:
                z0 = float(z[0])
            e0 = float(z_now) - z0
            gains = self._pc.cfg.z
            foot = h - e0 + (z - z[0]) + _pd_error(e0, vz - zdot_ref, ts - t, gains.kp, gains.kd)
        else:
            foot = h + (z - z[0]) + (vz - zdot_ref) * (ts - t)
        below = np.flatnonzero(foot <= 0.0)
        if below.size == 0:
            return None
        k = int(below[0])
        if k == 0:
            return 0.0
        return step * (k - 1 + foot[k - 1] / (foot[k - 1] - foot[k]))
