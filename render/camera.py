"""Pinhole camera and lens: intrinsics from resolution and field of view, projection,
OpenCV's radial-tangential distortion and vignetting, and the single conversion between
the OpenCV camera frame C and Mitsuba's sensor frame M.

Pixel convention (used by every file alight writes): OpenCV's. Integer pixel
coordinates are pixel *centres*; the image's top-left corner is at (-0.5, -0.5). With
a centred principal point ``cx = W/2 - 0.5``, ``cy = H/2 - 0.5``. Mitsuba's film puts
pixel i over [i, i+1), so its continuous coordinate is ours + 0.5; its perspective
sensor's optical axis meets the film centre, which is exactly this cx, cy.

Lens (``Lens``): Mitsuba renders an ideal pinhole image; distortion is applied after
rendering with OpenCV's model (``k1, k2, p1, p2, k3``), so a delivered pixel at
distorted position ``u_d`` shows the pinhole image at ``u = undistort(u_d)``. Barrel
distortion (k1 < 0) pulls scene points from outside the pinhole image's frame into the
delivered one, so the pinhole image is rendered with a margin (same focal length, the
principal point moved by the margin) that covers every delivered pixel's preimage, then
resampled bilinearly. Vignetting multiplies by ``1 - v (1 - cos^4 theta)``, theta the
field angle of the (undistorted) ray: ``v = 1`` is the natural cos^4 fall-off of a thin
lens (Mitsuba's perspective sensor measures radiance, so it has none of its own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import configclass, param
from .sensor import SensorConfig
from .spectral import CAMERA_NAMES, DEFAULT_CAMERA

# R_CM: Mitsuba's sensor axes (x left, y up, z forward) expressed in OpenCV's camera
# frame (x right, y down, z forward). The only place the two conventions meet.
R_CM = np.diag([-1.0, -1.0, 1.0])
R_CM.flags.writeable = False  # a shared constant


@configclass
class CameraConfig:
    width_px: int = param(640, ge=8, le=8192, doc="image width [px]")
    height_px: int = param(480, ge=8, le=8192, doc="image height [px]")
    fov_deg: float = param(90.0, gt=0.0, lt=180.0, doc="horizontal field of view [deg]")
    model: str = param("rgb", choices=("rgb", "spectral"),
                       doc="'rgb': Mitsuba's RGB variant, no channel sensitivities (the ideal camera); "
                           "'spectral': Mitsuba's spectral variant, each channel integrates the spectrum "
                           "against camera.sensitivities")
    sensitivities: str = param(DEFAULT_CAMERA, choices=CAMERA_NAMES,
                               doc="spectral camera's channel curves: measured 'nikon-d5100' or "
                                   "'sigma-sd-merrill' (colour-science, NPL), or idealised 'narrowband'")
    narrowband_peaks_nm: tuple[float, float, float] = param(
        (610.0, 540.0, 470.0), gt=300.0, lt=900.0,
        doc="'narrowband' camera: Gaussian peaks R, G, B [nm] (Maddern et al.'s controlled case)")
    narrowband_fwhm_nm: float = param(20.0, gt=0.0, le=200.0, doc="'narrowband' camera: Gaussian FWHM [nm]")
    distortion: tuple[float, float, float, float, float] = param(
        (0.0, 0.0, 0.0, 0.0, 0.0), ge=-2.0, le=2.0,
        doc="OpenCV radial-tangential distortion (k1, k2, p1, p2, k3) applied after rendering; zeros = none")
    vignetting: float = param(0.0, ge=0.0, le=1.0, doc="vignetting strength: 1 - v (1 - cos^4 theta); 0 = none, 1 = natural cos^4")
    motion_blur_subframes: int = param(0, ge=0, le=64,
                                       doc="motion blur: average this many sub-frame renders spread over the "
                                           "exposure time (0 = off; costs that many renders per frame)")
    row_readout_s: float = param(0.0, ge=0.0, le=1e-3,
                                 doc="rolling shutter: time between the captures of consecutive rows [s] "
                                     "(0 = global shutter; e.g. 30 ms over 480 rows = 6.25e-5): render/shutter.py")
    rolling_shutter_bands: int = param(16, ge=1, le=8192,
                                       doc="rolling shutter: bands of rows rendered each at its own capture time "
                                           "(a row's image time is off by at most (rows per band - 1) / 2 row "
                                           "readouts; height_px = every row; costs one render call per band)")
    sensor: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self):
        if self.row_readout_s > 0.0 and self.rolling_shutter_bands > self.height_px:
            raise ValueError(f"rolling_shutter_bands {self.rolling_shutter_bands} > height_px {self.height_px}: "
                             "at most one band per row")
        if self.model == "spectral" and self.sensitivities == "narrowband":
            r, g, b = self.narrowband_peaks_nm
            if not r > g > b:
                raise ValueError(f"narrowband_peaks_nm (R, G, B) must satisfy R > G > B, got {self.narrowband_peaks_nm}")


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


# ---------------------------------------------------------------- lens
def distort_normalized(xy: np.ndarray, dist) -> np.ndarray:
    """OpenCV's radial-tangential model on normalised image coordinates (..., 2)."""
    k1, k2, p1, p2, k3 = (float(c) for c in dist)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def distort_points(K: np.ndarray, dist, uv: np.ndarray) -> np.ndarray:
    """Distorted pixel positions (..., 2) of ideal pinhole pixel positions ``uv`` (..., 2)
    (the forward model, as ``cv2.projectPoints`` applies it)."""
    uv = np.asarray(uv, dtype=float)
    f, c = np.array([K[0, 0], K[1, 1]]), K[:2, 2]
    return distort_normalized((uv - c) / f, dist) * f + c


def undistort_points(K: np.ndarray, dist, uv_d: np.ndarray) -> np.ndarray:
    """Ideal pinhole pixel positions (..., 2) of distorted pixel positions ``uv_d`` (..., 2):
    ``cv2.undistortPoints`` iterated to convergence (its default 5 iterations leave
    ~0.1 px at the corners of a k1 = -0.3 lens)."""
    import cv2

    uv_d = np.asarray(uv_d, dtype=np.float64)
    shape = uv_d.shape
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    out = cv2.undistortPoints(uv_d.reshape(-1, 1, 2), np.asarray(K, np.float64), np.asarray(dist, np.float64),
                              P=np.asarray(K, np.float64), criteria=crit)
    return out.reshape(shape)


@dataclass(frozen=True, eq=False)
class Lens:
    """Distortion and vignetting of one camera; ``render_size`` and ``render_K`` are the
    pinhole image Mitsuba renders (larger than the delivered one when barrel distortion
    needs a margin). ``map_x``, ``map_y`` (H, W) float32: where each delivered pixel
    samples the pinhole render; ``gain`` (H, W) float32 vignetting or None."""

    K: np.ndarray
    dist: tuple[float, float, float, float, float]
    size: tuple[int, int]
    render_size: tuple[int, int]
    margin_px: tuple[int, int]
    map_x: np.ndarray | None
    map_y: np.ndarray | None
    gain: np.ndarray | None
    valid_box_px: tuple[float, float, float, float]  # pinhole-image box (x0, y0, x1, y1) that reaches the image

    @property
    def distorts(self) -> bool:
        return self.map_x is not None

    @property
    def render_K(self) -> np.ndarray:
        Kr = np.array(self.K, dtype=float)
        Kr[0, 2] += self.margin_px[0]
        Kr[1, 2] += self.margin_px[1]
        return Kr

    def render_fov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.render_size[0] / 2.0) / self.K[0, 0]))

    def apply(self, pinhole: np.ndarray, rows: tuple[int, int] | None = None) -> np.ndarray:
        """Delivered-geometry linear image (H, W, C) float32 from the pinhole render
        (Hr, Wr, C): distortion by bilinear resampling, then vignetting. ``rows`` (a, b):
        only delivered rows [a, b) (a rolling-shutter band), (b - a, W, C)."""
        import cv2

        a, b = rows if rows is not None else (0, self.size[1])
        img = np.ascontiguousarray(pinhole, dtype=np.float32)
        if self.distorts:
            img = cv2.remap(img, self.map_x[a:b], self.map_y[a:b], interpolation=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)
            if img.ndim == 2:  # pragma: no cover - single-channel callers
                img = img[..., None]
        elif rows is not None:
            img = img[a:b]
        if self.gain is not None:
            img = img * self.gain[a:b, :, None]
        return img

    def distort(self, uv: np.ndarray) -> np.ndarray:
        return distort_points(self.K, self.dist, uv) if self.distorts else np.asarray(uv, dtype=float)

    def reaches_image(self, uv: np.ndarray) -> np.ndarray:
        """bool (...,): ideal pinhole positions ``uv`` (..., 2) inside the region whose
        points land in the delivered image (beyond it the polynomial model may fold
        far-away points back into the frame)."""
        uv = np.asarray(uv, dtype=float)
        x0, y0, x1, y1 = self.valid_box_px
        return (uv[..., 0] >= x0) & (uv[..., 0] <= x1) & (uv[..., 1] >= y0) & (uv[..., 1] <= y1)


#: A point must be this far in front of the optical centre to be imaged [m].
MIN_DEPTH_M = 1e-3


@dataclass(frozen=True, eq=False)
class TagView:
    """Where a tag's corners land in the delivered image (the one visibility rule of
    datasets and of the closed loop's cameras).

    corners_px (4, 2) [px] as delivered (distorted when the lens distorts), None when a
    corner is not at least :data:`MIN_DEPTH_M` in front of the camera; pinhole_px (4, 2)
    the undistorted ones; in_frame: every corner in front and inside the image (and,
    with distortion, inside the region the lens maps into the image); side_px: mean
    edge length of the delivered quadrilateral (0 when not in front)."""

    corners_px: np.ndarray | None
    pinhole_px: np.ndarray | None
    in_frame: bool
    side_px: float


def tag_view(K: np.ndarray, size_px: tuple[int, int], p_C: np.ndarray, lens: Lens | None = None) -> TagView:
    """The :class:`TagView` of corners ``p_C`` (4, 3) [m] in the camera frame C for intrinsics
    ``K`` (3, 3), image ``size_px`` (W, H) and an optional ``lens``."""
    p_C = np.asarray(p_C, dtype=float)
    if not bool(np.all(p_C[:, 2] > MIN_DEPTH_M)):
        return TagView(None, None, False, 0.0)
    pinhole = project(K, p_C)
    return view_of(lens.distort(pinhole) if lens is not None and lens.distorts else pinhole, pinhole, size_px, lens)


def view_of(corners: np.ndarray, pinhole: np.ndarray, size_px: tuple[int, int], lens: Lens | None = None) -> TagView:
    """The :class:`TagView` of corners in front of the camera, given where they land as
    delivered (``corners`` (4, 2) [px]) and in the pinhole image (``pinhole`` (4, 2)):
    the in-frame rule and the side length of :func:`tag_view` (also for corners that are
    not one instant's projection, e.g. a rolling shutter's)."""
    W, H = size_px
    in_frame = bool(np.all((corners >= -0.5) & (corners <= np.array([W - 0.5, H - 0.5]))))
    if in_frame and lens is not None and lens.distorts:
        in_frame = bool(np.all(lens.reaches_image(pinhole)))
    side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
    return TagView(corners, pinhole, in_frame, side)


def make_lens(cam: CameraConfig) -> Lens | None:
    """The camera's lens, or None for an ideal pinhole (no distortion, no vignetting)."""
    dist = tuple(float(c) for c in cam.distortion)
    distorts = any(c != 0.0 for c in dist)
    if not distorts and cam.vignetting == 0.0:
        return None
    K = intrinsics(cam)
    W, H = cam.width_px, cam.height_px
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    grid = np.stack([u, v], axis=-1)
    if distorts:
        und = undistort_points(K, dist, grid)
        # Check the inverse: distorting it again must give the pixel back (fails where
        # the model folds over, i.e. the coefficients are not a usable lens here).
        back = distort_points(K, dist, und)
        err = float(np.max(np.abs(back - grid)))
        if not err < 1e-3:
            raise ValueError(f"camera.distortion {dist}: the model is not invertible over the image "
                             f"(round-trip error {err:.3g} px); use smaller coefficients")
        # The delivered border's preimage (+ the pixel's half extent) bounds what must be rendered.
        bx0, by0 = und[..., 0].min() - 0.5, und[..., 1].min() - 0.5
        bx1, by1 = und[..., 0].max() + 0.5, und[..., 1].max() + 0.5
        mx = int(math.ceil(max(0.0, -0.5 - bx0, bx1 - (W - 0.5)))) + 2  # + 2 px for bilinear reads
        my = int(math.ceil(max(0.0, -0.5 - by0, by1 - (H - 0.5)))) + 2
        map_x = (und[..., 0] + mx).astype(np.float32)
        map_y = (und[..., 1] + my).astype(np.float32)
        box = (float(bx0), float(by0), float(bx1), float(by1))
    else:
        und, mx, my, map_x, map_y = grid, 0, 0, None, None
        box = (-0.5, -0.5, W - 0.5, H - 0.5)
    gain = None
    if cam.vignetting > 0.0:
        xy = (und - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])
        cos4 = 1.0 / (1.0 + (xy ** 2).sum(axis=-1)) ** 2  # cos^4 of the field angle
        gain = (1.0 - cam.vignetting * (1.0 - cos4)).astype(np.float32)
    return Lens(K, dist, (W, H), (W + 2 * mx, H + 2 * my), (mx, my), map_x, map_y, gain, box)


def lens_meta(cam: CameraConfig) -> dict:
    """The lens as dataset.json records it."""
    return {"model": "opencv radial-tangential, applied after rendering", "distortion": [float(c) for c in cam.distortion],
            "distortion_order": ["k1", "k2", "p1", "p2", "k3"], "vignetting": float(cam.vignetting),
            "vignetting_model": "1 - v (1 - cos^4 theta)"}
