"""Mission state machine: discover -> track -> land -> touchdown, with recovery.

Modes
    ``discover``  search/hover until the target has been seen continuously for
                  ``discovery_time_s`` (authors: 1 s) with an estimate available.
    ``track``     follow the target (PID); after ``tracking_time_s`` (authors: 5 s)
                  in this mode, with the estimate available, the tracking error
                  at most ``land_start_error_m`` and the tag in view (seen within
                  ``detection_gap_s``), start landing.
    ``land``      follow the landing plan. It is aborted, and the vehicle goes
                  around, when the landing error exceeds ``abort_error_m`` or the
                  tag has not been seen for ``go_around_unseen_s`` (shorter than
                  the lost timeout: the visibility degrades near the deck first),
                  unless it is below ``commit_altitude_m``, where the tag overfills
                  the view by geometry and the landing is committed: neither an
                  unseen tag nor a dropped estimate (the flight software then lands on
                  the last estimate, predicted) ends it for ``commit_blind_s``.
    ``go-around`` climb to ``go_around_height_m`` above the deck over the target
                  estimate; once there with the tag seen again (re-acquired),
                  ``track`` (its timer restarts) and try again; not re-acquired
                  within ``go_around_timeout_s`` (the lost timeout and a dropped estimate
                  do not end it: it climbs over where the target should be): ``recover``. After
                  ``max_landing_attempts`` landings the mission keeps tracking and
                  lands no more (``attempts`` counts them).
    ``recover``   climb to ``recovery_altitude_m`` above the (last known) deck, then
                  search again (``discover``); with ``recover_on_sight`` a detection
                  now and an estimate (the filter has restarted on the tag) end it
                  at once (``discover``, whose timer asks for 1 s of them before
                  tracking): a climb over the old estimate while the camera sees the
                  platform again let it drive away.
    ``touchdown`` contact reported (terminal; success or failure is the plant's
                  classification).

    From ``track``, ``land`` or ``go-around`` the target is lost after ``lost_timeout_s``
    (authors: 1 s) without a detection, or when the estimate is dropped, and the
    mission recovers. A touchdown flag ends any airborne mode.

"Seen continuously" means a run of detections with no gap longer than
``detection_gap_s`` (a camera delivers frames, not a continuum); its length is the
span from its first to its last detection.

:func:`mission_step` is the pure transition function; every transition returns a
reason string, and :class:`Mission` keeps the log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ..config import configclass, param

__all__ = ["MODES", "MissionConfig", "MissionInput", "MissionState", "Transition", "mission_step", "Mission"]

MODES = ("discover", "track", "land", "go-around", "recover", "touchdown")
_EPS = 1e-9   # [s] timer comparisons tolerate float time stamps (1.55 + 1.0 != 2.55 in binary)


@configclass
class MissionConfig:
    """Timers and bounds; the three timers are the authors'."""

    discovery_time_s: float = param(1.0, ge=0.0, le=60.0,
                                    doc="[s] target seen continuously this long before tracking (authors: 1 s)")
    tracking_time_s: float = param(5.0, ge=0.0, le=600.0, doc="[s] tracking before landing (authors: 5 s)")
    lost_timeout_s: float = param(1.0, gt=0.0, le=60.0, doc="[s] no detection this long: target lost (authors: 1 s)")
    detection_gap_s: float = param(0.25, gt=0.0, le=10.0,
                                   doc="[s] longest gap between detections that still counts as continuous "
                                       "(chosen: a few frames at 10-20 Hz)")
    land_start_error_m: float = param(0.5, gt=0.0,
                                      doc="[m] tracking error at most this to start landing (chosen)")
    abort_error_m: float = param(1.0, gt=0.0,
                                 doc="[m] landing error above this aborts and goes around (chosen: the 1 m "
                                     "trajectory threshold of the authors' landing controller)")
    go_around_unseen_s: float = param(0.5, gt=0.0, le=60.0,
                                      doc="[s] no detection this long while landing: go around (chosen: 10 frames "
                                          "at 20 Hz; below lost_timeout_s)")
    commit_altitude_m: float = param(1.0, ge=0.0, le=20.0,
                                     doc="[m] below this height above the deck the landing is committed: an unseen "
                                         "tag no longer goes around (chosen: below ~1 m the default 0.5 m tag "
                                         "overfills a 70 deg down-looking camera; the last metre is flown blind "
                                         "on the estimate)")
    commit_blind_s: float = param(2.0, gt=0.0, le=60.0,
                                  doc="[s] a committed landing (below commit_altitude_m) goes on without a detection "
                                      "or an estimate (on the last estimate, predicted) for at most this long, "
                                      "then recovers (chosen)")
    go_around_height_m: float = param(3.0, gt=0.0, le=100.0,
                                      doc="[m] climb to this height above the deck before trying again (chosen: the "
                                          "tracking height)")
    go_around_timeout_s: float = param(5.0, gt=0.0, le=600.0,
                                       doc="[s] not re-acquired this long after a go-around began: recover "
                                           "(chosen; the lost timeout and a dropped estimate do not end a go-around)")
    max_landing_attempts: int = param(3, ge=1, le=100, doc="landing attempts before the mission stops trying "
                                                            "(chosen)")
    recovery_altitude_m: float = param(6.0, gt=0.0, le=200.0,
                                       doc="[m] climb to this height above the deck to search again (chosen)")
    altitude_tol_m: float = param(0.3, gt=0.0, doc="[m] recovery altitude counts as reached within this")
    recover_on_sight: bool = param(True, doc="a detection with an estimate during recover goes to discover at "
                                             "once (module doc; False: only at the recovery altitude, as "
                                             "before 2026-12-22)")

    def __post_init__(self):
        _check_timers(self)


def _check_timers(cfg: "MissionConfig") -> None:
    if not cfg.go_around_unseen_s < cfg.lost_timeout_s <= cfg.commit_blind_s:
        raise ValueError(f"mission timers must satisfy go_around_unseen_s ({cfg.go_around_unseen_s}) < "
                         f"lost_timeout_s ({cfg.lost_timeout_s}) <= commit_blind_s ({cfg.commit_blind_s})")


@dataclass(frozen=True)
class MissionInput:
    """What the mission sees at time ``t`` [s]: a detection this step; whether a
    target estimate is available; the position error [m] between the quadrotor and
    its reference (tracking or landing; NaN when unknown); the altitude [m] of the
    body above the deck top (last known deck height while the target is lost);
    whether touchdown was detected."""

    t: float
    has_detection: bool
    estimate_ok: bool
    position_error: float = math.nan
    altitude: float = math.nan
    touchdown: bool = False


@dataclass(frozen=True)
class MissionState:
    """Mode, when it was entered [s], the current detection run: its start
    ``seen_since`` and the last detection ``last_seen`` [s] (None: none yet), and the
    landing ``attempts`` started so far."""

    mode: str = "discover"
    mode_since: float = 0.0
    seen_since: float | None = None
    last_seen: float | None = None
    attempts: int = 0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"MissionState.mode: {self.mode!r} is not one of {list(MODES)}")


@dataclass(frozen=True)
class Transition:
    """A logged mode change at time ``t`` [s]."""

    t: float
    from_mode: str
    to_mode: str
    reason: str


def _enter(state: MissionState, mode: str, t: float) -> MissionState:
    return replace(state, mode=mode, mode_since=t)


def mission_step(state: MissionState, inp: MissionInput,
                 cfg: MissionConfig = MissionConfig()) -> tuple[MissionState, str]:
    """Transition function: ``(new_state, reason)``; ``reason`` is "" when the mode stays."""
    t = float(inp.t)
    # Detection run bookkeeping (every mode).
    seen_since, last_seen = state.seen_since, state.last_seen
    if inp.has_detection:
        if last_seen is None or t - last_seen > cfg.detection_gap_s + _EPS:
            seen_since = t
        last_seen = t
    elif last_seen is not None and t - last_seen > cfg.detection_gap_s + _EPS:
        seen_since = None
    s = replace(state, seen_since=seen_since, last_seen=last_seen)
    mode = s.mode
    if mode == "touchdown":
        return s, ""
    if inp.touchdown:
        return _enter(s, "touchdown", t), f"touchdown detected in {mode}"
    if mode == "discover":
        run = 0.0 if seen_since is None else last_seen - seen_since   # span of the detections
        if run >= cfg.discovery_time_s - _EPS and inp.estimate_ok:
            return _enter(s, "track", t), f"target seen continuously for {run:.2f} s (>= {cfg.discovery_time_s:.2f} s)"
        return s, ""
    if mode in ("track", "land", "go-around"):
        unseen = math.inf if last_seen is None else t - last_seen
        # a go-around has its own timeout; a committed landing flies its last metre blind
        committed = mode == "land" and _below_commit(inp, cfg) and unseen <= cfg.commit_blind_s + _EPS
        keep = mode == "go-around" or committed
        if unseen > cfg.lost_timeout_s + _EPS and not keep:
            return _enter(s, "recover", t), (f"target lost: no detection for {unseen:.2f} s "
                                             f"(> {cfg.lost_timeout_s:.2f} s) in {mode}")
        if not inp.estimate_ok and not keep:
            return _enter(s, "recover", t), f"target estimate dropped in {mode}"
        return {"track": _track_step, "land": _land_step, "go-around": _go_around_step}[mode](s, inp, cfg, unseen)
    # recover
    if cfg.recover_on_sight and inp.has_detection and inp.estimate_ok:
        return _enter(s, "discover", t), "target seen with an estimate while recovering, discovering"
    if math.isfinite(inp.altitude) and inp.altitude >= cfg.recovery_altitude_m - cfg.altitude_tol_m:
        return _enter(s, "discover", t), (f"recovery altitude reached ({inp.altitude:.2f} m >= "
                                          f"{cfg.recovery_altitude_m - cfg.altitude_tol_m:.2f} m), searching")
    return s, ""


def _below_commit(inp: MissionInput, cfg: MissionConfig) -> bool:
    """Below the commit altitude: the landing is committed (module doc)."""
    return math.isfinite(inp.altitude) and inp.altitude < cfg.commit_altitude_m


def _track_step(s: MissionState, inp: MissionInput, cfg: MissionConfig, unseen: float) -> tuple[MissionState, str]:
    t, err = float(inp.t), inp.position_error
    tracked = t - s.mode_since
    if tracked >= cfg.tracking_time_s - _EPS and s.attempts < cfg.max_landing_attempts:
        # ... and only with the tag in view now (seen within detection_gap_s): a landing begun
        # on an estimate the camera has stopped confirming went around at once.
        if math.isfinite(err) and err <= cfg.land_start_error_m and unseen <= cfg.detection_gap_s + _EPS:
            return replace(_enter(s, "land", t), attempts=s.attempts + 1), (
                f"tracked for {tracked:.2f} s (>= {cfg.tracking_time_s:.2f} s), error {err:.2f} m <= "
                f"{cfg.land_start_error_m:.2f} m, tag in view; landing attempt {s.attempts + 1} of {cfg.max_landing_attempts}")
    return s, ""


def _land_step(s: MissionState, inp: MissionInput, cfg: MissionConfig, unseen: float) -> tuple[MissionState, str]:
    t, err = float(inp.t), inp.position_error
    if math.isfinite(err) and err > cfg.abort_error_m:
        return _enter(s, "go-around", t), f"abort landing: error {err:.2f} m > {cfg.abort_error_m:.2f} m, go around"
    if unseen > cfg.go_around_unseen_s + _EPS and not _below_commit(inp, cfg):
        return _enter(s, "go-around", t), (f"abort landing: tag unseen for {unseen:.2f} s "
                                           f"(> {cfg.go_around_unseen_s:.2f} s), go around")
    return s, ""


def _go_around_step(s: MissionState, inp: MissionInput, cfg: MissionConfig,
                    unseen: float) -> tuple[MissionState, str]:
    t = float(inp.t)
    high = math.isfinite(inp.altitude) and inp.altitude >= cfg.go_around_height_m - cfg.altitude_tol_m
    if high and unseen <= cfg.detection_gap_s + _EPS and inp.estimate_ok:
        return _enter(s, "track", t), (f"re-acquired at {inp.altitude:.2f} m after the go-around "
                                       f"({s.attempts} of {cfg.max_landing_attempts} attempts used)")
    if t - s.mode_since > cfg.go_around_timeout_s + _EPS:
        return _enter(s, "recover", t), (f"not re-acquired within {cfg.go_around_timeout_s:.1f} s of the "
                                         f"go-around (unseen for {unseen:.2f} s)")
    return s, ""


class Mission:
    """:func:`mission_step` with its state and a transition log."""

    def __init__(self, cfg: MissionConfig = MissionConfig(), t0: float = 0.0, mode: str = "discover"):
        self.cfg = cfg
        self.state = MissionState(mode=mode, mode_since=t0)
        self.log: list[Transition] = []

    @property
    def mode(self) -> str:
        return self.state.mode

    def update(self, inp: MissionInput) -> str:
        """Advance with ``inp``; returns the (possibly new) mode."""
        old = self.state.mode
        self.state, reason = mission_step(self.state, inp, self.cfg)
        if reason:
            self.log.append(Transition(float(inp.t), old, self.state.mode, reason))
        return self.state.mode
