"""The closed loop as small steps: sense -> detect -> estimate -> decide -> act -> plant -> log.

:class:`ClosedLoop` owns the simulated world (the quadrotor plant, the platform, the
wind: TRUTH), the camera (:mod:`alight.eval.cameras`: rendered or geometric) with its
latency queue, the flight software's own-pose stream (a
:class:`~alight.estimation.history.PoseHistory`), the target estimator (the EKF, or
the true platform state for controller studies, labelled so), the mission state
machine, the planner and the tracking/landing controllers. :meth:`ClosedLoop.tick`
advances one physics step through named steps, each a short method with typed inputs
and outputs (frozen dataclasses)::

    every camera tick   sense(t)      world at t -> camera.capture -> CameraFrame
                        detect        the frame's chosen tag, through the measurement
                                      chain at the capture time's pose
                                      -> Measurement (arrives latency_s later)
    every physics tick  estimate(t)   arrived Measurements -> EKF (at their capture
                                      time), predicted at ekf_hz
                        touchdown     gear vs the TRUE deck; at first contact the
                                      contact physics settles it (scenes.contact)
    every control tick  decide(t)     estimate -> mission mode (+ plan / re-plan) -> Decision
                        act(decision) landing or tracking controller -> AttitudeCommand
                        log           -> LogRow
    every physics tick  step plant    RK4 plant, platform, wind (truth)

Truth is for the plant, the renderer and the scoring only: the camera sees the true
world; what reaches the estimator and the controllers is the camera's detections and the
navigation's own-state estimate (:mod:`alight.scenes.navigation`).

Faults (``[faults]``, :mod:`alight.scenes.faults`, all off by default): the camera's
frames pass through :class:`~alight.eval.faults.FaultInjector` (lost, frozen, false
detections, latency with jitter and spikes) on their way to the flight software; GNSS
outages act inside the navigation sensor; discrete gusts are added to the plant's wind.
Each fault draws from its own child of the run seed (``SeedSequence(seed).spawn(10)``:
children 0-2 are the camera, wind and navigation streams, as without faults), and with
every fault off none of this code runs: the flight is bit for bit the one without it.
Measurements arrive out of capture order under jitter and spikes (unless
``faults.latency.fifo``); the EKF applies each at its capture time by replaying its
buffered steps (``ekf.delay_buffer_s``; older ones are counted as ``too_old``).

Rates (config ``rates``): physics 200 Hz (the plant sub-steps with RK4 at
``plant.rate_hz``), EKF predicted at 200 Hz, control 50 Hz, camera 20 Hz.

Determinism: with the geometric camera or one render thread (``render_threads = 1``)
a run is bit-reproducible from its seed; with more threads Mitsuba's parallel
accumulation changes pixels by ~1e-7, which can very rarely change a detection.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import frames
from ..config import ConfigError, configclass, param
from ..control import (AttitudeCommand, LandingConfig, LandingController, Mission, MissionConfig, MissionInput,
                       Planner, PlannerConfig, PositionController, PositionControllerConfig, TargetState,
                       landing_request)
from ..control.gimbal import look_command
from ..control.mission import Transition
from ..control.pid import STOPPED_MPS
from ..control.planner import Plan
from ..control.wind import WindEstimateConfig, WindEstimator
from ..detector.pipeline import DetectorConfig, parse_variant
from ..estimation.acceleration import AccelerationConfig, AlongTrackAcceleration, KinematicAcceleration
from ..estimation.chain import GimbalAngles, GimbalMount, tag_position_W
from ..estimation.consistency import normalised_squared
from ..estimation.ekf import EKFConfig, TargetEKF
from ..estimation.history import PoseHistory
from ..estimation.measurement import (MeasurementNoiseConfig, OwnStateNoise, consider_covariance,
                                      detector_bias_covariance, measurement_R)
from ..render.camera import CameraConfig, intrinsics
from ..render.scene import RenderConfig, check_sun_for_camera
from ..runtime import is_interrupt
from ..scenes import contact as _contact
from ..scenes import motion as _motion
from ..scenes import plant as _plant
from ..scenes.faults import FAULT_NAMES, DiscreteGusts, FaultConfig, OutageDrift
from ..scenes.navigation import NavigationConfig, NavigationSensor, NavState
from ..scenes.platform_link import PlatformLink, PlatformLinkConfig
from ..scenes.quadrotor import R_GC
from ..scenes.scenario import R_PF, TAG_LIFT, ScenarioConfig, WorldState, pad_design
from ..scenes.sun import direction_to_sun_W, sun_angles_deg
from .cameras import CameraFrame, GeometricCamera, GeometricCameraConfig, LoopCamera, RenderedCamera
from .faults import FaultInjector, FaultTag

#: [m/s^2] the deceleration the search's geofence margin assumes (chosen: well below the
#: ~7 m/s^2 a 35 deg tilt gives, so the PID's braking from a stopped reference fits)
_SEARCH_BRAKE_MPS2 = 3.0


def _search_progress(v: float, t: float, fence: float, horizon: float = math.inf) -> tuple[float, float, float]:
    """Path length [m], speed [m/s] and deceleration [m/s^2] at ``t`` [s] of a search
    reference that moves along the target's predicted path at its speed ``v`` [m/s] and
    brakes at ``_SEARCH_BRAKE_MPS2`` to stop at path length ``fence`` [m] (the distance
    from the start is at most the path length: the geofence holds), or earlier, so that it
    has stopped by ``horizon`` [s] (the search's end: no jump from full speed to a hold)."""
    a = _SEARCH_BRAKE_MPS2
    if v <= 1e-6:
        return 0.0, 0.0, 0.0
    v0 = min(v, math.sqrt(2.0 * a * fence), a * horizon)   # too fast to stop in time: start slower
    stop = min(fence, v0 * horizon - v0 * v0 / (2.0 * a))  # path length where it comes to rest
    t_b = max(0.0, (stop - v0 * v0 / (2.0 * a)) / v0)
    if t <= t_b:
        return v0 * t, v0, 0.0
    tau = t - t_b
    if tau >= v0 / a:
        return v0 * t_b + v0 * v0 / (2.0 * a), 0.0, 0.0
    return v0 * t_b + v0 * tau - 0.5 * a * tau * tau, v0 - a * tau, a


def _search_path(u: float, b: float, hold: float, t: float, fence: float,
                 horizon: float = math.inf) -> tuple[float, float, float]:
    """Path length [m], speed [m/s] and acceleration [m/s^2] (signed) at ``t`` [s] of a
    search reference for a platform last seen at speed ``u`` >= 0 [m/s] with the forward
    acceleration ``b`` [m/s^2] along it: the acceleration held for ``hold`` [s] (a braking
    platform stops and stays: none reverses), then the speed reached, as the blind descent's
    :meth:`TargetState.accelerated` predicts; within the geofence and the horizon as
    :func:`_search_progress` (its cruise at the speed reached, less the distance the
    held acceleration has not yet made up). ``b = 0``: :func:`_search_progress`."""
    h = min(max(hold, 0.0), -u / b if b < 0.0 else math.inf)   # how long the acceleration acts
    u_end = u + b * h
    s_cv, speed, decel = _search_progress(u_end, t, fence, horizon)
    m = min(t, h)
    s = s_cv + (u * m + 0.5 * b * m * m - u_end * m)
    if t < h:
        speed += (u + b * t) - u_end
    accel = (b if t < h else 0.0) - decel
    if s >= fence:   # the held braking's head start reached the fence: hold there
        return fence, 0.0, 0.0
    return max(s, 0.0), max(speed, 0.0), accel


__all__ = ["RatesConfig", "LandConfig", "Measurement", "FrameLog", "LogRow", "Decision", "LoopEvent",
           "LoopResult", "ClosedLoop", "make_camera", "world_state"]


@configclass
class RatesConfig:
    physics_hz: float = param(200.0, ge=200.0, le=10000.0, doc="physics step rate [Hz] (the plant sub-steps inside)")
    control_hz: float = param(50.0, gt=0.0, le=1000.0, doc="controller rate [Hz]")
    camera_hz: float = param(20.0, gt=0.0, le=200.0, doc="camera frame rate [Hz]")
    ekf_hz: float = param(200.0, gt=0.0, le=2000.0, doc="EKF prediction rate [Hz] (the paper: 200 Hz)")

    def __post_init__(self):
        for name in ("control_hz", "camera_hz", "ekf_hz"):
            ratio = self.physics_hz / getattr(self, name)
            if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                raise ValueError(f"{name} = {getattr(self, name)} must divide physics_hz = {self.physics_hz} "
                                 f"(every tick falls on a physics step)")

    def ticks(self, rate_hz: float) -> int:
        """Physics steps per tick of a ``rate_hz`` loop."""
        return max(1, int(round(self.physics_hz / rate_hz)))


@configclass
class LandConfig:
    name: str = param("default", doc="scenario name")
    seed: int = param(0, ge=0, lt=2**63, doc="run seed (noise, wind, Mitsuba seeds)")
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(width_px=320, height_px=240, fov_deg=70.0))
    render: RenderConfig = field(default_factory=lambda: RenderConfig(spp=2, max_depth=3))
    camera_mode: str = param("rendered", choices=("rendered", "geometric"), doc="'rendered' (Mitsuba) or 'geometric'")
    geometric: GeometricCameraConfig = field(default_factory=GeometricCameraConfig)
    render_threads: int = param(0, ge=0, le=256, doc="Dr.Jit threads for in-loop renders (0: all cores)")
    variant: str = param("invariant+window", doc="detector variant (see `alight score`)")
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    target_estimate: str = param("ekf", choices=("ekf", "truth"),
                                 doc="'ekf': the flight software's target EKF fed by the camera; 'truth': perfect "
                                     "perception and estimation, the controllers get the TRUE platform state (with "
                                     "its acceleration; in the navigation's frame: moved by the own-position error, "
                                     "so the relative geometry is true, and logged so) and "
                                     "the mission always sees the target (an idealisation for controller studies, "
                                     "labelled in every output; the camera still runs and is logged)")
    latency_s: float = param(0.03, ge=0.0, le=1.0, doc="modelled time from capture to the detection's arrival [s] "
                                                       "(fixed, so runs are reproducible; the measured detector "
                                                       "time is reported beside it; faults.latency, when "
                                                       "enabled, draws each frame's latency instead)")
    ekf: EKFConfig = field(default_factory=EKFConfig)
    measurement_noise: MeasurementNoiseConfig = field(default_factory=MeasurementNoiseConfig)
    acceleration: AccelerationConfig = field(default_factory=AccelerationConfig)
    platform_link: PlatformLinkConfig = field(default_factory=PlatformLinkConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    rates: RatesConfig = field(default_factory=RatesConfig)
    plant: _plant.PlantConfig = field(default_factory=_plant.PlantConfig)
    wind: _plant.WindConfig = field(default_factory=_plant.WindConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    gimbal: _plant.GimbalConfig = field(default_factory=_plant.GimbalConfig)
    touchdown: _contact.TouchdownConfig = field(default_factory=_contact.TouchdownConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    tracking: PositionControllerConfig = field(default_factory=PositionControllerConfig)
    landing: LandingConfig = field(default_factory=LandingConfig)
    wind_estimate: WindEstimateConfig = field(default_factory=WindEstimateConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    start_offset: tuple[float, float, float] = param((-2.0, 0.0, 5.0), doc="quadrotor start relative to the tag in P [m] (behind, left, above); "
                                                     "the down-looking camera must see the tag from here")
    track_offset: tuple[float, float, float] = param((-0.5, 0.0, 3.0), doc="tracking set-point relative to the tag in P [m]")
    search_accelerates: bool = param(False, doc="a search (and a go-around without an estimate) follows the last "
                                                 "estimate's forward acceleration held for acceleration.hold_max_s, "
                                                 "as the blind descent does, then the speed reached (False: at the "
                                                 "last speed): a platform lost while pulling away is searched for "
                                                 "where it went. Off by default: neutral on the stop-and-go cell "
                                                 "(43 -> 42 of 50, geometric), and a glimpse's noisy acceleration "
                                                 "moved the fast scenario's discovery (0.116 -> 0.154 m at "
                                                 "touchdown; bench/RESULTS.md 2026-12-22)")
    discover_holds_height: bool = param(False, doc="while discovering, follow the target estimate at no lower "
                                                    "than the height the quadrotor had at its first estimate (at "
                                                    "most the recovery altitude; descend to the tracking height "
                                                    "once tracking): a platform that pulls away at the hand-over "
                                                    "stays in the shrinking footprint. Off by default: stop-and-go at "
                                                    "10 m/s (with the landing's kp 6) landed 44 of 50 with it, 42 "
                                                    "without (geometric), 38 and 36 (rendered), but the higher "
                                                    "discovery's noisier yaw rate lost 2 of 12 circle "
                                                    "re-acquisitions after a 4 s gap that the default makes "
                                                    "(bench/RESULTS.md 2026-12-22)")
    replan_every_s: float = param(0.5, gt=0.0, doc="re-plan period while landing [s] (warm-started SQP)")
    plan_retry_s: float = param(0.25, ge=0.0, le=30.0,
                                doc="[s] after a failed landing plan (the tracker keeps flying), try the next one "
                                    "this much later, not at the next control tick: where no plan is feasible "
                                    "(a platform faster than the airframe can land on) a cold solve every tick "
                                    "cost seconds of wall time a second of flight (chosen; 0: every tick)")
    replan_stop_s: float = param(0.5, ge=0.0, le=30.0,
                                 doc="[s] no re-plan within this long of the plan's end: a re-plan over the last "
                                     "fraction of a second must meet the fixed end state in that time, and its "
                                     "corrections swing the attitude (the PID on the target-relative plan "
                                     "holds the rest)")
    search_horizon_s: float = param(10.0, ge=0.0, doc="when the target is lost, search over where the two-wheel model "
                                                      "puts its last estimate for this long [s] (chosen; the paper "
                                                      "only climbs)")
    search_widen_mps: float = param(0.3, ge=0.0, le=10.0,
                                    doc="[m/s] while searching, climb on at this rate above the recovery altitude, so "
                                        "the camera's footprint widens as the prediction's uncertainty grows (chosen)")
    search_omega_significance: float = param(2.0, ge=0.0, le=100.0,
                                             doc="the search (and a blind final descent) follows the last "
                                                 "estimate's yaw rate only if it is this many standard deviations "
                                                 "clear of 0, else a straight path: a few early measurements give "
                                                 "the filter a turn rate that is noise, and over a 10 s search it "
                                                 "swings the path tens of metres off a straight road (chosen, as "
                                                 "the acceleration's significance)")
    search_max_altitude_m: float = param(9.0, gt=0.0, le=200.0,
                                         doc="[m] highest search altitude above the deck (chosen: the default 0.5 m "
                                             "tag still spans ~13 px at 320 px and 70 deg)")
    geofence_radius_m: float = param(200.0, gt=0.0, le=100_000.0,
                                     doc="[m] geofence around where the target was last known: the search's "
                                         "reference runs along the predicted path and brakes (3 m/s^2) to stop "
                                         "within 90% of this path length and by search_horizon_s (chosen: a 10 s "
                                         "search at 14 m/s fits); then the quadrotor holds there")
    max_time_s: float = param(40.0, gt=0.0, le=3600.0, doc="give up after this much simulated time [s]")

    def __post_init__(self):
        parse_variant(self.variant)
        if self.camera_mode == "rendered":
            check_sun_for_camera(self.scenario.sun.model, self.camera.model)
        if self.scenario.camera_mount.mount != "gimbal":
            raise ConfigError("scenario.camera_mount.mount",
                              f"{self.scenario.camera_mount.mount!r}: the closed loop flies a stabilised gimbal only "
                              "(its measurement chain reads the gimbal's angles); a body-fixed camera is supported "
                              "in datasets and `alight estimate`")


# ------------------------------------------------------------------ typed hand-overs


@dataclass(frozen=True, eq=False)
class Measurement:
    """A tag position ``z_W`` (3,) [m] in W with its covariance ``R_W`` (3, 3) [m^2], from
    the frame time-stamped ``t_capture`` [s] (the flight software's stamp: the true capture
    time plus the navigation's ``camera_time_offset_s``), delivered at ``t_arrival`` [s]."""

    t_capture: float
    t_arrival: float
    z_W: np.ndarray
    R_W: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class InFlight:
    """A captured frame on its way to the flight software: it arrives at ``t_arrival`` [s];
    ``true_W`` (3,) [m] is the tag's true position at capture (for the logs only)."""

    t_arrival: float
    frame: CameraFrame
    true_W: tuple[float, float, float]
    fault: FaultTag | None = None


@dataclass(frozen=True)
class FrameLog:
    """One line of ``detections.jsonl``: capture time [s], whether the target tag was
    measured, its measured and true positions in W [m], the detector's wall time [ms];
    whether it reached the flight software, the update's NIS and EKF status; and the
    faults (``[faults]``): lost (``dropped``), delivered stale (``frozen``), the kind of
    false detection in it, its capture-to-arrival latency [s] and whether a spike is in it."""

    t: float
    detected: bool
    z_W: tuple[float, float, float] | None
    true_W: tuple[float, float, float]
    detect_ms: float
    arrived: bool = True
    nis: float | None = None
    dropped: bool = False
    frozen: bool = False
    false_detection: str | None = None
    latency_s: float | None = None
    latency_spike: bool = False
    ekf_status: str | None = None

    def to_json(self) -> dict:
        return {"t": self.t, "detected": self.detected, "z_W": None if self.z_W is None else list(self.z_W),
                "true_W": list(self.true_W), "detect_ms": self.detect_ms, "arrived": self.arrived, "nis": self.nis,
                "dropped": self.dropped, "frozen": self.frozen, "false_detection": self.false_detection,
                "latency_s": self.latency_s, "latency_spike": self.latency_spike, "ekf_status": self.ekf_status}


@dataclass(frozen=True)
class LogRow:
    """One row of ``trajectory.csv`` (control rate): body state (truth), platform (truth),
    the flight software's target estimate (NaN before there is one) and its error [m], its
    own-state (navigation) estimate ``nav_*``, the target estimate's NEES (7-state and
    3-D position, in the navigation frame; NaN without an EKF estimate), the navigation's
    reported position std ``nav_sigma_*`` [m], ``gnss_ok`` (0 during a GNSS outage) and the
    gimbal's true look angle ``gimbal_look_deg`` [deg] (positive forward; 0 for a nadir gimbal),
    the true horizontal wind at the vehicle ``wind_x, wind_y`` [m/s] and the autopilot's
    estimate of it ``wind_est_x, wind_est_y`` (NaN without the estimate, ``[wind_estimate]``),
    the platform's true forward acceleration ``target_a`` [m/s^2], the flight software's
    ``est_a`` (what the controllers feed forward: the estimate at the last accepted
    measurement, or the link's report) and the kinematic filter's probability that the
    platform accelerates ``accel_p`` (1 unweighted; NaN for the window method or with no
    acceleration estimate)."""

    t: float
    mode: str
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    roll: float
    pitch: float
    yaw: float
    target_x: float
    target_y: float
    target_z: float
    target_theta: float
    target_v: float
    rel_distance: float
    error: float
    est_x: float
    est_y: float
    est_z: float
    est_theta: float
    est_v: float
    nav_x: float
    nav_y: float
    nav_z: float
    nav_vx: float
    nav_vy: float
    nav_vz: float
    nav_roll: float
    nav_pitch: float
    nav_yaw: float
    nees: float
    nees_pos: float
    nav_sigma_x: float = math.nan
    nav_sigma_y: float = math.nan
    nav_sigma_z: float = math.nan
    gnss_ok: int = 1
    gimbal_look_deg: float = 0.0
    wind_x: float = 0.0
    wind_y: float = 0.0
    wind_est_x: float = math.nan
    wind_est_y: float = math.nan
    target_a: float = 0.0
    est_a: float = 0.0
    accel_p: float = math.nan

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class Decision:
    """What :meth:`ClosedLoop.decide` chose at ``t`` [s]: the mission ``mode``, the
    target the controllers use (None: unknown) and the estimate that is logged."""

    t: float
    mode: str
    target: TargetState | None
    logged: object | None


@dataclass(frozen=True)
class LoopEvent:
    """A logged planner event (a failed plan or re-plan) with its reason."""

    t: float
    event: str
    reason: str

    def to_json(self) -> dict:
        return {"t": self.t, "event": self.event, "reason": self.reason}


@dataclass(frozen=True, eq=False)
class LoopResult:
    """Everything a run produced (what :func:`alight.eval.land.run_landing` writes).

    status: "touchdown", "timeout" or "interrupted"; touchdown: the contact (plant's
    classification) or None; t_end [s] simulated; wall_s [s]; steady_rtf: real-time
    factor from the end of the first frame (JIT compile) on, None if too short."""

    status: str
    touchdown: _contact.Touchdown | None
    t_end: float
    wall_s: float
    steady_rtf: float | None
    rows: tuple[LogRow, ...]
    frames: tuple[FrameLog, ...]
    plans: tuple[Plan, ...]
    events: tuple[LoopEvent, ...]
    transitions: tuple[Transition, ...]
    n_frames: int
    n_detections: int
    n_gated: int
    detect_s: tuple[float, ...]
    render_s: tuple[float, ...]
    ekf_resets: int
    video: tuple[tuple[np.ndarray, object], ...]
    faults: dict = field(default_factory=dict)
    platform_link: dict = field(default_factory=dict)


def world_state(cfg: LandConfig, t: float, ps: _motion.PlatformState, q: _plant.QuadState,
                T_WC: np.ndarray | None = None, gimbal: _plant.GimbalState | None = None) -> WorldState:
    """The renderer's WorldState at loop time ``t`` [s] from the simulated platform and quadrotor
    (``t`` is the loop's clock, which the platform's accumulated ``ps.t`` matches to rounding).
    ``T_WC``: the camera pose; None: the camera on the true gimbal of ``q`` (``gimbal``, the
    joints' true state, computed from the plant when not given)."""
    if T_WC is None:
        if gimbal is None:
            gimbal = _plant.gimbal_state(q.R_WB, cfg.gimbal)
        T_WC = _plant.camera_pose(q.T_WB, gimbal, cfg.scenario.camera_mount)
    T_WP = frames.make_T(frames.rot_z(ps.theta), [ps.x, ps.y, 0.0])
    deck = cfg.scenario.platform.deck_height
    T_WF = T_WP @ frames.make_T(R_PF, [0.0, 0.0, deck + TAG_LIFT])
    el, az = sun_angles_deg(cfg.scenario.sun)
    return WorldState(t, T_WP, q.T_WB, T_WC, T_WF, ps, direction_to_sun_W(el, az), el, az)


class RecentTruth:
    """The true platform and quadrotor of the last ``horizon_s`` [s] of physics steps, for
    a rendered camera's motion blur and rolling shutter: :meth:`states_at` gives the renderer's WorldStates at
    past times inside the exposure (the platform advanced exactly from the step before,
    the quadrotor's position moved on at that step's velocity, its attitude held: within
    one physics step). Times before the first step are clamped to it."""

    def __init__(self, cfg: LandConfig, horizon_s: float):
        import collections

        self.cfg = cfg
        self._steps = collections.deque(maxlen=int(math.ceil(horizon_s * cfg.rates.physics_hz)) + 2)

    def push(self, t: float, ps: _motion.PlatformState, q: _plant.QuadState, look: float = 0.0) -> None:
        """One physics step's truth (``look``: the gimbal's look angle [rad], held over the step)."""
        self._steps.append((t, ps, q, look))

    def states_at(self, times) -> list[WorldState]:
        cfg, steps = self.cfg, self._steps
        out = []
        for tau in np.asarray(times, dtype=float):
            t_k, ps, q, look = next((s for s in reversed(steps) if s[0] <= tau + 1e-12), steps[0])
            dt = max(float(tau) - t_k, 0.0)
            if dt > 0.0:
                ps = _motion.advance(cfg.scenario.platform.motion, ps, dt, substep=dt)
                q = dataclasses.replace(q, t=t_k + dt, p_W=q.p_W + q.v_W * dt)
            out.append(world_state(cfg, t_k + dt, ps, q, gimbal=_plant.gimbal_state(q.R_WB, cfg.gimbal, look)))
        return out


def make_camera(cfg: LandConfig, rng: np.random.Generator, renderer=None) -> LoopCamera:
    """The loop camera ``cfg.camera_mode`` names, its noise drawn from ``rng``; a rendered
    camera reuses ``renderer`` when given (see :class:`~alight.eval.cameras.RenderedCamera`)."""
    design = pad_design(cfg.scenario.tag)
    if cfg.camera_mode == "geometric":
        return GeometricCamera(cfg.geometric, cfg.camera, design, rng,
                               (cfg.detector.edge_clearance_cells, cfg.detector.edge_min_cell_px))
    threads = None if cfg.render_threads == 0 else cfg.render_threads
    return RenderedCamera(cfg.scenario, cfg.camera, cfg.render, cfg.rates.camera_hz, cfg.variant, cfg.detector,
                          design, rng, threads=threads, renderer=renderer)


# ------------------------------------------------------------------ the loop


class ClosedLoop:
    """The closed loop of one flight (module doc). Build it from a :class:`LandConfig`,
    then :meth:`run` it (or :meth:`tick` it step by step); ``camera`` replaces the one
    the config names (tests, benchmarks). ``renderer`` (a SceneRenderer of this scene
    layout) and ``planner`` (a :class:`~alight.control.Planner` of ``cfg.planner``) are
    reused instead of built when given (campaign workers keep them between flights); the
    flight is the same as with fresh ones."""

    def __init__(self, cfg: LandConfig, camera: LoopCamera | None = None, keep_video: bool = False,
                 renderer=None, planner: Planner | None = None):
        self.cfg = cfg
        # One stream per consumer; spawn(n)'s first children are spawn(3)'s, so the camera,
        # wind and navigation streams are those of a loop without faults.
        rng_cam, rng_wind, rng_nav, *rng_faults = (np.random.default_rng(s) for s in
                                                   np.random.SeedSequence(cfg.seed).spawn(3 + len(FAULT_NAMES)))
        rng_fault = dict(zip(FAULT_NAMES, rng_faults))
        if camera is None:   # (make_camera is called as before when there is no renderer to reuse)
            camera = make_camera(cfg, rng_cam) if renderer is None else make_camera(cfg, rng_cam, renderer=renderer)
        self.camera = camera
        fc = cfg.faults
        outage = OutageDrift(fc.gnss_outage, rng_fault["gnss_outage"]) if fc.gnss_outage.enabled else None
        self.nav = NavigationSensor(cfg.navigation, rng_nav, outage=outage)
        self.gusts = DiscreteGusts(fc.gust, rng_fault["gust"]) if fc.gust.enabled else None
        self.own_noise = OwnStateNoise.from_nav(self.nav.p)
        # The geometric camera's corner noise is known exactly (independent per corner): the
        # flight software's measurement model uses it (a rendered camera's is calibrated,
        # measurement_noise.sigma_px / sigma_side_px).
        sg = max(cfg.geometric.pixel_sigma, 1e-3)
        self.noise = (dataclasses.replace(cfg.measurement_noise, sigma_px=sg, sigma_side_px=sg, sigma_common_px=0.0,
                                          bias_range_frac=0.0, bias_lateral_px=0.0)
                      if cfg.camera_mode == "geometric" else cfg.measurement_noise)
        design = pad_design(cfg.scenario.tag)
        self.faults = (FaultInjector(fc, cfg.latency_s, design, cfg.camera, rng_fault) if fc.camera_faults
                       else None)
        self.tag_sizes = {(t.family, t.tag_id): t.size for t in design.tags}
        self.f_px = float(intrinsics(cfg.camera)[0, 0])
        self.keep_video = keep_video and self.camera.rendered
        sc = cfg.scenario
        self.tag_z = sc.platform.deck_height + TAG_LIFT
        self.mount = GimbalMount(R_GC=R_GC(sc.camera_mount), p_GC=np.zeros(3), p_BPG=np.asarray(sc.camera_mount.p_BG))
        # The navigation position jitter moves the frame the target is measured in: the
        # filter carries it as frame motion (estimation.measurement module doc).
        qh, qz = self.own_noise.frame_q()
        self.ekf = TargetEKF(dataclasses.replace(cfg.ekf, q_frame=(cfg.ekf.q_frame[0] + qh, cfg.ekf.q_frame[1] + qz)))
        # The platform's acceleration: from the accepted tag positions (fed in estimate) or
        # from the EKF's speed (fed in _target_from), as acceleration.method says
        self.kinematic = cfg.acceleration.method == "kinematic"
        self.accel = (KinematicAcceleration(cfg.acceleration) if self.kinematic
                      else AlongTrackAcceleration(cfg.acceleration))
        # A cooperative platform's acceleration reports (off by default), on a generator of
        # their own after every other one (spawned children keep their order, so enabling the
        # link leaves every other draw as it was)
        rng_link = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(4 + len(FAULT_NAMES))[-1])
        self.link = PlatformLink(cfg.platform_link, rng_link) if cfg.platform_link.enabled else None
        self.t_last_update: float | None = None   # capture time of the last measurement the EKF accepted
        self.t_accel_fed: float | None = None     # the last of those the acceleration estimate was fed
        self.poses = PoseHistory()
        self.recent = None   # the true world's last steps, for a rendered camera's blur and rolling shutter
        cam = cfg.camera
        if getattr(self.camera, "rendered", False) and (cam.motion_blur_subframes > 0 or cam.row_readout_s > 0):
            sens = cam.sensor
            exposure = max(sens.exposure_max_s, sens.exposure_time_s) if cam.motion_blur_subframes > 0 else 0.0
            self.recent = RecentTruth(cfg, exposure + cam.row_readout_s * cam.height_px + 2.0 / cfg.rates.physics_hz)
        if planner is not None and planner.cfg != cfg.planner:
            raise ValueError("ClosedLoop: the given planner was built for another PlannerConfig")
        self.planner = planner if planner is not None else Planner(cfg.planner)
        self.mission = Mission(cfg.mission)
        self.tracker = PositionController(cfg.tracking)
        # the autopilot's wind estimate (flight software: the navigation and its own commands)
        self.wind_est = (WindEstimator(cfg.wind_estimate, cfg.tracking.drag_xy, cfg.tracking.drag_quad_xy)
                         if cfg.wind_estimate.enabled else None)
        self.wind_W: np.ndarray | None = None
        self.wind = _plant.Wind(cfg.wind, rng_wind)
        self.dt = 1.0 / cfg.rates.physics_hz
        self.n_ctrl, self.n_cam, self.n_ekf = (cfg.rates.ticks(r) for r in
                                               (cfg.rates.control_hz, cfg.rates.camera_hz, cfg.rates.ekf_hz))
        self._start_state()

    def _start_state(self) -> None:
        cfg = self.cfg
        ps = _motion.trajectory(cfg.scenario.platform.motion, np.array([0.0]))[0]
        T_WP0 = frames.make_T(frames.rot_z(ps.theta), [ps.x, ps.y, 0.0])
        p0 = frames.transform_points(T_WP0, np.asarray(cfg.start_offset) + [0.0, 0.0, self.tag_z])
        self.ps = ps
        v0 = [ps.v * math.cos(ps.theta), ps.v * math.sin(ps.theta), 0.0]
        try:   # in steady flight at the platform's speed (speed matched: an approach from behind)
            self.q = _plant.trim(p0, v0, ps.theta, cfg.plant, cfg.wind.mean_W)
        except ValueError:   # faster than the airframe can hold: level, and it falls behind
            self.q = _plant.QuadState.hover(p0, yaw=ps.theta, v_W=v0, g=cfg.plant.g)
        self.cmd = AttitudeCommand(float(self.q.rpy[0]), float(self.q.rpy[1]), self.q.thrust, yaw=ps.theta)
        self.step_index = 0
        self.own: NavState | None = None   # the flight software's own-state estimate (navigation)
        self.in_flight: list[InFlight] = []
        self.land: LandingController | None = None
        self.feet_B = _contact.feet_B(cfg.touchdown)   # its own gear's geometry (the level-off's lowest foot)
        self.plan: Plan | None = None
        self.last_plan_t = -1e9
        self.plan_failed_t = -1e9   # the last failed first plan (plan_retry_s)
        self.err = math.nan
        self.det_since_ctrl = False     # a measurement arrived since the last control tick
        self.last_target: tuple[float, TargetState] | None = None   # for the search when lost
        self.discover_height: float | None = None   # the height a discovery holds (discover_holds_height)
        self.look = 0.0        # the gimbal's look angle [rad] (truth: the plant's; gimbal.pointing)
        self.look_cmd = 0.0    # the flight software's look command [rad]
        self._seed: tuple[float, TargetState] | None = None          # its cache (_search_seed)
        self.touchdown: _contact.Touchdown | None = None
        self.status = "timeout"
        self.rows: list[LogRow] = []
        self.frames: list[FrameLog] = []
        self.plans: list[Plan] = []
        self.events: list[LoopEvent] = []
        self.video: list[tuple[np.ndarray, object]] = []
        self.detect_s: list[float] = []
        self.render_s: list[float] = []
        self.n_frames = self.n_det = self.n_gated = self.n_too_old = 0
        self.world: WorldState | None = None   # the last frame's true world (truth: for fault injection only)
        self.wall_first: float | None = None

    @property
    def t(self) -> float:
        """Simulated time [s] of the next tick."""
        return self.step_index * self.dt

    # ---------------------------------------------------------------- one tick
    def tick(self) -> bool:
        """One physics step through the named steps; False once the flight has ended."""
        t = self.t
        gimbal = _plant.gimbal_state(self.q.R_WB, self.cfg.gimbal, self.look)
        if self.recent is not None:
            self.recent.push(t, self.ps, self.q, self.look)
        own = self.own = self.nav.measure(self.q, gimbal.level_roll, gimbal.level_pitch)
        self.poses.push(t, own.p_W, own.R_WB, GimbalAngles(own.gimbal_roll, own.gimbal_pitch))
        if self.link is not None and self.link.due(t):
            self.link.step(t, _motion.acceleration(self.cfg.scenario.platform.motion, t))
        if self.step_index % self.n_cam == 0:
            true_W = (self.ps.x, self.ps.y, self.tag_z)
            if self.faults is None:
                self.in_flight.append(InFlight(t + self.cfg.latency_s, self.sense(t, gimbal), true_W))
            else:
                self._deliver(self.sense(t, gimbal), true_W)
        self.estimate(t, [(f, self.detect(f.frame)) for f in self._arrivals(t)])
        if _contact.first_contact(self.q.p_W, self.q.R_WB, self.ps, self.cfg.scenario.platform, self.cfg.touchdown):
            self.touchdown = self._settle()
        if self.step_index % self.n_ctrl == 0 or self.touchdown is not None:
            decision = self.decide(t)
            if decision.mode == "touchdown":
                self.status = "touchdown"
                self.log(decision)
                return False
            self.cmd = self.act(decision)
            self.log(decision)
        self.step_plant()
        return self.step_index * self.dt < self.cfg.max_time_s

    def _settle(self) -> _contact.Touchdown:
        """The gear met a surface: the contact physics decides how it ends (the thrust
        goes to what the landing controller commands on contact, the wind is held)."""
        cfg = self.cfg
        return _contact.settle(self.q, self.ps, cfg.scenario.platform.motion, cfg.scenario.platform, cfg.plant,
                               cfg.touchdown, self.true_wind_W(), cfg.landing.contact_thrust_accel(cfg.plant.g),
                               cfg.landing.contact_ramp_s)

    def true_wind_W(self) -> np.ndarray:
        """The TRUE wind (3,) [m/s] at the vehicle now (turbulence and discrete gusts included)."""
        wind_W = self.wind.velocity_W
        return wind_W + self.gusts.velocity_W(self.t) if self.gusts is not None else wind_W

    def sense(self, t: float, gimbal: _plant.GimbalState | None = None) -> CameraFrame:
        """Capture the frame at ``t`` from the true world (``gimbal``: the joints' true state
        at ``t``, computed from the plant when not given)."""
        st = world_state(self.cfg, t, self.ps, self.q, gimbal=gimbal)
        seed = int(np.random.SeedSequence([self.cfg.seed, self.n_frames]).generate_state(1, dtype=np.uint32)[0])
        self.world = st
        frame = (self.camera.capture(st, seed) if self.recent is None
                 else self.camera.capture(st, seed, states_at=self.recent.states_at))
        self.n_frames += 1
        if self.n_frames == 1:
            self.wall_first = time.perf_counter()  # after the first frame's kernel compile
        self.detect_s.append(frame.detections.latency_s)
        d = frame.detections.chosen
        self.n_det += d is not None and d.T_CF is not None
        if frame.render_s is not None:
            self.render_s.append(frame.render_s)
        return frame

    def _deliver(self, frame: CameraFrame, true_W: tuple[float, float, float]) -> None:
        """A captured frame through the camera faults (:mod:`alight.eval.faults`): lost
        (logged as dropped), or on its way with its latency."""
        out, t_arrival, tag = self.faults.deliver(frame, self.world)
        if out is None:
            self.frames.append(FrameLog(frame.t, False, None, true_W, 1e3 * frame.detections.latency_s, arrived=False,
                                        dropped=True))
        else:
            self.in_flight.append(InFlight(t_arrival, out, true_W, tag))

    def _arrivals(self, t: float) -> list[InFlight]:
        """The frames that reach the flight software at ``t`` (in capture order)."""
        arrived = [f for f in self.in_flight if f.t_arrival <= t + 1e-12]
        if arrived:
            self.in_flight = [f for f in self.in_flight if f.t_arrival > t + 1e-12]
        return arrived

    def detect(self, frame: CameraFrame) -> Measurement | None:
        """An arrived frame's target tag through the chain (camera -> gimbal -> body-planar
        -> W) at the navigation pose of its time stamp, with its covariance."""
        if self.keep_video:
            self.video.append((frame.image, frame.detections))
        d = frame.detections.chosen
        if d is None or d.T_CF is None:
            return None
        stamp = min(self.nav.stamp(frame.t), self.t)   # a stamp can be late, not in the future
        pose = self.poses.query(stamp)
        yaw_b = frames.R_to_rpy(pose.R_WB)[2]
        # The pivot is fixed in B; the chain takes it in BP at this instant.
        R_WBP = frames.rot_z(yaw_b)
        mount = GimbalMount(R_GC=self.mount.R_GC, p_GC=self.mount.p_GC,
                            p_BPG=R_WBP.T @ pose.R_WB @ np.asarray(self.cfg.scenario.camera_mount.p_BG))
        z_W = tag_position_W(d.T_CF, mount, pose.gimbal, pose.p_WB, yaw_b)
        R_W = None
        if self.cfg.measurement_noise.model != "constant":
            R_WC = R_WBP @ frames.rot_x(pose.gimbal.roll) @ frames.rot_y(pose.gimbal.pitch) @ self.mount.R_GC
            R_W = measurement_R(d.T_CF[:3, 3], R_WC, self.f_px * frame.detections.scale,
                                self.tag_sizes[(d.family, d.tag_id)], self.noise, self.cfg.ekf,
                                self.own_noise, self.own.v_W, R_CF=d.T_CF[:3, :3])
        return Measurement(stamp, self.t, z_W, R_W)

    def estimate(self, t: float, arrived: list[tuple[InFlight, Measurement | None]]) -> None:
        """Hand the arrived measurements to the EKF (at their time stamps); predict at ekf_hz."""
        ekf = self.ekf
        for f, m in arrived:
            res = None
            if m is not None:
                if (ekf.t is None or ekf.t < t) and ekf.initialised:
                    ekf.predict_to(t)
                res = ekf.update(m.t_capture, m.z_W, m.R_W)
                self.det_since_ctrl = True
                if res.accepted:
                    self.t_last_update = max(m.t_capture, self.t_last_update or -math.inf)
                    if self.kinematic:
                        self._feed_kinematic(m)
                self.n_gated += res.status == "gated"
                self.n_too_old += res.status == "too_old"
            if f.fault is not None and f.fault.false_kind is not None:
                self.faults.note_false(m is not None, None if res is None else res.status)
            self._log_frame(f, m, res)
        if self.step_index % self.n_ekf == 0 and ekf.initialised:
            ekf.predict_to(t)

    def platform_acceleration(self, t: float) -> float:
        """The platform's forward acceleration [m/s^2] the flight software has at ``t``: a
        cooperative platform's report while a fresh one has arrived (``platform_link``), else
        its own estimate at the last accepted measurement."""
        a = self.link.acceleration(t) if self.link is not None else None
        return self.accel.value if a is None else a

    def _feed_kinematic(self, m: Measurement) -> None:
        """An accepted measurement to the kinematic acceleration filter, along the EKF's
        heading, with its variance along it (the measurement's covariance, else the EKF's)."""
        est = self.ekf.estimate()
        if est is None:
            return
        e = np.array([math.cos(est.theta), math.sin(est.theta), 0.0])
        var = (float(e @ m.R_W @ e) if m.R_W is not None else self.cfg.ekf.meas_sigma_m[0] ** 2)
        self.accel.add(m.t_capture, m.z_W, est.theta, var)

    def _log_frame(self, f: InFlight, m: Measurement | None, res, arrived: bool = True) -> None:
        z = None if m is None else tuple(float(v) for v in m.z_W)
        nis = None if res is None or res.nis is None else float(res.nis)
        tag = f.fault if f.fault is not None else FaultTag(round(f.t_arrival - f.frame.t, 9))
        self.frames.append(FrameLog(f.frame.t, m is not None, z, f.true_W, 1e3 * f.frame.detections.latency_s,
                                    arrived, nis, False, tag.frozen, tag.false_kind, tag.latency_s, tag.spiked,
                                    None if res is None else res.status))

    def decide(self, t: float) -> Decision:
        """Mission mode from the target estimate, then (landing) plan or re-plan."""
        if self.cfg.target_estimate == "truth":
            # The true target as the flight software's frame has it: moved by the navigation's
            # own position error now, so the relative geometry is true (what perfect perception
            # measures from the estimated own position).
            true = TargetState.from_platform(self.ps, self.tag_z,
                                             _motion.acceleration(self.cfg.scenario.platform.motion, t))
            target = dataclasses.replace(true, p_W=true.p_W + (self.own.p_W - self.q.p_W))
            logged = target
            self.det_since_ctrl = True    # perfect perception: the target is always seen
        else:
            logged = self.ekf.estimate()
            target = self._target_from(t, logged)
        own = self.own   # the flight software knows itself only through its navigation
        if target is not None:
            deck_z = target.p_W[2]
        elif self.last_target is not None:   # the last estimate's: it carries the navigation's own bias
            deck_z = self.last_target[1].p_W[2]
        else:
            deck_z = self.tag_z
        alt = own.p_W[2] - deck_z
        mode = self.mission.update(MissionInput(t, self.det_since_ctrl, target is not None, self.err, alt,
                                                self.touchdown is not None))
        self.det_since_ctrl = False
        if target is not None and mode != "recover":
            self.last_target = self._search_seed(t, target, logged)
        elif mode == "land" and self.last_target is not None:   # committed, blind: the last estimate, predicted
            target = self.last_target[1].predict(t - self.last_target[0], accelerate=True,
                                                 hold_s=self.cfg.acceleration.hold_max_s)
        if mode == "land" and target is not None:
            self._plan(t, target)
        return Decision(t, mode, target, logged)

    def _search_seed(self, t: float, target: TargetState, est) -> tuple[float, TargetState]:
        """(time, target) a search (or a blind final descent) predicts from: the filter's
        estimate at the capture time of its last accepted measurement (not its prediction
        since, which carries the yaw rate's error into the heading), its yaw rate kept only
        if the covariance makes it significant (``search_omega_significance``). With a
        perfect target (truth mode) or no history: ``target`` at ``t``."""
        tu = self.t_last_update
        if self.cfg.target_estimate == "truth" or est is None or tu is None:
            return t, target
        if self._seed is not None and self._seed[0] == tu:
            return self._seed
        at = self.ekf.estimate_at(tu) or est
        seed = TargetState.from_estimate(at, self.platform_acceleration(t))
        if abs(seed.omega) < self.cfg.search_omega_significance * math.sqrt(max(float(at.P[5, 5]), 0.0)):
            seed = dataclasses.replace(seed, omega=0.0)
        self._seed = (at.t, seed)
        return self._seed

    def _target_from(self, t: float, est) -> TargetState | None:
        """The controllers' target from the EKF's estimate ``est`` (None: none): with the
        forward acceleration (:mod:`alight.estimation.acceleration`: the kinematic filter,
        fed in :meth:`estimate`, or the window slope, fed the filter's speed once per
        accepted measurement, stamped with its capture time) held over the time
        since that measurement (at most ``acceleration.hold_max_s``), which the filter
        predicts at constant speed."""
        if est is None:
            self.accel.reset()
            return None
        tu = self.t_last_update
        if not self.kinematic and tu is not None and tu != self.t_accel_fed:   # a measurement
            self.accel.update(tu, est.v)                                         # corrected the filter
            self.t_accel_fed = tu
        target = TargetState.from_estimate(est, self.platform_acceleration(t))
        if tu is not None:
            target = target.accelerated(t - tu, self.cfg.acceleration.hold_max_s)
        return target

    def _plan(self, t: float, target: TargetState) -> None:
        cfg, q = self.cfg, self.own
        if self.land is None:
            if t - self.plan_failed_t < cfg.plan_retry_s - 1e-9:
                return
            plan = self.planner.plan(landing_request(t, q.p_W, q.v_W, target, cfg.landing, self.planner.cfg,
                                                     wind_W=self.wind_W, feet_B=self.feet_B,
                                                     integral_W=self.tracker.integral_accel()))
            self.plans.append(plan)
            if plan.success:
                # The tracker's integral (the wind and drag it was holding off) carries over.
                self.plan, self.last_plan_t = plan, t
                self.land = LandingController(plan, cfg.landing, integral_accel=self.tracker.integral_accel(),
                                              gear_height=cfg.touchdown.gear_height,
                                              feet_B=self.feet_B)
            else:  # keep tracking (hovering over the target) and try again plan_retry_s later
                self.plan_failed_t = t
                self.events.append(LoopEvent(t, "plan failed, tracking instead", plan.reason))
        elif t - self.last_plan_t >= cfg.replan_every_s and t < self.plan.t_end - cfg.replan_stop_s:
            p0, v0 = self.land.unled(q.p_W, q.v_W)   # from where the plan alone has it (the level-off's lead)
            req = landing_request(t, p0, v0, target, cfg.landing, self.planner.cfg, horizon=self.plan.t_end - t,
                                  wind_W=self.wind_W, feet_B=self.feet_B, integral_W=self.land.integral_accel())
            new = self.planner.replan(req, self.plan)
            self.plans.append(new)
            if new.success:
                self.plan = new
                self.land.set_plan(new)
            else:
                self.events.append(LoopEvent(t, "re-plan failed, following the previous plan", new.reason))
            self.last_plan_t = t

    def act(self, d: Decision) -> AttitudeCommand:
        """The landing controller on its plan, else tracking (or the search when lost)."""
        dt_c = 1.0 / self.cfg.rates.control_hz
        q = self.own
        if self.wind_est is not None:   # over the last control step, under the command held over it
            self.wind_W = self.wind_est.update(dt_c, q.v_W, q.R_WB, self.cmd.thrust)
        if d.mode == "land" and self.land is not None and d.target is not None:
            cmd, _, e = self.land.update(d.t, dt_c, q.p_W, q.v_W, d.target, q.R_WB, wind_W=self.wind_W)
            self.err = float(np.linalg.norm(e))
            self.look_cmd = look_command(q.p_W, q.yaw, d.target.p_W, self.cfg.gimbal)
            return cmd
        if d.mode != "land" and self.land is not None:
            self.tracker.preload(self.land.integral_accel())   # the disturbance it learnt, handed back
            self.land = None  # a go-around or recovery re-plans from scratch next time
        p_ref, v_ref, a_ff, yaw = self._tracking_reference(d)
        cmd, _ = self.tracker.update(dt_c, q.p_W, q.v_W, p_ref, v_ref, a_ff, yaw=yaw, wind_W=self.wind_W)
        # the gimbal at the estimate, else at the search's prediction (p_ref is over it)
        aim = d.target.p_W if d.target is not None else (p_ref[0], p_ref[1], self.last_target[1].p_W[2])
        self.look_cmd = look_command(q.p_W, q.yaw, aim, self.cfg.gimbal)
        self.err = float(np.linalg.norm(p_ref - q.p_W)) if d.target is not None else math.nan
        return cmd

    def _tracking_reference(self, d: Decision):
        """(p_ref, v_ref, a_ff, yaw) in W: over the target, or where it should be now."""
        cfg, tg, t = self.cfg, d.target, d.t
        if d.mode != "discover":
            self.discover_height = None
        if tg is not None and d.mode in ("track", "discover", "land", "go-around"):
            off = cfg.track_offset
            if d.mode == "go-around":   # climb back to the go-around height over the target's track
                off = (off[0], off[1], cfg.mission.go_around_height_m)
            elif d.mode == "discover" and cfg.discover_holds_height:   # keep the footprint until tracking
                if self.discover_height is None:   # latched at the first estimate of this discovery,
                    self.discover_height = min(float(self.own.p_W[2] - tg.p_W[2]),   # at most where a
                                               cfg.mission.recovery_altitude_m)        # search begins
                off = (off[0], off[1], max(off[2], self.discover_height))
            return (*tg.carried_W(off), tg.theta)
        if self.last_target is None:
            # Nothing known yet: keep the course the flight began with (own velocity; the
            # approach starts speed matched behind the platform) and search along it as for
            # a lost target, instead of braking away from a platform not yet seen.
            q = self.own
            v_h = float(np.hypot(q.v_W[0], q.v_W[1]))
            heading = math.atan2(q.v_W[1], q.v_W[0]) if v_h > 0.5 else q.yaw
            self.last_target = (t, TargetState((q.p_W[0], q.p_W[1], self.tag_z), heading, v_h))
        return self._search_reference(d)

    def _search_reference(self, d: Decision):
        """Lost (recovering, searching, or going around without an estimate): over where the
        two-wheel model puts the last estimate now, its forward acceleration held for
        ``acceleration.hold_max_s`` when ``search_accelerates`` (:func:`_search_path`),
        within the geofence around it; after the search horizon, hold over the search's
        last point. (p_ref, v_ref, a_ff, yaw) in W."""
        cfg = self.cfg
        t_last, tg = self.last_target
        lost = d.t - t_last
        deck_z = float(tg.p_W[2])   # the last estimate's (the navigation's frame, its bias included)
        if d.mode == "go-around":
            up = deck_z + cfg.mission.go_around_height_m
        else:
            up = deck_z + min(cfg.search_max_altitude_m, cfg.mission.recovery_altitude_m + cfg.search_widen_mps * lost)
        sgn = tg.drive_sign
        b = sgn * tg.a if cfg.search_accelerates else 0.0
        s_path, speed, accel = _search_path(max(sgn * tg.v, 0.0), b, cfg.acceleration.hold_max_s, lost,
                                            0.9 * cfg.geofence_radius_m, cfg.search_horizon_s)
        # along the two-wheel model's arc, parametrised by the last speed (a platform seen
        # standing: a straight line along its heading)
        arc = tg if abs(tg.v) > STOPPED_MPS else dataclasses.replace(tg, v=sgn, omega=0.0)
        pred = arc.predict(s_path / abs(arc.v))
        p_ref = np.array([pred.p_W[0], pred.p_W[1], up])
        if lost >= cfg.search_horizon_s or speed <= 0.0:
            return p_ref, np.zeros(3), np.zeros(3), pred.theta
        ratio = speed / abs(arc.v)
        a_ff = pred.a_W * ratio ** 2 + accel * sgn * pred.e_x   # centripetal at the search's speed, forward
        return p_ref, pred.v_W * np.array([ratio, ratio, 0.0]), a_ff, pred.theta

    def log(self, d: Decision) -> None:
        """A trajectory row: truth (plant, platform), the flight software's own-state and
        target estimates, and the target estimate's consistency (:meth:`_nees`)."""
        q, ps, est, own = self.q, self.ps, d.logged, self.own
        e = (est.p_W[0], est.p_W[1], est.p_W[2], est.theta, est.v) if est is not None else (math.nan,) * 5
        self.rows.append(LogRow(round(d.t, 6), d.mode, q.p_W[0], q.p_W[1], q.p_W[2], q.v_W[0], q.v_W[1], q.v_W[2],
                                q.rpy[0], q.rpy[1], q.rpy[2], ps.x, ps.y, self.tag_z, ps.theta, ps.v,
                                float(np.linalg.norm(q.p_W - [ps.x, ps.y, self.tag_z])), self.err, *e,
                                own.p_W[0], own.p_W[1], own.p_W[2], own.v_W[0], own.v_W[1], own.v_W[2],
                                own.rpy[0], own.rpy[1], own.rpy[2], *self._nees(est),
                                *self._nav_sigma(own), int(own.gnss_ok), math.degrees(self.look), *self._winds(),
                                *self._accelerations(d.t)))

    def _accelerations(self, t: float) -> tuple[float, float, float]:
        """(true forward acceleration of the platform, the flight software's, the kinematic
        filter's probability that the platform accelerates) for the log."""
        p = float(self.accel.model_probability) if self.kinematic and self.cfg.acceleration.enabled else math.nan
        return (float(_motion.acceleration(self.cfg.scenario.platform.motion, t)),
                float(self.platform_acceleration(t)), p)

    def _winds(self) -> tuple[float, float, float, float]:
        """(true wind x, y, estimated x, y) [m/s] for the log (NaN estimate without one)."""
        w = self.true_wind_W()
        e = self.wind_W if self.wind_W is not None else (math.nan, math.nan)
        return float(w[0]), float(w[1]), float(e[0]), float(e[1])

    @staticmethod
    def _nav_sigma(own: NavState) -> tuple[float, float, float]:
        s = own.p_sigma_m
        return (math.nan,) * 3 if s is None else (float(s[0]), float(s[1]), float(s[2]))

    def _nees(self, est) -> tuple[float, float]:
        """(7-state NEES, 3-D position NEES) of the EKF's estimate, scored where the filter
        can be right: in the navigation frame, i.e. against the platform's true state moved
        by the quadrotor's own position error now (the target is measured from the estimated
        own position, so the quadrotor-to-target relative position is what the estimate
        carries; the world-frame error, bias included, is in the est_* columns), with the
        slow navigation errors no measurement reveals (yaw bias, time-stamp offset) and the
        detector's systematic error
        added to P as a consider covariance (estimation.measurement). NaN without an EKF
        estimate."""
        P = getattr(est, "P", None)
        if P is None:
            return math.nan, math.nan
        ps, own = self.ps, self.own
        ref = np.array([ps.x, ps.y, self.tag_z]) + (own.p_W - self.q.p_W)
        # the platform's velocity in the navigation frame: its own plus the frame's drift
        v_nav = np.array([ps.v * math.cos(ps.theta), ps.v * math.sin(ps.theta), 0.0]) + self.nav.pos_bias_rate
        th_ref, v_ref = math.atan2(v_nav[1], v_nav[0]), math.hypot(v_nav[0], v_nav[1])
        if ps.v < 0.0:   # the filter's (theta, v) sign convention: keep the platform's heading
            th_ref, v_ref = frames.wrap_angle(th_ref + math.pi), -v_ref
        dx = np.array([*(np.asarray(est.p_W) - ref), frames.wrap_angle(est.theta - th_ref), est.v - v_ref,
                       est.omega - ps.omega, est.v_z - v_nav[2]])
        Pc = np.array(P, dtype=float)
        p_rel = np.asarray(est.p_W) - own.p_W
        Pc[:3, :3] += consider_covariance(p_rel, own.v_W, self.own_noise) + detector_bias_covariance(
            p_rel, self.f_px, self.noise)
        return normalised_squared(dx, Pc), normalised_squared(dx[:3], Pc[:3, :3])

    def step_plant(self) -> None:
        """Advance the TRUE world by one physics step (command held, wind moved on)."""
        wind_W = self.wind.advance(self.dt, self.q.v_W)
        if self.gusts is not None:   # discrete gusts, at the middle of the held step
            wind_W = wind_W + self.gusts.velocity_W(self.t + 0.5 * self.dt)
        self.q = _plant.step(self.q, self.cmd, self.dt, self.cfg.plant, wind_W)
        if self.cfg.gimbal.pointing != "nadir":
            self.look = _plant.slew_look(self.look, self.look_cmd, self.cfg.gimbal, self.dt)
        self.ps = _motion.advance(self.cfg.scenario.platform.motion, self.ps, self.dt, substep=self.dt)  # exact arcs
        self.step_index += 1

    # ---------------------------------------------------------------- a whole flight
    def run(self, progress: Callable[[float], None] | None = None) -> LoopResult:
        """Fly until touchdown, ``max_time_s`` or Ctrl-C (status "interrupted": the
        result holds everything up to the interrupt; the caller re-raises).
        ``progress(t)`` is called every 0.1 simulated seconds."""
        wall0 = time.perf_counter()
        every = int(self.cfg.rates.physics_hz / 10)
        try:
            while self.t < self.cfg.max_time_s and self.tick():
                if progress is not None and self.step_index % every == 0:
                    progress(self.t)
        except BaseException as e:  # noqa: BLE001 - only interrupts are handled here
            if not is_interrupt(e):
                raise
            self.status = "interrupted"
        for f in self.in_flight:   # captured, not yet delivered when the flight ended
            self._log_frame(f, None, None, arrived=False)
        self.in_flight = []
        return self.result(time.perf_counter() - wall0)

    def result(self, wall_s: float) -> LoopResult:
        t_end = self.t
        steady = None
        frame_s = 1.0 / self.cfg.rates.camera_hz
        if self.wall_first is not None and t_end > frame_s:
            steady = (t_end - frame_s) / (time.perf_counter() - self.wall_first)
        td = self.touchdown if self.status == "touchdown" else None
        return LoopResult(self.status, td, t_end, wall_s, steady, tuple(self.rows), tuple(self.frames),
                          tuple(self.plans), tuple(self.events), tuple(self.mission.log), self.n_frames, self.n_det,
                          self.n_gated, tuple(self.detect_s), tuple(self.render_s), self.ekf.n_resets,
                          tuple(self.video), self._fault_summary(),
                          {} if self.link is None else {"sent": self.link.sent, "lost": self.link.lost})

    def _fault_summary(self) -> dict:
        """What the faults did (counts of the camera faults, the outages' and gusts'
        events) and the EKF's too-old measurements, for ``metrics.json``."""
        nav_out = self.nav.outage
        return {"enabled": list(self.cfg.faults.enabled_names), "measurements_too_old": self.n_too_old,
                **(self.faults.counts() if self.faults is not None else {}),
                "gnss_outages": [list(iv) for iv in nav_out.intervals] if nav_out is not None else [],
                "gusts": [{"t0": g.t0, "duration_s": g.duration_s, "amplitude_mps": g.amplitude_mps,
                           "direction_W": [float(v) for v in g.direction_W]}
                          for g in (self.gusts.gusts if self.gusts is not None else ())]}
