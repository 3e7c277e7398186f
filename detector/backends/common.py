"""What the two detector backends share: input checks, settings handling and the pose step.

Used by :mod:`.apriltag3` and :mod:`.aruco` only (the package re-exports
:func:`pose_T_CF`, the public PnP helper). Plain numpy; OpenCV is imported only when a
pose is solved.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from alight.scenes.tags import square_corners_F

__all__ = ["resolve_settings", "check_families", "as_gray_u8", "check_K", "check_tag_sizes", "check_inputs",
           "pose_for", "pose_T_CF"]


def resolve_settings(settings, cls, overrides: dict):
    """A backend's settings: ``cls()`` by default, type-checked, with field ``overrides``."""
    settings = cls() if settings is None else settings
    if not isinstance(settings, cls):
        raise ValueError(f"settings must be an {cls.__name__}, got {type(settings).__name__}")
    return dataclasses.replace(settings, **overrides) if overrides else settings


def check_families(fams, allowed, why: str) -> None:
    """Validate a settings' ``families`` tuple against ``allowed`` (ValueError naming the field)."""
    if isinstance(fams, str) or not isinstance(fams, tuple) or not fams:
        raise ValueError(f"families must be a non-empty tuple of family names, got {fams!r}")
    for f in fams:
        if f not in allowed:
            raise ValueError(f"families: {why.format(f=f)} (allowed: {', '.join(allowed)})")
    if len(set(fams)) != len(fams):
        raise ValueError(f"families lists a family twice: {fams!r}")


def as_gray_u8(gray) -> np.ndarray:
    """Validate an image and return it as a C-contiguous (H, W) uint8 array.

    Accepts (H, W) or (H, W, 1) arrays of dtype uint8 (used as is) or floating point
    with every value in [0, 1] (scaled by 255 and rounded). Everything else raises a
    ValueError that names the problem: empty images, colour images, other dtypes
    (uint16, int, bool), NaN/Inf, floats outside [0, 1].
    """
    if not isinstance(gray, np.ndarray):
        try:
            gray = np.asarray(gray)
        except Exception as e:  # ragged lists and other non-arrays
            raise ValueError(f"gray is not an image array: {e}") from e
    a = gray
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        hint = ""
        if a.ndim == 3 and a.shape[2] in (3, 4):
            hint = " (a colour image: convert to grey first, e.g. cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))"
        raise ValueError(f"gray must be a single-channel (H, W) image, got shape {a.shape}{hint}")
    if a.size == 0:
        raise ValueError(f"gray is empty (shape {a.shape})")
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if a.dtype.kind == "f":
        a = a.astype(np.float64, copy=False)
        finite = np.isfinite(a)
        if not finite.all():
            raise ValueError(f"gray contains {int((~finite).sum())} NaN/Inf pixel(s)")
        lo, hi = float(a.min()), float(a.max())
        if lo < 0.0 or hi > 1.0:
            raise ValueError(f"a float gray image must lie in [0, 1], got values in [{lo:g}, {hi:g}]")
        return np.ascontiguousarray(np.rint(a * 255.0).astype(np.uint8))
    raise ValueError(f"gray must be uint8 (or float in [0, 1]), got dtype {a.dtype}")


def check_K(K) -> np.ndarray | None:
    """Validate pinhole intrinsics (3, 3) [px]; None passes through."""
    if K is None:
        return None
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be a (3, 3) camera matrix, got shape {K.shape}")
    if not np.isfinite(K).all():
        raise ValueError("K contains NaN/Inf")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f"K must have fx > 0 and fy > 0, got fx={K[0, 0]:g}, fy={K[1, 1]:g}")
    if not np.allclose(K[2], (0.0, 0.0, 1.0)):
        raise ValueError(f"K's last row must be (0, 0, 1), got {K[2].tolist()}")
    return K


def check_tag_sizes(tag_sizes):
    """Validate ``tag_sizes`` (see :data:`alight.detector.types.TagSizes`)."""
    if tag_sizes is None:
        return None
    if isinstance(tag_sizes, Mapping):
        out = {}
        for key, s in tag_sizes.items():
            if not (isinstance(key, tuple) and len(key) == 2):
                raise ValueError(f"tag_sizes keys must be (family, tag_id) tuples, got {key!r}")
            s = float(s)
            if not (math.isfinite(s) and s > 0):
                raise ValueError(f"tag_sizes[{key!r}] must be a finite size > 0 [m], got {s!r}")
            out[(str(key[0]), int(key[1]))] = s
        return out
    if isinstance(tag_sizes, bool):
        raise ValueError(f"tag_sizes must be a size [m], a mapping or None, got {tag_sizes!r}")
    try:
        s = float(tag_sizes)
    except (TypeError, ValueError) as e:
        raise ValueError(f"tag_sizes must be a size [m], a mapping or None, got {tag_sizes!r}") from e
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"tag_sizes must be a finite size > 0 [m], got {s!r}")
    return s


def check_inputs(gray, K, tag_sizes) -> tuple[np.ndarray, np.ndarray | None, float | dict | None]:
    """A ``detect`` call's arguments, checked: (:func:`as_gray_u8` (H, W) uint8 image,
    :func:`check_K` (3, 3) or None, :func:`check_tag_sizes`)."""
    return as_gray_u8(gray), check_K(K), check_tag_sizes(tag_sizes)


def _size_for(tag_sizes, family: str, tag_id: int) -> float | None:
    """Size [m] of tag (``family``, ``tag_id``) in checked ``tag_sizes``; None when unknown."""
    if tag_sizes is None:
        return None
    if isinstance(tag_sizes, dict):
        return tag_sizes.get((family, tag_id))
    return tag_sizes


def pose_for(corners_px: np.ndarray, K: np.ndarray | None, tag_sizes, family: str,
             tag_id: int) -> np.ndarray | None:
    """``T_CF`` (4, 4) of a detected tag, or None without ``K`` (3, 3), without its size in
    checked ``tag_sizes`` or when :func:`pose_T_CF` fails. ``corners_px`` (4, 2) as there."""
    size = _size_for(tag_sizes, family, tag_id)
    if K is None or size is None:
        return None
    return pose_T_CF(corners_px, size, K)


def pose_T_CF(corners_px: np.ndarray, size: float, K: np.ndarray) -> np.ndarray | None:
    """Pose (4, 4) of the tag frame F in the camera frame from its 4 corners.

    ``corners_px`` (4, 2) [px] in :func:`alight.scenes.tags.tag_corners_F` order,
    which is exactly the point order ``cv2.SOLVEPNP_IPPE_SQUARE`` requires (then refined
    by Levenberg-Marquardt to the least-squares pose);
    ``size`` [m]; ``K`` (3, 3). None when OpenCV fails or the tag lands behind the
    camera.
    """
    import cv2

    obj = square_corners_F(size)
    try:
        ok, rvec, tvec = cv2.solvePnP(obj, np.asarray(corners_px, np.float64).reshape(4, 1, 2), K, None,
                                      flags=cv2.SOLVEPNP_IPPE_SQUARE)
    except cv2.error:
        return None
    if not ok or not (np.isfinite(rvec).all() and np.isfinite(tvec).all()) or tvec[2, 0] <= 0:
        return None
    # IPPE is a closed form through the homography, ~20-25% noisier than the pose that
    # minimises the reprojection error (measured: 3000 noisy solves, tests/estimation/
    # test_measurement.py); a few Levenberg-Marquardt steps from it reach that pose, whose
    # first-order covariance estimation.measurement.pnp_covariance_C gives.
    try:
        rvec, tvec = cv2.solvePnPRefineLM(obj, np.asarray(corners_px, np.float64).reshape(4, 1, 2), K, None,
                                          rvec, tvec)
    except cv2.error:
        return None
    if not (np.isfinite(rvec).all() and np.isfinite(tvec).all()) or tvec[2, 0] <= 0:
        return None
    R, _ = cv2.Rodrigues(rvec)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tvec[:, 0]
    return T
