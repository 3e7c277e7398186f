"""Composable detector variants: ``gray``, ``invariant``, ``window``, ``resize``, ``nested``.

A variant name joins its parts with ``+`` (``invariant+window+resize+nested``);
``gray`` is the baseline (the delivered 8-bit image converted to grey, full frame).
Parts:

- ``invariant``: detect on the illumination-invariant image of the delivered LINEAR RGB
  image (``detector.invariant``; 16-bit linear counts, or the 8-bit sRGB image
  linearised), with ``a`` from the camera's peak wavelengths when known, else estimated
  by entropy minimisation over the first ``alpha_estimate.frames`` frames of each
  sequence (``detector.invariant.AlphaEstimator``), falling back to ``alpha_default``
  when the estimate is rejected.
- ``window``: crop to the ROI around the last detection (``detector.window``, the
  paper's eqs. 1-6); fall back to the full frame when the tag is lost.
- ``resize``: downscale by the last detection's distance (1, 1/2, 1/4).
- ``nested``: a pad of several tags: when more than one is seen use the innermost (as
  the paper's library happened to), pose from whichever is seen; all are reported.

``TagDetector`` is stateful per sequence (window, resize); call :meth:`reset` between
sequences.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..config import InputError, configclass, param
from ..scenes import tags as _tags
from ..scenes.spectra import RGB_RENDERER_ALPHA
from .invariant import AlphaEstimate, AlphaEstimateConfig, AlphaEstimator, InvariantTransform, invariant_to_u8
from .types import Detection
from .window import ROI, ResizeConfig, WindowConfig, resize_factor, roi_from_detection, scale_K

PARTS = ("gray", "invariant", "window", "resize", "nested")


@dataclass(frozen=True)
class Variant:
    invariant: bool = False
    window: bool = False
    resize: bool = False
    nested: bool = False

    @property
    def name(self) -> str:
        parts = [p for p in PARTS[1:] if getattr(self, p)]
        return "+".join(parts) if parts else "gray"


def parse_variant(name: str) -> Variant:
    """``"invariant+window"`` -> Variant; ValueError naming the bad part otherwise."""
    parts = [p.strip() for p in name.split("+") if p.strip()]
    if not parts:
        raise InputError("empty detector variant name")
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise InputError(f"unknown detector variant part {bad[0]!r} in {name!r} (parts: {', '.join(PARTS)}, joined by '+')")
    if "gray" in parts and len(parts) > 1:
        raise InputError(f"'gray' is the plain baseline and combines with nothing (got {name!r}); "
                         f"use e.g. 'window' for a windowed grey detector")
    return Variant(**{p: True for p in parts if p != "gray"})


@configclass
class DetectorConfig:
    backend: str = param("apriltag3", choices=("apriltag3", "aruco"), doc="detector backend")
    quad_decimate: float = param(2.0, ge=1.0, le=16.0, doc="AprilTag 3 quad decimation (the benchmark baseline uses 2)")
    alpha: float | None = param(None, ge=0.0, le=1.0, doc="invariant's a; None: from camera peaks, else entropy estimate")
    alpha_source: str = param("camera", choices=("camera", "estimate"),
                              doc="'camera': the given a (alpha, or the camera's peaks) when there is one, else "
                                  "estimated; 'estimate': always estimated from the images, the given a only "
                                  "the fallback")
    alpha_default: float = param(RGB_RENDERER_ALPHA, ge=0.0, le=1.0,
                                 doc="fallback a when no a is given and the estimate is rejected (default: the RGB "
                                     "renderer's, scenes.spectra.RGB_RENDERER_ALPHA)")
    alpha_estimate: AlphaEstimateConfig = field(default_factory=AlphaEstimateConfig)
    # Measured (bench/bench_invariant.py, 36,900 delivered frames, a = 0.30-0.70): true
    # decodes on the stretched invariant image have margins >= 200 (blue and green inks
    # sit ~255 levels apart), Nikon spectral renders 174; the rare noise decodes
    # (hamming 2, ~1 in 10^4 frames on 8-bit input) <= 8.8. 30 sits 3x above the one and
    # 6x below the other. The grey image keeps the families' own gates: its true
    # margins go down to ~24 in deep shadow.
    invariant_min_margin: float = param(30.0, ge=0.0, le=255.0,
                                        doc="decision-margin gate on the invariant image [grey levels], replacing "
                                            "the families' own (tag16h5: 10); 0 keeps the families' own")
    edge_clearance_cells: float = param(
        1.0, ge=0.0, le=10.0,
        doc="a detection whose corners come nearer the searched image's edge (the frame, or the window) than this "
            "many of its own cells (its quad's mean side over the family's width_at_border) is reported but not "
            "chosen for the target, where its cells are at least edge_min_cell_px: the image's edge clips the "
            "light ring the quad's edges are fitted against (one cell on tag36h11), and the corners move "
            "(bench/bench_border.py); the window still follows it. 0: every detection may be chosen (before "
            "2026-12-25). Chosen: the ring's width")
    edge_min_cell_px: float = param(
        10.0, ge=0.0, le=1000.0,
        doc="[px] the edge rule (edge_clearance_cells) applies to tags whose cells are at least this large (the "
            "tag near: 10 px is the 0.5 m tag within 1.4 m of the loop's 320x240 camera); a small tag's clipped "
            "quad is off by at most about half its cell, a few px, a centimetre or two at the range where its cells "
            "are small, while dropping it cost the `fast` scenario its re-acquisition of a tag entering at the "
            "frame's edge (measured, 2026-12-25: no touchdown in 40 s; with this, lands). 0: every size")
    window: WindowConfig = field(default_factory=WindowConfig)
    resize: ResizeConfig = field(default_factory=ResizeConfig)


@dataclass(frozen=True, eq=False)
class FrameDetections:
    """What a detector variant found in one frame.

    ``detections``: every accepted detection (full-image pixel coordinates);
    ``chosen``: the one used for the target (innermost pad tag seen with ``nested``,
    else the first pad tag found), or None; ``roi``: the window searched (None: full
    frame); ``scale``: resize factor used; ``latency_s``: wall time of transform +
    detection + pose."""

    detections: tuple[Detection, ...]
    chosen: Detection | None
    roi: ROI | None
    scale: float
    latency_s: float
    alpha: float | None


def border_clearance_cells(corners_px: np.ndarray, family: str, bounds: tuple[float, float, float, float]) -> float:
    """The corners' least distance to the edge of ``bounds`` = (u_lo, v_lo, u_hi, v_hi)
    [px, pixel-centre coordinates: a W-wide image spans -0.5 .. W - 0.5], in the tag's own
    cells (the quad's mean side over ``family``'s ``width_at_border``); negative when a
    corner lies outside."""
    c = np.asarray(corners_px, dtype=float)
    return _edge_gap_px(c, bounds) / max(_cell_px(c, family), 1e-9)


def clear_of_edge(corners_px: np.ndarray, family: str, bounds: tuple[float, float, float, float],
                  cells: float, min_cell_px: float) -> bool:
    """Whether a detection may be chosen under the edge rule (``DetectorConfig.edge_clearance_cells``,
    ``edge_min_cell_px``): its cells smaller than ``min_cell_px`` [px], or its corners at least
    ``cells`` of them inside ``bounds`` (:func:`border_clearance_cells`)."""
    c = np.asarray(corners_px, dtype=float)
    cell = _cell_px(c, family)
    return cell < min_cell_px or _edge_gap_px(c, bounds) / max(cell, 1e-9) >= cells


def _edge_gap_px(c: np.ndarray, bounds: tuple[float, float, float, float]) -> float:
    """[px] the corners' ``c`` (4, 2) least distance to the edge of ``bounds`` (negative outside)."""
    u_lo, v_lo, u_hi, v_hi = bounds
    return min(float(np.min(c[:, 0] - u_lo)), float(np.min(u_hi - c[:, 0])),
               float(np.min(c[:, 1] - v_lo)), float(np.min(v_hi - c[:, 1])))


def _cell_px(c: np.ndarray, family: str) -> float:
    """[px] a detection's cell: its quad's mean side over ``family``'s ``width_at_border``."""
    side = float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))
    return side / _tags.family_layout(family).width_at_border


def _gray_from_srgb8(rgb8: np.ndarray) -> np.ndarray:
    import cv2

    if rgb8.ndim == 2:
        return rgb8
    return cv2.cvtColor(np.ascontiguousarray(rgb8[..., :3]), cv2.COLOR_RGB2GRAY)


class TagDetector:
    """One variant's detector over a sequence of frames.

    ``K`` (3, 3): intrinsics of the full image; ``pad``: the landing pad's tags (sizes
    for pose, ids to keep); ``alpha``: invariant's a, e.g. from the camera's peaks (None:
    estimated over the sequence's first frames, see ``DetectorConfig.alpha_source``).
    """

    def __init__(self, variant: Variant | str, cfg: DetectorConfig, K: np.ndarray, pad: _tags.PadDesign | None = None,
                 alpha: float | None = None, targets: dict[tuple[str, int], tuple[float | None, int]] | None = None):
        """``pad``: the landing pad (ids, sizes, nesting levels); or ``targets``: a map
        (family, id) -> (size [m] or None for no pose, nesting level) for loose tags."""
        from .backends import make_backend

        self.variant = parse_variant(variant) if isinstance(variant, str) else variant
        self.cfg = cfg
        self.K = np.asarray(K, dtype=float)
        if (pad is None) == (targets is None):
            raise ValueError("TagDetector: give exactly one of pad or targets")
        if pad is not None:
            targets = {(t.family, t.tag_id): (t.size, i) for i, t in enumerate(pad.tags)}
        families = tuple(dict.fromkeys(f for f, _ in targets))
        overrides = {"families": families}
        if cfg.backend == "apriltag3":
            overrides["quad_decimate"] = cfg.quad_decimate
        if self.variant.invariant and cfg.invariant_min_margin > 0:
            overrides["min_margin"] = cfg.invariant_min_margin
        self.backend = make_backend(cfg.backend, **overrides)
        self.sizes = {k: size for k, (size, _) in targets.items() if size is not None}
        self.levels = {k: level for k, (_, level) in targets.items()}
        self._alpha_given = alpha if alpha is not None else cfg.alpha
        self.reset()

    def reset(self) -> None:
        """Start a new sequence: forget the window and, when a is estimated, the estimate."""
        given, cfg = self._alpha_given, self.cfg
        self._estimator = None
        if self.variant.invariant and (given is None or cfg.alpha_source == "estimate"):
            fallback = given if given is not None else cfg.alpha_default
            self._estimator = AlphaEstimator(cfg.alpha_estimate, fallback)
        self.alpha = given if self._estimator is None else None
        self._transform = InvariantTransform(self.alpha) if self.alpha is not None else None
        self._last: Detection | None = None

    @property
    def alpha_estimate(self) -> AlphaEstimate | None:
        """This sequence's estimate of a so far (None when a is given, or before the first frame)."""
        return None if self._estimator is None else self._estimator.result

    def _update_alpha(self, src: np.ndarray) -> None:
        """Pool the full frame into the estimate of a (first frames of a sequence only)."""
        if self._estimator is None or self._estimator.done:
            return
        a = self._estimator.add(src).alpha
        if a != self.alpha:
            self.alpha = a
            self._transform = InvariantTransform(a)

    def _source(self, srgb8: np.ndarray | None, linear: np.ndarray | None) -> np.ndarray:
        if self.variant.invariant:
            if linear is None:
                raise ValueError("the invariant variant needs the linear RGB image (EXR or 16-bit linear PNG)")
            if linear.ndim != 3 or linear.shape[2] != 3:
                raise ValueError(f"the invariant variant needs a 3-channel linear RGB image, got shape {linear.shape}")
            return linear
        if srgb8 is None:
            raise ValueError("the gray variant needs the delivered 8-bit image (PNG)")
        return srgb8

    def _to_detector_image(self, src: np.ndarray) -> np.ndarray:
        if self.variant.invariant:
            return invariant_to_u8(self._transform(src))
        return _gray_from_srgb8(src)

    def process(self, srgb8: np.ndarray | None = None, linear: np.ndarray | None = None) -> FrameDetections:
        """Detect in one frame: ``srgb8`` (H, W, 3) uint8 (the delivered sRGB image; ``gray``)
        and/or ``linear`` (H, W, 3) linear RGB (``invariant``): uint16/uint8 linear counts or
        float (a linearised 8-bit image)."""
        import cv2

        t0 = time.perf_counter()
        src = self._source(srgb8, linear)
        if self.variant.invariant:
            self._update_alpha(src)  # on the full frame, before any crop
        H, W = src.shape[:2]
        roi = None
        K = self.K
        last = self._last
        if self.variant.window and last is not None and last.T_CF is not None:
            side = self.sizes[(last.family, last.tag_id)]  # a pose implies a known size
            roi = roi_from_detection(last.T_CF[:3, 3], side, self.K, W, H, self.cfg.window)
        if roi is not None:  # crop BEFORE any per-pixel work: the transform runs on the ROI only
            src = src[roi.v0:roi.v1, roi.u0:roi.u1]
            K = K.copy()
            K[0, 2] -= roi.u0
            K[1, 2] -= roi.v0
        img = self._to_detector_image(src)
        s = 1.0
        if self.variant.resize and last is not None and last.T_CF is not None:
            s = resize_factor(float(np.linalg.norm(last.T_CF[:3, 3])), self.cfg.resize)
        sxy = np.ones(2)
        if s != 1.0:
            h, w = img.shape[:2]
            w2, h2 = max(1, int(round(w * s))), max(1, int(round(h * s)))
            img = cv2.resize(img, (w2, h2), interpolation=cv2.INTER_AREA)
            sxy = np.array([w2 / w, h2 / h])  # the real factors: sides are rounded to pixels
            K = scale_K(K, sxy[0], sxy[1])
        dets = self.backend.detect(np.ascontiguousarray(img), K=K, tag_sizes=self.sizes)
        # Back to full-image pixel coordinates: undo the resize, then the crop (for every
        # detection: foreign ids are kept, for scoring as false detections).
        out = []
        off = np.array([roi.u0, roi.v0], dtype=float) if roi is not None else np.zeros(2)
        for d in dets:
            c = (d.corners_px + 0.5) / sxy - 0.5 + off
            m = (d.center_px + 0.5) / sxy - 0.5 + off
            out.append(Detection(d.family, d.tag_id, c, m, d.hamming, d.margin, d.T_CF))
        ours = [d for d in out if (d.family, d.tag_id) in self.levels]
        bounds = ((-0.5, -0.5, W - 0.5, H - 0.5) if roi is None
                  else (roi.u0 - 0.5, roi.v0 - 0.5, roi.u1 - 0.5, roi.v1 - 0.5))
        clear = [d for d in ours if clear_of_edge(d.corners_px, d.family, bounds, self.cfg.edge_clearance_cells,
                                                  self.cfg.edge_min_cell_px)]
        chosen = self._choose(clear)
        # A window needs a pose: keep the last detection with one (one too near the edge to
        # be chosen still places the window); forget it when lost.
        anchor = chosen if chosen is not None else self._choose(ours)
        self._last = anchor if anchor is not None and anchor.T_CF is not None else None
        return FrameDetections(tuple(out), chosen, roi, s, time.perf_counter() - t0, self.alpha)

    def _choose(self, ours: list[Detection]) -> Detection | None:
        """The target among the pad's detections: the innermost with ``nested``, else the
        outermost tag only (inner tags the backend happens to decode are still reported)."""
        if not ours:
            return None
        if self.variant.nested:
            return max(ours, key=lambda d: self.levels[(d.family, d.tag_id)])
        outer = [d for d in ours if self.levels[(d.family, d.tag_id)] == 0]
        return outer[0] if outer else None
