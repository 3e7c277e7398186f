"""The closed loop's cameras: one interface, two implementations.

A loop camera turns the true world at one instant into what the flight software
gets from its camera and detector: ``capture(world, seed) -> CameraFrame`` (the
detections of that frame, the delivered image when there is one, and timings).

* :class:`RenderedCamera`: Mitsuba renders the frame from the TRUE state
  (:class:`alight.render.scene.SceneRenderer`), the datasets' camera model delivers it
  (:class:`alight.render.dataset.SequenceCamera`: exposure, sensor, lens as configured;
  by default the physical sensor with noise and auto-exposure) and a detector variant
  (:class:`alight.detector.pipeline.TagDetector`) reads the DELIVERED images only, as in
  a dataset: ``gray`` the 8-bit sRGB image, ``invariant`` the 16-bit linear counts (or,
  from a camera that delivers none, the 8-bit image decoded to linear), never the
  renderer's noiseless linear image.
* :class:`GeometricCamera`: the pad's tag corners projected with pixel noise and
  dropouts, then the detector backends' PnP (:func:`alight.detector.backends.pose_T_CF`):
  much faster, for controller work, and labelled "NOT rendered" in every output.

Both decide what is in view with the datasets' rule (:func:`alight.render.camera.tag_view`);
the geometric camera adds the detector's size limit (``min_side_px``), its dropouts and
its edge rule (``detector.edge_clearance_cells``, ``edge_min_cell_px``: a near tag nearer the
image's edge than that is reported, not chosen).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..config import configclass, param
from ..detector.backends import pose_T_CF
from ..detector.pipeline import DetectorConfig, FrameDetections, clear_of_edge
from ..detector.types import Detection
from ..render.camera import CameraConfig, intrinsics, tag_view
from ..render.scene import RenderConfig
from ..scenes import tags as _tags
from ..scenes.approach import ApproachConfig
from ..scenes.motion import MotionConfig
from ..scenes.scenario import ScenarioConfig, WorldState

__all__ = ["GeometricCameraConfig", "CameraFrame", "LoopCamera", "GeometricCamera", "RenderedCamera", "scene_layout"]


@configclass
class GeometricCameraConfig:
    pixel_sigma: float = param(0.3, ge=0.0, doc="'geometric' camera: corner noise [px] (1-sigma, per axis)")
    dropout: float = param(0.05, ge=0.0, le=1.0, doc="'geometric' camera: probability a visible tag is missed")
    min_side_px: float = param(12.0, ge=0.0, doc="'geometric' camera: tags smaller than this [px] are not detected "
                                                 "(about the smallest tag36h11 AprilTag 3 decodes at decimate 1)")


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One camera frame as the flight software receives it.

    ``t`` [s] capture time; ``detections`` what the detector found (``chosen`` is the
    target tag); ``image`` the delivered 8-bit sRGB image (H, W, 3) uint8, None for the
    geometric camera; ``render_s`` [s] wall time of render + camera model (None when
    nothing is rendered)."""

    t: float
    detections: FrameDetections
    image: np.ndarray | None
    render_s: float | None


class LoopCamera(Protocol):
    """What the closed loop needs of a camera."""

    label: str       # how every output names this camera
    rendered: bool   # True when Mitsuba renders the frames

    def capture(self, world: WorldState, seed: int, states_at=None) -> CameraFrame:
        """The frame at ``world.t`` seen from ``world.T_WC``; ``seed`` drives the render's
        Monte Carlo sampling (the camera's noise comes from its own generator);
        ``states_at(times)``: the true world at past times, for motion blur over the
        exposure and a rolling shutter's earlier rows (a rendered camera with
        ``camera.motion_blur_subframes > 0`` or ``camera.row_readout_s > 0``)."""


class GeometricCamera:
    """Projected tag corners with noise and dropouts, then PnP (module doc)."""

    rendered = False

    def __init__(self, cfg: GeometricCameraConfig, camera: CameraConfig, design: _tags.PadDesign,
                 rng: np.random.Generator, edge_rule: tuple[float, float] = (0.0, 0.0)):
        """``edge_rule``: the detector's (``DetectorConfig.edge_clearance_cells``,
        ``edge_min_cell_px``): a tag whose cells are at least the second [px] and whose corners
        come nearer the image's edge than the first of them is reported but not chosen, as the
        rendered camera's detector does."""
        self.cfg, self.design, self.rng = cfg, design, rng
        self.edge_rule = edge_rule
        self.K = intrinsics(camera)
        self.size_px = (camera.width_px, camera.height_px)
        self.levels = {(t.family, t.tag_id): i for i, t in enumerate(design.tags)}
        self.label = "geometric (projected corners with noise; NOT rendered)"

    def capture(self, world: WorldState, seed: int, states_at=None) -> CameraFrame:
        t0 = time.perf_counter()   # (projected corners: no exposure, no motion blur)
        T_CF = np.linalg.inv(world.T_WC) @ world.T_WF
        out = []
        for spec in self.design.tags:
            view = tag_view(self.K, self.size_px, _tags.tag_corners_F(spec) @ T_CF[:3, :3].T + T_CF[:3, 3])
            if not view.in_frame or view.side_px < self.cfg.min_side_px:
                continue
            if self.rng.random() < self.cfg.dropout:
                continue
            c = view.corners_px + self.rng.normal(0.0, self.cfg.pixel_sigma, view.corners_px.shape)
            out.append(Detection(spec.family, spec.tag_id, c, c.mean(axis=0), 0, 100.0,
                                 pose_T_CF(c, spec.size, self.K)))
        W, H = self.size_px
        frame = (-0.5, -0.5, W - 0.5, H - 0.5)
        clear = [d for d in out if clear_of_edge(d.corners_px, d.family, frame, *self.edge_rule)]
        chosen = max(clear, key=lambda d: self.levels[(d.family, d.tag_id)]) if clear else None
        fd = FrameDetections(tuple(out), chosen, None, 1.0, time.perf_counter() - t0, None)
        return CameraFrame(world.t, fd, None, None)


def scene_layout(scenario: ScenarioConfig, camera: CameraConfig) -> ScenarioConfig:
    """The part of ``scenario`` a :class:`~alight.render.scene.SceneRenderer` is built from
    (tag, print, deck, casters, sun and sky, quadrotor, camera mount): everything but the
    platform's motion, and, unless the camera renders motion blur (whose sub-frame poses
    the renderer computes from the scenario's approach), the approach and duration. Two
    scenarios with the same layout (and the same camera, render settings and threads) can
    share one renderer: every frame re-poses the whole scene."""
    out = dataclasses.replace(scenario, platform=dataclasses.replace(scenario.platform, motion=MotionConfig()))
    if camera.motion_blur_subframes > 0:
        return dataclasses.replace(out, platform=scenario.platform)
    return dataclasses.replace(out, approach=ApproachConfig(), duration=ScenarioConfig().duration)


class RenderedCamera:
    """Mitsuba render + the datasets' camera model + a detector variant on the delivered
    images (module doc); the sensor's noise comes from ``rng``. ``renderer``: a prebuilt
    :class:`~alight.render.scene.SceneRenderer` of the same :func:`scene_layout`, camera
    and render settings to reuse (a campaign's worker keeps one per layout); the frames
    are the same as from a fresh one (the camera model's state is this camera's own)."""

    rendered = True

    def __init__(self, scenario: ScenarioConfig, camera: CameraConfig, render: RenderConfig, rate_hz: float,
                 variant: str, detector: DetectorConfig, design: _tags.PadDesign, rng: np.random.Generator,
                 threads: int | None = None, renderer=None):
        from ..detector.pipeline import TagDetector
        from ..render.dataset import SequenceCamera, camera_label
        from ..render.scene import SceneRenderer

        if renderer is None:
            renderer = SceneRenderer(scenario, camera, render, threads=threads)
        elif (renderer.camera, renderer.render_cfg) != (camera, render) or \
                scene_layout(renderer.scenario, camera) != scene_layout(scenario, camera):
            raise ValueError("RenderedCamera: the given renderer was built for another scene layout, camera or "
                             "render settings")
        self.renderer = renderer
        self.camera = SequenceCamera(self.renderer, rate_hz)
        self.rng = rng
        self.detector = TagDetector(variant, detector, self.renderer.K, design)
        self.label = (f"rendered (Mitsuba, {camera.width_px}x{camera.height_px}, {render.spp} spp), "
                      f"{camera_label(camera)}")

    def capture(self, world: WorldState, seed: int, states_at=None) -> CameraFrame:
        t0 = time.perf_counter()
        d = self.camera.capture(world, seed, self.rng, states_at=states_at)   # the delivered images only
        render_s = time.perf_counter() - t0
        linear = d.linear() if self.detector.variant.invariant else None
        fd = self.detector.process(srgb8=d.srgb8, linear=linear)
        return CameraFrame(world.t, fd, d.srgb8, render_s)
