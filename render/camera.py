"""Pinhole camera: intrinsics from resolution and field of view, projection, and the
single conversion between the OpenCV camera frame C and Mitsuba's sensor frame M.

Pixel convention (used by every file alight writes): OpenCV's. Integer pixel
coordinates are pixel *centres*; the image's top-left corner is at (-0.5, -0.5). With
a centred principal point ``cx = W/2 - 0.5``, ``cy = H/2 - 0.5``. Mitsuba's film puts
pixel i over [i, i+1), so its continuous coordinate is ours + 0.5; its perspective
sensor's optical axis meets the film centre, which is exactly this cx, cy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import param

# R_CM: Mitsuba's sensor axes (x left, y up, z forward) expressed in OpenCV's camera
# frame (x right, y down, z forward). The only place the two conventions meet.
R_CM = np.diag([-1.0, -1.0, 1.0])
R_CM.flags.writeable = False  # a shared constant


@dataclass(frozen=True)
class CameraConfig:
    width_px: int = param(640, ge=8, le=8192, doc="image width [px]")
    height_px: int = param(480, ge=8, le=8192, doc="image height [px]")
    fov_deg: float = param(90.0, gt=0.0, lt=180.0, doc="horizontal field of view [deg]")


def intrinsics(cam: CameraConfig) -> np.ndarray:
    """3x3 K (OpenCV convention, square pixels, centred principal point)."""
    fx = (cam.width_px / 2.0) / math.tan(math.radians(cam.fov_deg) / 2.0)
    return np.array([[fx, 0.0, cam.width_px / 2.0 - 0.5], [0.0, fx, cam.height_px / 2.0 - 0.5], [0.0, 0.0, 1.0]])


def T_WM_from_T_WC(T_WC: np.ndarray) -> np.ndarray:
    """Mitsuba sensor ``to_world`` (4, 4) from the OpenCV camera pose ``T_WC``."""
    T = np.array(T_WC, dtype=float)
    T[:3, :3] = T[:3, :3] @ R_CM
    return T


def project(K: np.ndarray, p_C: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) of camera-frame points ``p_C`` (..., 3) [m] (z > 0)."""
    p = np.asarray(p_C, dtype=float)
    uv = p[..., :2] / p[..., 2:3]
    return uv @ K[:2, :2].T + K[:2, 2]
