"""Rolling shutter: each sensor row is captured at its own time.

A rolling-shutter sensor starts and ends each row's exposure ``row_readout_s`` [s] after
the row above it (``CameraConfig.row_readout_s``; 0 is a global shutter). Row ``r``
(delivered image row, 0 at the top) is captured at

    t_r = t_ref + (r - r_ref) * row_readout_s

where ``t_ref`` is the frame's time and ``r_ref`` the row captured at it:

* ``"centre"`` (datasets): the middle row ``(H - 1) / 2``, so a frame's time is the
  centre of its capture, as a global-shutter dataset frame's is the centre of its
  exposure. Times before t = 0 are clamped to 0 (a sequence's first frame), in the
  image and in the ground truth alike.
* ``"last"`` (the closed loop): the bottom row ``H - 1``, whose exposure ends at the
  frame's time, when the frame can be delivered; the flight cannot see its future.

Rendering: the delivered image is split into ``rolling_shutter_bands`` bands of rows;
each band is rendered (a Mitsuba film crop of the rows it needs) with the scene posed
at its centre row's time (with motion blur: over that row's exposure). So the image's
capture times are quantised to bands: a row is off by at most
``(rows_per_band - 1) / 2 * row_readout_s``; ``bands = height_px`` renders every row at its
own time. With a distorting lens a band of delivered rows samples a curved strip of
the pinhole render: the band renders the strip's bounding rows, and its delivered rows
are resampled from that render alone. With a denoiser each band is denoised with
``DENOISE_CONTEXT_ROWS`` extra rows above and below (then cropped), so band seams
carry no filter edge.

Ground truth: :func:`rolling_corners` solves each corner's row ``r`` from
``r = v(t_r)`` (the corner's image row at the time its own row is captured): the
per-row projection, continuous in the row, not quantised to bands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Extra rows rendered above and below a band when it is denoised (then cropped).
DENOISE_CONTEXT_ROWS = 8
#: Row-time samples per frame for the per-row ground truth (corners interpolated between).
GT_TIME_SAMPLES = 33

__all__ = ["RowBand", "row_reference", "row_offsets_s", "row_bands", "gt_sample_rows", "rolling_corners", "shutter_meta",
           "DENOISE_CONTEXT_ROWS"]


@dataclass(frozen=True)
class RowBand:
    """One band of a rolling-shutter frame: delivered rows ``rows`` [a, b), rendered from
    pinhole-render rows ``render_rows`` [pa, pb) (the band's preimage, plus context for
    a denoiser), posed at the time of delivered row ``centre_row``."""

    rows: tuple[int, int]
    render_rows: tuple[int, int]
    centre_row: float


def row_reference(height_px: int, reference: str) -> float:
    """The row captured at the frame's time: ``"centre"`` (H - 1) / 2, ``"last"`` H - 1."""
    if reference == "centre":
        return (height_px - 1) / 2.0
    if reference == "last":
        return float(height_px - 1)
    raise ValueError(f"row reference must be 'centre' or 'last', got {reference!r}")


def row_offsets_s(rows, height_px: int, row_readout_s: float, reference: str) -> np.ndarray:
    """Capture-time offsets [s] of delivered ``rows`` (any shape, may be fractional)
    from the frame's time."""
    return (np.asarray(rows, dtype=float) - row_reference(height_px, reference)) * float(row_readout_s)


def row_bands(height_px: int, n_bands: int, lens=None, render_height_px: int | None = None,
              context_rows: int = 0) -> tuple[RowBand, ...]:
    """The frame's :class:`RowBand` s: ``n_bands`` bands of delivered rows (as equal as
    integers allow); ``lens`` (a distorting :class:`~alight.render.camera.Lens`) maps
    delivered rows to the pinhole render's rows; ``context_rows`` extra rows each side."""
    H = int(height_px)
    n = max(1, min(int(n_bands), H))
    edges = np.round(np.linspace(0, H, n + 1)).astype(int)
    Hr = int(render_height_px if render_height_px is not None else H)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        if lens is not None and lens.distorts:
            ys = lens.map_y[a:b]
            pa, pb = int(np.floor(ys.min())) - 1, int(np.ceil(ys.max())) + 2   # bilinear reads floor, floor + 1
        else:
            pa, pb = int(a), int(b)
        pa, pb = max(0, pa - context_rows), min(Hr, pb + context_rows)
        out.append(RowBand((int(a), int(b)), (pa, pb), (a + b - 1) / 2.0))
    return tuple(out)


def gt_sample_rows(height_px: int) -> np.ndarray:
    """(T,) the rows whose capture times the per-row ground truth samples."""
    return np.linspace(0.0, height_px - 1.0, GT_TIME_SAMPLES)


def rolling_corners(uv: np.ndarray, rows: np.ndarray) -> np.ndarray | None:
    """Per-row projection of points under a rolling shutter.

    ``uv`` (T, N, D) [px]: the points' image positions if the whole image were captured
    at the capture time of each of ``rows`` (T,) (increasing, spanning the image,
    :func:`gt_sample_rows`), column 1 the delivered row (more columns, e.g. the
    undistorted position, are carried along; NaN where not in front of the camera).
    Returns (N, D) [px]: each point where it is at the time its own row is captured, the
    root of ``g(r) = v(t(r)) - r`` by linear interpolation between the sampled rows (a
    point's image velocity is smooth over one readout, so the interpolation error is far
    below a pixel); a point above the image's first row (below its last) takes the first
    (last) row's time. None when a point is not in front of the camera at some sample."""
    uv, rows = np.asarray(uv, dtype=float), np.asarray(rows, dtype=float)
    if not np.all(np.isfinite(uv)):
        return None
    g = uv[:, :, 1] - rows[:, None]                                       # decreasing in r for any sane motion
    out = np.empty(uv.shape[1:])
    for i in range(uv.shape[1]):
        gi = g[:, i]
        if gi[0] <= 0.0:
            j, s = 0, 0.0
        elif gi[-1] >= 0.0:
            j, s = len(rows) - 2, 1.0
        else:
            j = int(np.argmax(gi <= 0.0)) - 1                            # first sign change in (j, j+1]
            s = gi[j] / (gi[j] - gi[j + 1])
        out[i] = (1.0 - s) * uv[j, i] + s * uv[j + 1, i]
    return out


def shutter_meta(height_px: int, row_readout_s: float, n_bands: int, reference: str = "centre") -> dict:
    """How a dataset (or a run) records its shutter and what its ground-truth corners mean."""
    if row_readout_s <= 0.0:
        return {"model": "global", "corners": "projection at the frame's time t"}
    n = max(1, min(int(n_bands), int(height_px)))
    return {"model": "rolling", "row_readout_s": float(row_readout_s),
            "frame_readout_s": float(row_readout_s) * (height_px - 1),
            "reference_row": row_reference(height_px, reference),
            "row_time": "t + (row - reference_row) * row_readout_s (clamped at t = 0)",
            "bands": n, "max_image_time_error_s": float(row_readout_s) * (-(-int(height_px) // n) - 1) / 2.0,
            "corners": "per-row projection: each corner where it is at the capture time of its own row"}
