"""A scenario: the whole world as plain data, and its state at any time.

``ScenarioConfig`` gathers the tag pad and its print, the platform (deck and motion),
the sun and sky, the static casters, the quadrotor and its camera mount, and the
approach. ``world_state(cfg, t)`` gives every pose at time ``t`` [s]; the renderer
and the ground truth both read it, so they can never disagree.

The platform frame P has its origin on the ground under the deck centre; the deck
top is ``deck_height`` above it and the tag lies flat on the deck with its upright
top towards the platform's forward direction: ``R_PF`` has columns
x_F = -y_P, y_F = -x_P, z_F = -z_P (AprilTag's z points into the tag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import frames
from ..config import configclass, param
from . import approach as _approach
from . import motion as _motion
from . import quadrotor as _quad
from . import road as _road
from . import tags as _tags
from .casters import CasterConfig
from .materials import INKS, PRINTS
from .sun import SunConfig, direction_to_sun_W, sun_angles_deg

R_PF = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
R_PF.flags.writeable = False  # a shared constant
TAG_LIFT = 0.001  # the tag lies 1 mm above the deck so the two never z-fight [m]


@configclass
class TagConfig:
    pad: str = param("tag36h11", choices=tuple(_tags.PAD_PRESETS) + ("custom",), doc="pad preset (scenes.tags.pad_preset): 'tag36h11', 'tag16h5-paper', "
                                     "'tagCustom48h12-2level', or 'custom' with family/ids/sizes below")
    family: str = param("tag36h11", choices=_tags.FAMILIES, doc="'custom' pad: tag family of every level")
    ids: tuple[int, ...] = param((0,), doc="'custom' pad: tag ids, outermost first")
    sizes: tuple[float, ...] = param((0.5,), gt=0.0, doc="'custom' pad: tag sizes [m] (AprilTag's tag size: the detected square's edge), outermost first")
    print: str = param("bw", choices=tuple(PRINTS), doc="'bw' black on white, 'bluegreen' blue cells on green ink")

    def __post_init__(self):
        if self.pad == "custom" and len(self.ids) != len(self.sizes):
            raise ValueError(f"ids ({len(self.ids)}) and sizes ({len(self.sizes)}) must have the same length")
        if self.pad == "custom":
            pad_design(self)  # ids in range, nesting geometry: fail here, naming this table


@configclass
class PlatformConfig:
    deck_size: tuple[float, float] = param((1.2, 1.0), gt=0.0, doc="deck length (forward) and width [m]")
    deck_height: float = param(0.5, ge=0.0, le=5.0, doc="deck top above the ground [m]")
    body_reflectance: str = param("neutral3.5", choices=tuple(INKS), doc="vehicle body colour")
    body: str = param("box", choices=("box", "pickup"),
                      doc="vehicle body: 'box' (the deck on a box of its footprint) or 'pickup' (the deck is a "
                          "pickup's bed, a 1.2 m cab 0.9 m above the deck in front of it, casting its shadow on the "
                          "bed when the sun is low ahead; the touchdown model knows the deck only)")
    motion: _motion.MotionConfig = field(default_factory=_motion.MotionConfig)


@configclass
class ScenarioConfig:
    tag: TagConfig = field(default_factory=TagConfig)
    platform: PlatformConfig = field(default_factory=PlatformConfig)
    sun: SunConfig = field(default_factory=SunConfig)
    casters: tuple[CasterConfig, ...] = param((), doc="static shadow casters along the route")
    ground_reflectance: str = param("neutral3.5", choices=tuple(INKS), doc="ground surface (asphalt-like grey by default)")
    road: _road.RoadConfig = field(default_factory=_road.RoadConfig)
    quadrotor: _quad.QuadrotorConfig = field(default_factory=_quad.QuadrotorConfig)
    camera_mount: _quad.CameraMountConfig = field(default_factory=_quad.CameraMountConfig)
    approach: _approach.ApproachConfig = field(default_factory=_approach.ApproachConfig)
    duration: float = param(4.0, gt=0.0, le=3600.0, doc="length of the sequence [s] (the approach runs over it)")


def pad_design(tag: TagConfig) -> _tags.PadDesign:
    if tag.pad == "custom":
        return _tags.PadDesign(tuple(_tags.TagSpec(tag.family, i, s) for i, s in zip(tag.ids, tag.sizes)))
    return _tags.pad_preset(tag.pad)


@dataclass(frozen=True, eq=False)
class WorldState:
    """All poses at time ``t`` [s]: ``T_WP`` platform, ``T_WB`` quadrotor body, ``T_WC``
    camera (4, 4), ``T_WF`` tag centre (shared by all nested levels; axes of F),
    ``platform`` its two-wheel state, ``d_sun_W`` (3,) unit vector towards the sun."""

    t: float
    T_WP: np.ndarray
    T_WB: np.ndarray
    T_WC: np.ndarray
    T_WF: np.ndarray
    platform: _motion.PlatformState
    d_sun_W: np.ndarray
    sun_elevation_deg: float
    sun_azimuth_deg: float


def _T_WP(ps: _motion.PlatformState) -> np.ndarray:
    return frames.make_T(frames.rot_z(ps.theta), [ps.x, ps.y, 0.0])


def world_states(cfg: ScenarioConfig, times: np.ndarray) -> list[WorldState]:
    """World state at each of the sorted ``times`` (K,) [s]."""
    times = np.asarray(times, dtype=float)
    # Quadrotor acceleration by central differences over +-h for its attitude.
    h = 0.02
    all_t = np.sort(np.concatenate([times, times + h, times + 2 * h, np.maximum(times - h, 0.0)]))
    all_t = np.unique(all_t)
    plat_list = _motion.trajectory(cfg.platform.motion, all_t)

    def plat_at(t):
        i = int(np.argmin(np.abs(all_t - t)))
        if abs(all_t[i] - t) > 1e-9:  # pragma: no cover - all query times are in all_t
            raise AssertionError(f"no platform state at t={t}")
        return plat_list[i]

    el, az = sun_angles_deg(cfg.sun)
    d_sun = direction_to_sun_W(el, az)
    deck = cfg.platform.deck_height

    def p_WB(t):
        ps = plat_at(float(t))
        T_WP = _T_WP(ps)
        s = min(max(t / cfg.duration, 0.0), 1.0)
        off = _approach.offset_P(cfg.approach, s) + [0.0, 0.0, deck + TAG_LIFT]
        return frames.transform_points(T_WP, off), ps

    out = []
    for t in times:
        p, ps = p_WB(t)
        # Central second difference; before t = h a forward one (the trajectory
        # starts at rest relative to the platform, so the error is O(h)).
        t0 = t - h if t - h >= 0.0 else t
        a = (p_WB(t0 + 2 * h)[0] - 2 * p_WB(t0 + h)[0] + p_WB(t0)[0]) / (h * h)
        yaw = ps.theta + math.radians(cfg.approach.yaw_offset_deg)
        R_WB = _quad.attitude_from_acceleration(a, yaw)
        T_WB = frames.make_T(R_WB, p)
        T_WC = _quad.T_WC_from_body(T_WB, cfg.camera_mount)
        T_WP = _T_WP(ps)
        T_WF = T_WP @ frames.make_T(R_PF, [0.0, 0.0, deck + TAG_LIFT])
        out.append(WorldState(float(t), T_WP, T_WB, T_WC, T_WF, ps, d_sun, el, az))
    return out
