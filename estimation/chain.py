"""Measurement chain: tag position from the detector's camera frame to the world frame.

Choi, Brown, Waslander, "Autonomous Quadrotor Landing on a Moving Platform in
Outdoor Environments", eqs. 11-13: the detector's tag pose ``T_CF`` (tag F in the
OpenCV camera C) is carried hop by hop, one pure function per hop::

    p_CF --(R_GC, p_GC)--> p_G --(gimbal angles, p_BPG)--> p_BP --(yaw, p_WB)--> p_W

Frames (see ``alight.frames`` for the glossary):

* C  camera, OpenCV: x right, y down, z forward (along the optical axis).
* G  gimbal: the camera-carrying link of the gimbal. At zero joint angles its axes
  coincide with BP's (x forward, y left, z up); its origin is the gimbal pivot.
  The camera is fixed in G: rotation ``R_GC`` and optical centre ``p_GC`` [m].
* BP body-planar: origin at the quadrotor body origin (that of B), x axis along
  the horizontal projection of the body's x axis (the body's yaw), z up (gravity
  aligned). B without its roll and pitch.
* W  world, ENU.

The gimbal is a 2-axis roll/pitch stabilised gimbal. Its IMU holds the camera
relative to gravity, so its angles are reported relative to BP, not to the tilting
body::

    R_BPG = Rx(roll) @ Ry(pitch)       (roll about BP x, then pitch about the rolled y)

Right-hand rules on FLU axes: with the default down-looking camera a positive
``roll`` swings the view to the left (+y_BP) and a positive ``pitch`` swings it
backwards (-x_BP); for a forward-looking camera positive pitch looks down (nose
down), as for an FLU body.

Approximation (as in the paper): the pivot position ``p_BPG`` is taken fixed in BP.
Physically it is fixed in B, so a body tilt ``a`` moves it by at most
``|p_BG| * a`` (5 cm offset, 10 deg tilt: 9 mm), below the detector's noise.

Every function rejects non-finite or wrongly shaped input with a ValueError that
names the argument and the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..frames import R_to_rpy, is_rotation, make_T, rot_x, rot_y, rot_z

__all__ = [
    "R_GC_DOWN",
    "GimbalMount",
    "GimbalAngles",
    "R_BPG_from_angles",
    "body_planar_yaw",
    "p_G_from_camera",
    "p_BP_from_gimbal",
    "p_W_from_body_planar",
    "tag_position_W",
    "T_WBP_from",
    "T_BPG_from",
    "T_GC_from",
    "T_WC_from",
]


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# Default camera mounting: optical axis straight down (z_C = -z_G), image up (-y_C)
# along body forward (+x_G), hence image right (+x_C) = body right (-y_G).
# Columns are C's axes expressed in G:  x_C = -y_G,  y_C = -x_G,  z_C = -z_G.
#   Hand check: a tag 1 m forward, 2 m left and 10 m below the camera is at
#   p_G = (1, 2, -10); in C it is x = -2 (left of centre), y = -1 (above centre,
#   i.e. forward), z = 10 (in front): R_GC @ (-2, -1, 10) = (1, 2, -10).
from ..scenes.quadrotor import R_GC_DOWN  # noqa: E402 - one definition of the down-looking camera mount


def _finite_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape``, or ValueError naming ``name`` and why."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a numeric array ({e})") from e
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}: non-finite value {a[idx]!r} at index {idx}")
    return a


def _finite_float(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a number ({e})") from e
    if not math.isfinite(v):
        raise ValueError(f"{name}: non-finite value {v!r}")
    return v


@dataclass(frozen=True, eq=False)
class GimbalMount:
    """Fixed geometry of the camera on the gimbal and of the gimbal on the body.

    R_GC  (3, 3): rotation of camera C in gimbal frame G (columns: C's axes in G).
    p_GC  (3,)  : camera optical centre in G [m] (the paper's t_c).
    p_BPG (3,)  : gimbal pivot (origin of G) in BP [m], taken fixed (module doc).

    Defaults: :data:`R_GC_DOWN` (looking straight down, image up = body forward)
    and zero offsets; set the offsets to the airframe's measured values.
    Arrays are stored read-only.
    """

    R_GC: np.ndarray = field(default_factory=lambda: R_GC_DOWN)
    p_GC: np.ndarray = field(default_factory=lambda: np.zeros(3))
    p_BPG: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        R = _finite_array("GimbalMount.R_GC", self.R_GC, (3, 3))
        if not is_rotation(R, tol=1e-6):
            raise ValueError("GimbalMount.R_GC: not a rotation (needs R^T R = I and det = +1 within 1e-6)")
        object.__setattr__(self, "R_GC", _read_only(R))
        object.__setattr__(self, "p_GC", _read_only(_finite_array("GimbalMount.p_GC", self.p_GC, (3,))))
        object.__setattr__(self, "p_BPG", _read_only(_finite_array("GimbalMount.p_BPG", self.p_BPG, (3,))))


@dataclass(frozen=True)
class GimbalAngles:
    """Gimbal joint angles [rad] relative to BP: ``R_BPG = Rx(roll) @ Ry(pitch)``."""

    roll: float = 0.0
    pitch: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "roll", _finite_float("GimbalAngles.roll", self.roll))
        object.__setattr__(self, "pitch", _finite_float("GimbalAngles.pitch", self.pitch))


def R_BPG_from_angles(angles: GimbalAngles) -> np.ndarray:
    """Rotation (3, 3) of gimbal frame G in BP for the given joint angles [rad]."""
    return rot_x(angles.roll) @ rot_y(angles.pitch)


def body_planar_yaw(R_WB: np.ndarray) -> float:
    """Yaw [rad] of BP in W: heading of the body x axis projected on the horizontal.

    ``R_WB`` (3, 3) is the body attitude in W (ENU). This is the Z-Y-X Euler yaw,
    so ``R_WBP = Rz(yaw)``.
    """
    R = _finite_array("R_WB", R_WB, (3, 3))
    if not is_rotation(R, tol=1e-6):
        raise ValueError("R_WB: not a rotation (needs R^T R = I and det = +1 within 1e-6)")
    return R_to_rpy(R)[2]


def p_G_from_camera(T_CF: np.ndarray, mount: GimbalMount) -> np.ndarray:
    """Tag origin in the gimbal frame: ``p_G = R_GC @ p_CF + p_GC`` (paper eq. 11).

    T_CF (4, 4): tag pose in camera frame C (OpenCV axes) from the detector; only
    its translation ``p_CF`` [m] is used. Returns ``p_GF_G`` (3,) [m].
    Rejects a tag at or behind the image plane (z_C <= 0): no camera sees it.
    """
    T = _finite_array("T_CF", T_CF, (4, 4))
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=1e-9):
        raise ValueError(f"T_CF: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    p_CF = T[:3, 3]
    if p_CF[2] <= 0.0:
        raise ValueError(f"T_CF: tag is not in front of the camera (z_C = {p_CF[2]!r} m <= 0)")
    return mount.R_GC @ p_CF + mount.p_GC


def p_BP_from_gimbal(p_G: np.ndarray, angles: GimbalAngles, mount: GimbalMount) -> np.ndarray:
    """Tag origin in body-planar frame: ``p_BP = R_BPG(angles) @ p_G + p_BPG`` (eq. 12).

    p_G (3,) [m] in G; ``angles`` relative to BP. Returns ``p_BPF_BP`` (3,) [m].
    """
    p = _finite_array("p_G", p_G, (3,))
    return R_BPG_from_angles(angles) @ p + mount.p_BPG


def p_W_from_body_planar(p_BP: np.ndarray, p_WB: np.ndarray, yaw: float) -> np.ndarray:
    """Tag origin in the world: ``p_W = Rz(yaw) @ p_BP + p_WB`` (eq. 13).

    p_BP (3,) [m] in BP; p_WB (3,) [m] quadrotor body origin in W (ENU), which is
    also BP's origin; yaw [rad] of the body (see :func:`body_planar_yaw`).
    Returns ``p_WF`` (3,) [m].
    """
    p = _finite_array("p_BP", p_BP, (3,))
    o = _finite_array("p_WB", p_WB, (3,))
    return rot_z(_finite_float("yaw", yaw)) @ p + o


def tag_position_W(T_CF: np.ndarray, mount: GimbalMount, angles: GimbalAngles,
                   p_WB: np.ndarray, yaw: float) -> np.ndarray:
    """The whole chain C -> G -> BP -> W for the tag origin; returns ``p_WF`` (3,) [m]."""
    p_G = p_G_from_camera(T_CF, mount)
    p_BP = p_BP_from_gimbal(p_G, angles, mount)
    return p_W_from_body_planar(p_BP, p_WB, yaw)


def T_GC_from(mount: GimbalMount) -> np.ndarray:
    """Camera pose in G (4, 4)."""
    return make_T(mount.R_GC, mount.p_GC)


def T_BPG_from(angles: GimbalAngles, mount: GimbalMount) -> np.ndarray:
    """Gimbal pose in BP (4, 4)."""
    return make_T(R_BPG_from_angles(angles), mount.p_BPG)


def T_WBP_from(p_WB: np.ndarray, yaw: float) -> np.ndarray:
    """Body-planar pose in W (4, 4): origin p_WB (3,) [m], rotation Rz(yaw)."""
    return make_T(rot_z(_finite_float("yaw", yaw)), _finite_array("p_WB", p_WB, (3,)))


def T_WC_from(mount: GimbalMount, angles: GimbalAngles, p_WB: np.ndarray, yaw: float) -> np.ndarray:
    """Camera pose in W (4, 4): ``T_WC = T_WBP @ T_BPG @ T_GC``.

    ``T_WC @ T_CF`` is the tag pose in W, consistent with :func:`tag_position_W`
    (useful to simulate detections: ``T_CF = T_inv(T_WC) @ T_WF``).
    """
    return T_WBP_from(p_WB, yaw) @ T_BPG_from(angles, mount) @ T_GC_from(mount)
