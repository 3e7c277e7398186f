"""Target vehicle motion: the two-wheel (unicycle) model driven by speed and turn-rate profiles.

State: position (x, y) [m] in W, heading theta [rad] (0 = +x = East, counter-clockwise),
forward speed v [m/s] and turn rate omega [rad/s]: xdot = v cos theta, ydot = v sin theta,
thetadot = omega. Profiles give v(t), omega(t); the pose is integrated with the exact
constant-(v, omega) arc step over 1 ms sub-steps (mid-point inputs), so any profile is
integrated to well below a millimetre over a minute.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import frames
from ..config import configclass, param

PROFILES = ("straight", "circle", "figure-eight", "stop-and-go", "static")


@configclass
class MotionConfig:
    profile: str = param("straight", choices=PROFILES, doc="speed/turn-rate profile of the platform")
    speed: float = param(1.0, ge=0.0, le=30.0, doc="cruise speed v [m/s]")
    turn_radius: float = param(10.0, gt=0.0, doc="circle / figure-eight radius [m]")
    period: float = param(8.0, gt=0.0, doc="stop-and-go period [s] (half driving, half stopped, smooth ramps)")
    cycle_offset_s: float = param(0.0, ge=0.0, le=3600.0,
                                  doc="[s] how far into its stop-and-go cycle the platform is at t = 0 (0: at "
                                      "full speed, braking next; period / 2: stopped, pulling away next). Which "
                                      "phase a landing meets decides it: campaigns draw it per seed")
    start_xy: tuple[float, float] = param((0.0, 0.0), doc="start position in W [m]")
    start_heading_deg: float = param(0.0, ge=-360.0, le=360.0, doc="start heading [deg], 0 = East (+x), counter-clockwise")


@dataclass(frozen=True)
class PlatformState:
    """Platform state at time ``t`` [s]: ``p_WP`` (3,) [m] deck-frame origin on the ground,
    heading ``theta`` [rad] in [-pi, pi) (:func:`alight.frames.wrap_angle`), speed ``v`` [m/s], turn
    rate ``omega`` [rad/s]."""

    t: float
    x: float
    y: float
    theta: float
    v: float
    omega: float


def inputs(cfg: MotionConfig, t: float) -> tuple[float, float]:
    """(v [m/s], omega [rad/s]) of the profile at time ``t`` [s]."""
    v0 = cfg.speed
    if cfg.profile == "static":
        return 0.0, 0.0
    if cfg.profile == "straight":
        return v0, 0.0
    if cfg.profile == "circle":
        return v0, v0 / cfg.turn_radius
    if cfg.profile == "figure-eight":
        # Two circles of radius R driven in opposite senses: omega flips sign every
        # lap. A lap of 2 pi R takes 2 pi R / v; a smooth tanh switch avoids infinite
        # jerk at the crossing.
        lap = 2.0 * math.pi * cfg.turn_radius / max(v0, 1e-9)
        s = math.sin(math.pi * t / lap)
        return v0, (v0 / cfg.turn_radius) * math.tanh(20.0 * s)
    if cfg.profile == "stop-and-go":
        # Smooth (raised-cosine) speed between v0 and 0 with period ``period``.
        return v0 * 0.5 * (1.0 + math.cos(2.0 * math.pi * (t + cfg.cycle_offset_s) / cfg.period)), 0.0
    raise ValueError(f"unknown motion profile {cfg.profile!r}")  # pragma: no cover


def acceleration(cfg: MotionConfig, t: float, h: float = 1e-4) -> float:
    """Forward acceleration dv/dt [m/s^2] of the profile at time ``t`` [s] (central
    difference of :func:`inputs`; the profiles are smooth)."""
    return (inputs(cfg, t + h)[0] - inputs(cfg, max(t - h, 0.0))[0]) / (t + h - max(t - h, 0.0))


def arc_step(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """Exact unicycle step: from (x, y) [m], heading th [rad] at speed v [m/s] and turn
    rate w [rad/s] held for dt [s] (an arc, or a line when w ~ 0)."""
    if abs(w) < 1e-9:
        return x + v * dt * math.cos(th), y + v * dt * math.sin(th), th
    th1 = th + w * dt
    r = v / w
    return x + r * (math.sin(th1) - math.sin(th)), y - r * (math.cos(th1) - math.cos(th)), th1


def trajectory(cfg: MotionConfig, times: np.ndarray, substep: float = 1e-3) -> list[PlatformState]:
    """Platform states at sorted ``times`` (K,) [s] (t >= 0) by integrating from t = 0."""
    times = np.asarray(times, dtype=float)
    if times.size and (times[0] < 0 or np.any(np.diff(times) < 0)):
        raise ValueError("motion.trajectory: times must be sorted and >= 0")
    x, y = cfg.start_xy
    th = math.radians(cfg.start_heading_deg)
    t = 0.0
    out = []
    for tk in times:
        while t < tk - 1e-12:
            dt = min(substep, tk - t)
            v, w = inputs(cfg, t + 0.5 * dt)
            x, y, th = arc_step(x, y, th, v, w, dt)
            t += dt
        v, w = inputs(cfg, float(tk))
        out.append(PlatformState(float(tk), x, y, frames.wrap_angle(th), v, w))
    return out


def advance(cfg: MotionConfig, s: PlatformState, dt: float, substep: float = 1e-3) -> PlatformState:
    """The platform state ``dt`` [s] after ``s`` (same integration as :func:`trajectory`)."""
    x, y, th, t = s.x, s.y, s.theta, s.t
    t_end = s.t + dt
    while t < t_end - 1e-12:
        h = min(substep, t_end - t)
        v, w = inputs(cfg, t + 0.5 * h)
        x, y, th = arc_step(x, y, th, v, w, h)
        t += h
    v, w = inputs(cfg, t_end)
    return PlatformState(t_end, x, y, frames.wrap_angle(th), v, w)
