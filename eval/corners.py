"""An independent corner measurement for checking rendered ground truth: edge fits.

A corner detector's own estimate is a poor judge of a renderer's sub-pixel accuracy:
OpenCV's ``cornerSubPix`` (aruco's ``CORNER_REFINE_SUBPIX``) solves for the point where
the image gradient is orthogonal to the lines to its neighbours, which is exact at a
chessboard's saddle but pulls an L-shaped corner of a dark square into the square
(~0.3 px per axis on these renders, ~0.4 px in all, even at 256 spp; the mean over the
four corners cancels). :func:`edge_fit_corners` measures a tag's corners as a surveyor
would, from the four straight edges, with no corner model at all:

1. From approximate corners (a detector's, good to ~1 px), each side of the detected
   square is sampled by profiles along its outward normal every 0.5 px, away from the
   corners (``corner_clear_cells``), half a cell deep on either side: from the centre of
   the dark border ring inside to the centre of the white margin ring outside
   (normal-border families), both as far from the next edge.
2. The image is decoded to LINEAR intensity first (``encoding``): a blurred step is
   point-symmetric about the edge in linear light only (sRGB's concave code moves it into
   the dark side). The dark and light levels are the side's MEANS at the profiles' ends
   (like the integral: a render's grain is skewed, and medians read the square up to
   0.2 px small at 2 spp), and each profile's edge point is where a sharp step between them has the
   profile's integral (:func:`_area_edges`): the 50% crossing of the bilinear
   interpolant was measured 0.1-0.15 px off, in or out with the pixel phase, on
   near-axis-aligned renders (every side at the same phase); the integral is phase-free.
3. A total-least-squares line through each side's points (points beyond 3 robust sigmas
   dropped, once); the corners are the intersections of consecutive lines, and the whole
   fit is repeated from them (``iterations``) so that the normals follow the fitted sides.

Exact for a straight edge under any symmetric blur (pixel footprint, reconstruction
filter, defocus) narrower than half a cell, with flat levels on either side; lens distortion bends the sides, so use it on pinhole
images (the ideal camera). On synthetic anti-aliased tags with known corners:
tests/eval/test_corners.py.
"""

from __future__ import annotations

import numpy as np

from ..render.sensor import srgb_decode
from ..scenes.tags import family_layout

__all__ = ["edge_fit_corners", "edge_points", "radial_offsets"]


def _linear(gray: np.ndarray, encoding: str) -> np.ndarray:
    g = np.asarray(gray)
    if g.ndim != 2:
        raise ValueError(f"edge_fit_corners: expected a 2-D gray image, got shape {g.shape}")
    if encoding == "srgb":
        return srgb_decode(g).astype(np.float64)
    if encoding == "linear":
        return g.astype(np.float64)
    raise ValueError(f"edge_fit_corners: encoding must be 'srgb' or 'linear', got {encoding!r}")


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Values at pixel-centre coordinates (u right, v down; pixel (i, j) at u = j, v = i);
    NaN outside the image."""
    h, w = img.shape
    inside = (u >= 0) & (v >= 0) & (u <= w - 1) & (v <= h - 1)
    uc, vc = np.clip(u, 0, w - 1.000001), np.clip(v, 0, h - 1.000001)
    j, i = np.floor(uc).astype(int), np.floor(vc).astype(int)
    a, b = uc - j, vc - i
    out = ((1 - a) * (1 - b) * img[i, j] + a * (1 - b) * img[i, j + 1]
           + (1 - a) * b * img[i + 1, j] + a * b * img[i + 1, j + 1])
    return np.where(inside, out, np.nan)


def _area_edges(prof: np.ndarray, offs: np.ndarray, dark: float, light: float) -> np.ndarray:
    """(N,) [px] edge offset of each profile (N, M) sampled at ``offs`` (M,) [px] (uniform,
    symmetric about 0: a window off centre biases every edge by its shift; dark side
    negative): the step from ``dark`` to ``light`` with the same integral over the profile.

    A step at e has integral D (e + h) + L (h - e) over [-h, h], so e = (h (D + L) - I) /
    (L - D). Unlike the 50% crossing of an interpolant, the integral does not depend on
    where the pixel centres fall under the edge (the blurred step is band-limited: the
    samples' trapezoid sum is its integral)."""
    h = 0.5 * (offs[-1] - offs[0])
    step = offs[1] - offs[0]                              # uniform: the trapezoid rule
    integral = step * (prof.sum(axis=1) - 0.5 * (prof[:, 0] + prof[:, -1]))
    return (h * (dark + light) - integral) / (light - dark)


def edge_points(lin: np.ndarray, p0: np.ndarray, p1: np.ndarray, inside: np.ndarray, cell_px: float,
                corner_clear_cells: float = 1.0, profile_half_cells: float = 0.5,
                step_px: float = 0.05) -> np.ndarray:
    """(N, 2) [px] sub-pixel points of the dark-to-light edge between approximate corners
    ``p0``, ``p1`` (2,) [px], the dark side being the one towards ``inside`` (2,) [px]
    (the square's centre), in a LINEAR image ``lin`` (H, W). Empty where it finds none."""
    d = p1 - p0
    length = float(np.hypot(*d))
    d = d / length
    n = np.array([-d[1], d[0]])
    if np.dot(n, inside - 0.5 * (p0 + p1)) > 0:
        n = -n                                            # n points out of the square
    clear = max(corner_clear_cells * cell_px, 3.0)
    if length < 2.0 * clear + 2.0:
        return np.empty((0, 2))
    s = np.arange(clear, length - clear + 1e-9, 0.5)
    h = profile_half_cells * cell_px
    n_half = max(int(round(h / step_px)), 2)
    offs = np.linspace(-n_half * step_px, n_half * step_px, 2 * n_half + 1)   # symmetric about the edge
    base = p0[None, :] + s[:, None] * d[None, :]
    pts = base[:, None, :] + offs[None, :, None] * n[None, None, :]
    prof = _bilinear(lin, pts[..., 0], pts[..., 1])
    good = np.all(np.isfinite(prof), axis=1)
    prof, base = prof[good], base[good]
    if prof.shape[0] < 5:
        return np.empty((0, 2))
    # means, not medians: the integral is a mean, and a render's grain is skewed (with median
    # levels raw 2-spp renders read the square 0.06-0.2 px small)
    dark, light = float(np.mean(prof[:, 0])), float(np.mean(prof[:, -1]))
    if not light > dark:
        return np.empty((0, 2))
    e = _area_edges(prof, offs, dark, light)
    ok = np.abs(e) < h
    return base[ok] + e[ok, None] * n[None, :]


def _fit_line(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Total least squares: (point on the line, unit normal), one 3-sigma (MAD) rejection."""
    for _ in range(2):
        if pts.shape[0] < 5:
            return None
        c = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
        normal = vt[1]
        r = (pts - c) @ normal
        sigma = 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-9
        keep = np.abs(r) <= 3.0 * sigma
        if keep.all():
            break
        pts = pts[keep]
    return c, normal


def _intersect(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:
    A = np.vstack([a[1], b[1]])
    if abs(np.linalg.det(A)) < 1e-6:
        return None
    return np.linalg.solve(A, [a[1] @ a[0], b[1] @ b[0]])


def edge_fit_corners(gray: np.ndarray, corners_px: np.ndarray, family: str = "tag36h11",
                     encoding: str = "srgb", iterations: int = 2) -> np.ndarray | None:
    """(4, 2) [px] corners of a tag's detected square from line fits to its four sides
    (module doc), in the order of ``corners_px`` (4, 2) [px] (approximate corners around
    the square, e.g. a detection's ``corners_px``, tag_corners_F order), pixel-centre
    convention. ``gray`` (H, W): 8-bit sRGB codes (``encoding="srgb"``, what a camera
    delivers) or linear intensities (``"linear"``). None where a side yields too few
    points (occluded, out of frame, a reversed-border family: its square is light)."""
    lay = family_layout(family)
    if lay.reversed_border:
        return None
    lin = _linear(gray, encoding)
    c = np.asarray(corners_px, dtype=float).reshape(4, 2)
    for _ in range(max(1, iterations)):
        centre = c.mean(axis=0)
        cell = np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)) / lay.width_at_border
        lines = []
        for k in range(4):
            pts = edge_points(lin, c[k], c[(k + 1) % 4], centre, cell)
            line = _fit_line(pts)
            if line is None:
                return None
            lines.append(line)
        new = [_intersect(lines[k - 1], lines[k]) for k in range(4)]
        if any(p is None for p in new):
            return None
        c = np.array(new)
    return c


def radial_offsets(corners_px: np.ndarray, truth_px: np.ndarray) -> np.ndarray:
    """(4,) [px] each corner's offset from the true one along the true square's outward
    diagonal (+ outwards): a square that grows or shrinks, which a mean of the offset
    vectors cancels."""
    out = truth_px - truth_px.mean(axis=0)
    return np.sum((corners_px - truth_px) * out / np.linalg.norm(out, axis=1)[:, None], axis=1)
