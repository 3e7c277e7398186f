"""The edge-fit corner measurement (eval/corners.py) on synthetic tags with exactly known
corners: area-sampled (8x8 sub-pixels per pixel) from the tag's cell pattern through the
camera's homography, so that the only blur is the pixel's footprint."""

from __future__ import annotations

import numpy as np
import pytest

from alight import frames
from alight.eval.corners import edge_fit_corners, radial_offsets
from alight.render.sensor import srgb_encode
from alight.scenes import tags as T

K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
SHAPE = (240, 320)
SPEC = T.TagSpec("tag36h11", 5, 0.15)
GROUND = 0.35          # linear reflectance around the printed tag (darker than its white margin)


def synthetic(T_CF: np.ndarray, ss: int = 8, dark: float = 0.04, light: float = 0.8):
    """(linear image (H, W) in [0, 1], true corners (4, 2) [px], tag_corners_F order)."""
    L, cells = T.total_size(SPEC), T.tag_cells(SPEC.family, SPEC.tag_id)
    d = L / cells.shape[0]
    H_inv = np.linalg.inv(K @ np.column_stack([T_CF[:3, 0], T_CF[:3, 1], T_CF[:3, 3]]))
    printed = frames.transform_points(T_CF, T.tag_corners_F(SPEC) * (L / SPEC.size)) @ K.T
    lo = np.clip(np.floor((printed[:, :2] / printed[:, 2:]).min(axis=0)).astype(int) - 2, 0, None)
    hi = np.minimum(np.ceil((printed[:, :2] / printed[:, 2:]).max(axis=0)).astype(int) + 3, SHAPE[::-1])
    h, w = hi[1] - lo[1], hi[0] - lo[0]              # only the printed tag's box is sampled
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    v, u = np.meshgrid(lo[1] + np.repeat(np.arange(h), ss) + np.tile(sub, h),
                       lo[0] + np.repeat(np.arange(w), ss) + np.tile(sub, w), indexing="ij")
    xyw = np.stack([u, v, np.ones_like(u)], axis=-1) @ H_inv.T
    x, y = xyw[..., 0] / xyw[..., 2], xyw[..., 1] / xyw[..., 2]
    col, row = np.floor((x + L / 2) / d).astype(int), np.floor((y + L / 2) / d).astype(int)
    inside = (col >= 0) & (col < cells.shape[1]) & (row >= 0) & (row < cells.shape[0])
    val = np.full(u.shape, GROUND)
    val[inside] = np.where(cells[row[inside], col[inside]] > 0, light, dark)
    img = np.full(SHAPE, GROUND)
    img[lo[1]:hi[1], lo[0]:hi[0]] = val.reshape(h, ss, w, ss).mean(axis=(1, 3))
    uv = frames.transform_points(T_CF, T.tag_corners_F(SPEC)) @ K.T
    return img, uv[:, :2] / uv[:, 2:]


def pose(rng) -> np.ndarray:
    R = frames.rot_x(rng.uniform(-0.5, 0.5)) @ frames.rot_y(rng.uniform(-0.5, 0.5)) @ frames.rot_z(
        rng.uniform(-np.pi, np.pi))
    return frames.make_T(R, [rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08), rng.uniform(0.9, 1.4)])


def test_edge_fit_recovers_the_true_corners_of_area_sampled_tags(rng):
    """20 random poses (tags of 25-55 px, tilted up to 29 deg), approximate corners up to
    0.7 px off: median within 0.02 px of the truth, every corner within 0.08 px, radial bias
    under 0.01 px (measured 0.002 median, 0.034 max; a profile window 0.025 px off centre,
    before, had left 0.02 px median and +0.015 px radial)."""
    err, rad = [], []
    for _ in range(20):
        img, truth = synthetic(pose(rng))
        approx = truth + rng.uniform(-0.5, 0.5, truth.shape)
        c = edge_fit_corners(img, approx, encoding="linear")
        assert c is not None
        err.extend(np.linalg.norm(c - truth, axis=1))
        rad.extend(radial_offsets(c, truth))
    assert np.median(err) < 0.02 and np.max(err) < 0.08, (np.median(err), np.max(err))
    assert abs(np.mean(rad)) < 0.01, np.mean(rad)


def test_edge_fit_decodes_srgb_codes_and_the_decoding_matters(rng):
    """On the 8-bit sRGB image of the same tags the fit (encoding="srgb") stays within 0.05 px
    median; reading the codes as if linear shrinks the dark square (the concave code moves the
    blurred edge into the dark side), by more than 0.1 px here: the decoding is not cosmetic."""
    err, rad_wrong = [], []
    for _ in range(10):
        img, truth = synthetic(pose(rng))
        codes = np.round(255.0 * srgb_encode(img)).astype(np.uint8)
        approx = truth + rng.uniform(-0.5, 0.5, truth.shape)
        c = edge_fit_corners(codes, approx)
        err.extend(np.linalg.norm(c - truth, axis=1))
        rad_wrong.extend(radial_offsets(edge_fit_corners(codes, approx, encoding="linear"), truth))
    assert np.median(err) < 0.05, np.median(err)
    assert np.mean(rad_wrong) < -0.1, np.mean(rad_wrong)


def test_edge_fit_is_none_where_a_side_is_out_of_frame_and_rejects_bad_input():
    img, truth = synthetic(frames.make_T(p=[0.0, 0.0, 1.2]))
    assert edge_fit_corners(img, truth, encoding="linear") is not None
    shift = np.array([truth[:, 0].min() + 2.0, 0.0])          # the left side falls outside the image
    assert edge_fit_corners(img[:, int(shift[0]):], truth - shift, encoding="linear") is None
    assert edge_fit_corners(img, truth, family="tagCustom48h12", encoding="linear") is None
    with pytest.raises(ValueError, match="2-D gray"):
        edge_fit_corners(np.dstack([img] * 3), truth)
    with pytest.raises(ValueError, match="encoding"):
        edge_fit_corners(img, truth, encoding="gamma")
