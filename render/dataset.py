"""Datasets: a config -> sequences of rendered frames with exact ground truth on disk.

Folder layout (README "Dataset format")::

    dataset.json      schema version, resolved config, seed, intrinsics, variant, versions, sequences
    config.toml       the resolved config as TOML (re-runnable with --config)
    frames.jsonl      one FrameRecord per line, appended atomically as frames finish,
                      rewritten sorted by frame index when the run completes
    exr/000000.exr    linear radiance (float32 RGB; a spectral camera's R, G, B channels),
                      as it reaches the sensor (after the lens), noiseless: ground truth,
                      not delivered by the camera
    png/000000.png    the delivered 8-bit sRGB image
    png16/000000.png  the physical sensor's delivered linear counts as 16-bit PNG (by
                      default; camera.sensor.png16 = false turns it off)

``dataset.json``'s ``delivered`` says which images the camera delivers and which one
each detector input reads (``render.sensor.delivered_entry``); ``alight score`` reads
exactly that.

Determinism: every frame is rendered with ONE Dr.Jit thread (with more, parallel
accumulation order changes results by ~1e-7) and a Mitsuba seed derived from
(run seed, frame index), the sensor noise comes from ``frame_rng(seed, frame)``, and
work is spread as tasks of a few frames over the executor's workers
(``runtime.executor``: local processes or a dask scheduler's workers; each task writes
its images itself and returns its records, which this process appends), so the same
config and seed give byte-identical files whatever the worker count or machine, and a
resumed run ends byte-identical to an uninterrupted one. A frame whose EXR survived a
killed run is delivered from it rather than rendered again.

Auto-exposure makes a frame depend on the frames before it (its exposure is the
previous frame's metering, ``render.sensor.ae_update``): such a sequence is never split
across workers, its frames render in order, and a resumed run takes the exposure of the
first missing frame from the ``sensor.next`` entry of the record before it (exact: JSON
floats round-trip); without that record the state is rebuilt by replaying the frames
before it from their EXRs on disk (or re-rendering them), all deterministic.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import platform as _platform
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import config as _config
from ..config import ConfigError, InputError, configclass, param
from ..runtime.executor import ExecutorConfig, Task, TaskOutcome, run_tasks, worker_cache
from ..scenes import tags as _tags
from ..scenes.scenario import ScenarioConfig, WorldState, pad_design, world_states
from ..scenes.sun import cloud_active, sun_cloud_factor
from .camera import MIN_DEPTH_M, CameraConfig, TagView, intrinsics, lens_meta, make_lens, project, tag_view, view_of
from .manifest import SCHEMA_VERSION, FrameRecord, TagTruth, read_frames
from .scene import RenderConfig, check_sun_for_camera
from .shutter import shutter_meta
from .sensor import (RGB_BANDWIDTH_NM, RGB_CHANNEL_NM, SensorState, delivered_entry, delivered_linear,
                     electrons_per_unit_s, sensor_label, sensor_meta)
from .spectral import DEFAULT_CAMERA, camera_sensitivities, resolve_camera_name

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"


@configclass
class SweepAxis:
    key: str = param("", doc="dotted config key to vary, e.g. 'scenario.sun.elevation_deg'")
    values: tuple[Any, ...] = param((), min_len=1, doc="values it takes; sequences are the product of all axes")


@configclass
class DatasetConfig:
    name: str = param("custom", doc="dataset name")
    seed: int = param(0, ge=0, lt=2**63, doc="run seed; Mitsuba's per-frame seed derives from (seed, frame)")
    rate_hz: float = param(10.0, gt=0.0, le=1000.0, doc="camera frame rate [Hz]")
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    sweep: tuple[SweepAxis, ...] = param((), doc="axes swept over; one sequence per combination")


@dataclass(frozen=True)
class Sequence:
    index: int
    overrides: tuple[tuple[str, Any], ...]
    config: DatasetConfig  # with the overrides applied (and sweep emptied)
    first_frame: int
    n_frames: int

    def times(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.config.rate_hz


def frames_per_sequence(cfg: DatasetConfig) -> int:
    return max(1, int(round(cfg.scenario.duration * cfg.rate_hz)))


def expand(cfg: DatasetConfig) -> list[Sequence]:
    """Sequences of a dataset config: the product of its sweep axes, validated up front."""
    for i, ax in enumerate(cfg.sweep):
        if not ax.key:
            raise ConfigError(f"sweep[{i}].key", "required key is missing")
        if ax.key.startswith("sweep") or ax.key in ("seed", "name"):
            raise ConfigError(f"sweep[{i}].key", f"{ax.key!r} cannot be swept")
        if ax.key.startswith("camera.") or ax.key in ("render.variant", "rate_hz"):
            # One camera, variant and rate per dataset: dataset.json records one K and
            # scoring uses it for every sequence. Make one dataset per camera instead.
            raise ConfigError(f"sweep[{i}].key", f"{ax.key!r} cannot be swept (one camera, render variant and "
                                                 f"frame rate per dataset: render one dataset per value)")
    combos = list(itertools.product(*[[(ax.key, v) for v in ax.values] for ax in cfg.sweep])) or [()]
    base = dataclasses.replace(cfg, sweep=())
    out, first = [], 0
    for s, combo in enumerate(combos):
        c = base
        for key, value in combo:
            try:
                c = _config.replace_path(c, key, value)
            except ConfigError as e:
                raise ConfigError(f"sweep ({key} = {value!r})", str(e)) from e
        _check_camera(c, f" (sequence {s}{': ' if combo else ''}{', '.join(f'{k} = {v!r}' for k, v in combo)})")
        n = frames_per_sequence(c)
        out.append(Sequence(s, tuple(combo), c, first, n))
        first += n
    return out


def _check_camera(c: DatasetConfig, where: str = "") -> None:
    """Cross-key checks of the camera: variant vs camera model, sun model vs camera model,
    exposure vs frame rate."""
    try:
        check_sun_for_camera(c.scenario.sun.model, c.camera.model)
    except ConfigError as e:
        raise ConfigError(e.key, f"{e}{where}") from e
    v = c.render.variant
    if v not in ("auto", "cuda", "llvm", "scalar") and ("spectral" in v) != (c.camera.model == "spectral"):
        raise ConfigError("render.variant", f"{v!r} does not match camera.model = {c.camera.model!r}{where} "
                                            f"(use 'auto', 'llvm', 'cuda', 'scalar' or a matching variant)")
    sen = c.camera.sensor
    if sen.model == "physical":
        period = 1.0 / c.rate_hz
        if sen.exposure_max_s > period:
            raise ConfigError("camera.sensor.exposure_max_s", f"{sen.exposure_max_s} s is longer than the frame "
                                                              f"period 1/rate_hz = {period:.6g} s{where}")
        if sen.exposure == "fixed" and sen.exposure_time_s > period:
            raise ConfigError("camera.sensor.exposure_time_s", f"{sen.exposure_time_s} s is longer than the frame "
                                                               f"period 1/rate_hz = {period:.6g} s{where}")


def apply_camera_option(cfg: DatasetConfig, option: str) -> DatasetConfig:
    """``--camera`` for ``alight dataset`` / ``alight render``: 'rgb' (Mitsuba's RGB
    variant, the ideal camera), 'spectral' (the spectral variant with the default measured
    camera, ``render.spectral.DEFAULT_CAMERA``) or 'spectral:<name>' (a camera of
    ``render.spectral.CAMERA_NAMES``, or colour-science's name of a measured one).

    Returns ``cfg`` with ``camera.model`` / ``camera.sensitivities`` set (a full Mitsuba
    variant name in ``render.variant`` is switched to the matching kind); raises a
    ConfigError naming ``--camera`` for anything else."""
    text = (option or "").strip()
    kind, sep, name = text.partition(":")
    kind = kind.strip().lower()
    if kind == "rgb" and not sep:
        cam = dataclasses.replace(cfg.camera, model="rgb")
    elif kind == "spectral":
        try:
            sens = resolve_camera_name(name) if sep else DEFAULT_CAMERA
        except ValueError as e:
            raise ConfigError("--camera", f"{option!r}: {e}") from None
        cam = dataclasses.replace(cfg.camera, model="spectral", sensitivities=sens)
    else:
        raise ConfigError("--camera", f"{option!r} is not 'rgb', 'spectral' or 'spectral:<name>' "
                                      f"(names: {', '.join(_camera_names())})")
    out = dataclasses.replace(cfg, camera=cam)
    v = cfg.render.variant
    if v not in ("auto", "cuda", "llvm", "scalar"):
        want = "_spectral" if cam.model == "spectral" else "_rgb"
        for kind_ in ("_spectral", "_rgb"):
            if v.endswith(kind_):
                v = v[: -len(kind_)] + want
        out = dataclasses.replace(out, render=dataclasses.replace(cfg.render, variant=v))
    expand(out)  # the result is checked like any config
    return out


def _camera_names() -> tuple[str, ...]:
    from .spectral import CAMERA_NAMES

    return CAMERA_NAMES


def load_config(preset: str | None = None, config_file: str | None = None) -> DatasetConfig:
    if (preset is None) == (config_file is None):
        raise ConfigError("", "give exactly one of --preset NAME or --config FILE.toml")
    if preset is not None:
        path = PRESET_DIR / f"{preset}.toml"
        if preset.startswith("land-"):
            raise ConfigError("--preset", f"{preset!r} is a closed-loop scenario: run it with "
                                          f"`alight land --scenario {preset[5:]}`; dataset presets: {', '.join(list_presets())}")
        if not path.is_file():
            raise ConfigError("", f"unknown preset {preset!r}; presets: {', '.join(list_presets())}")
        cfg = _config.load_toml(DatasetConfig, path)
    else:
        cfg = _config.load_toml(DatasetConfig, config_file)
    expand(cfg)  # every override checked before anything renders
    return cfg


_NOT_DATASETS = ("land-", "campaign-", "estimate-")


def list_presets() -> list[str]:
    # land-*, campaign-* and estimate-*.toml are closed-loop scenarios, campaigns and
    # `alight estimate` configs, not datasets.
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml") if not p.stem.startswith(_NOT_DATASETS))


def mitsuba_seed(run_seed: int, frame: int) -> int:
    return int(np.random.SeedSequence([int(run_seed), int(frame)]).generate_state(1, dtype=np.uint32)[0])


def frame_rng(run_seed: int, frame: int) -> np.random.Generator:
    """Generator for the sensor model of one frame (independent of worker scheduling)."""
    return np.random.default_rng(np.random.SeedSequence([int(run_seed), int(frame), 1]))


# ---------------------------------------------------------------- ground truth
def _mat(T) -> list:
    return [[float(x) for x in row] for row in np.asarray(T)]


def tag_truths(renderer, st: WorldState, per_row: bool = True) -> tuple[TagTruth, ...]:
    """Ground truth of every tag level for the renderer's current pose ``st``.

    With a distorting lens (``renderer.lens``) the corners are distorted as the image is
    (``corners_px``), the pinhole ones kept as ``corners_undistorted_px``; a tag is in
    frame when its distorted corners are inside the image and its pinhole corners inside
    the region the lens maps into it (the polynomial model folds far points back). With
    a rolling shutter (``camera.row_readout_s`` > 0) the corners are the per-row
    projection (:func:`_rolling_views`, ``corners_model`` says so; its row times come from
    the scenario's scripted trajectory, so a closed loop passes ``per_row=False``: all at the
    frame's time); the pose ``T_CF``, visibility and shadow fraction stay those at the
    frame's time."""
    size = (renderer.camera.width_px, renderer.camera.height_px)
    lens = getattr(renderer, "lens", None)
    distorts = lens is not None and lens.distorts
    rolling = per_row and renderer.camera.row_readout_s > 0.0
    T_CW = np.linalg.inv(st.T_WC)
    rolling_views = _rolling_views(renderer, st) if rolling else None
    out = []
    for level, spec in enumerate(renderer.design.tags):
        T_CF = T_CW @ st.T_WF
        view = (rolling_views[level] if rolling
                else tag_view(renderer.K, size, _tags.tag_corners_F(spec) @ T_CF[:3, :3].T + T_CF[:3, 3], lens))
        corners, pinhole, in_frame, side = view.corners_px, view.pinhole_px, view.in_frame, view.side_px
        front = corners is not None
        vis = renderer.visible_fraction(st, spec) if in_frame else 0.0
        out.append(TagTruth(
            family=spec.family, tag_id=int(spec.tag_id), size=float(spec.size), level=level,
            corners_px=None if corners is None else [[float(u), float(v)] for u, v in corners],
            T_CF=_mat(T_CF), in_frame=in_frame, visible=bool(in_frame and vis >= 0.99), visible_fraction=vis,
            side_px=side, shadow_fraction=renderer.shadow_fraction(st, spec),
            corners_undistorted_px=[[float(u), float(v)] for u, v in pinhole] if (distorts and front) else None,
            corners_model=ROLLING_CORNERS if rolling else None,
        ))
    return tuple(out)


#: TagTruth.corners_model of a rolling-shutter dataset's corners.
ROLLING_CORNERS = "rolling shutter: per-row projection (render.shutter.rolling_corners)"


def _rolling_views(renderer, st: WorldState) -> list[TagView]:
    """Every tag level's :class:`TagView` under the camera's rolling shutter: each corner
    where it is when its own row is captured (dataset rows timed from the frame's centre
    row, clamped at t = 0; render/shutter.py)."""
    from .shutter import gt_sample_rows, rolling_corners, row_offsets_s

    cam, lens = renderer.camera, renderer.lens
    distorts = lens is not None and lens.distorts
    W, H = cam.width_px, cam.height_px
    rows = gt_sample_rows(H)
    states = world_states(renderer.scenario,
                          np.maximum(st.t + row_offsets_s(rows, H, cam.row_readout_s, "centre"), 0.0))
    out = []
    for spec in renderer.design.tags:
        corners_F = _tags.tag_corners_F(spec)
        uv = np.full((len(rows), 4, 4), np.nan)
        for k, w in enumerate(states):
            T_CF = np.linalg.inv(w.T_WC) @ w.T_WF
            p_C = corners_F @ T_CF[:3, :3].T + T_CF[:3, 3]
            if bool(np.all(p_C[:, 2] > MIN_DEPTH_M)):
                pin = project(renderer.K, p_C)
                uv[k] = np.concatenate([lens.distort(pin) if distorts else pin, pin], axis=1)
        uvp = rolling_corners(uv, rows)
        out.append(TagView(None, None, False, 0.0) if uvp is None else view_of(uvp[:, :2], uvp[:, 2:], (W, H), lens))
    return out


def frame_record(renderer, seq: Sequence, k: int, st: WorldState, seed: int, exposure: float,
                 sensor: dict | None = None, png16: bool = False) -> FrameRecord:
    """The manifest line of frame ``k`` of ``seq`` (the renderer posed at ``st``).

    ``sensor``: the frame's sensor state (``SequenceCamera.deliver``), ``png16``: a 16-bit
    linear image is written too. ``sun.scale`` (the cloud's factor on the direct sun) is
    recorded only when a cloud is configured."""
    i = seq.first_frame + k
    ps = st.platform
    sun = {"direction_W": [float(x) for x in st.d_sun_W], "elevation_deg": st.sun_elevation_deg,
           "azimuth_deg": st.sun_azimuth_deg}
    ref = renderer.shadow_cancelling_alpha()
    if ref is not None:
        sun["alpha_shadow_cancelling"] = ref
    sun_cfg = renderer.scenario.sun
    if cloud_active(sun_cfg):
        sun["scale"] = float(sun_cfg.sun_scale * sun_cloud_factor(sun_cfg, st.t))
    return FrameRecord(
        frame=i, sequence=seq.index, index_in_sequence=k, t=float(st.t), mitsuba_seed=seed,
        exr=f"exr/{i:06d}.exr", png=f"png/{i:06d}.png",
        T_WB=_mat(st.T_WB), T_WC=_mat(st.T_WC), T_WP=_mat(st.T_WP),
        platform={"x": ps.x, "y": ps.y, "theta": ps.theta, "v": ps.v, "omega": ps.omega},
        sun=sun, exposure=float(exposure), tags=tag_truths(renderer, st),
        sensor=sensor, png16=f"png16/{i:06d}.png" if png16 else None,
    )


# ---------------------------------------------------------------- the camera of a sequence
def camera_responsivity(cam: CameraConfig) -> np.ndarray:
    """The physical sensor's R_c (3,) [e-/s per unit linear value] for camera ``cam``."""
    if cam.model == "spectral":
        s = camera_sensitivities(cam.sensitivities, cam.narrowband_peaks_nm, cam.narrowband_fwhm_nm)
        return electrons_per_unit_s(cam.sensor, s.bandwidth_nm, s.centroid_nm)
    return electrons_per_unit_s(cam.sensor, RGB_BANDWIDTH_NM, RGB_CHANNEL_NM)


@dataclass(frozen=True, eq=False)
class Delivered:
    """What the camera delivers for one frame: ``srgb8`` (H, W, 3) uint8, ``png16``
    (H, W, 3) uint16 linear counts (physical sensor) or None, ``exposure`` (linear value ->
    fraction of full scale, green channel), ``sensor`` the record's sensor entry (None for
    the RGB ideal camera), ``next_state`` the next frame's exposure (physical sensor) or
    None."""

    srgb8: np.ndarray
    png16: np.ndarray | None
    exposure: float
    sensor: dict | None
    next_state: SensorState | None

    def linear(self) -> np.ndarray:
        """The delivered image a linear-input detector reads
        (:func:`alight.render.sensor.delivered_linear`): ``png16`` when delivered, else
        ``srgb8`` decoded to linear."""
        return delivered_linear(self.srgb8, self.png16)


class SequenceCamera:
    """The camera of one sequence around its renderer: lens (in the renderer), motion
    blur, sensor and the exposure state (thin state: the metering, the sensor's tables and,
    for :meth:`capture`, the exposure carried from frame to frame).

    ``linear(st, seed, state)`` renders the frame as it reaches the sensor;
    ``deliver(linear, state, rng)`` turns it into the delivered images. The exposure
    ``state`` is None for the ideal sensor; for the physical one ``initial_state()`` is
    frame 0's and ``Delivered.next_state`` the next frame's. ``capture(st, seed, rng)``
    does both, carries the state itself and returns the delivered images only (a closed
    loop calls it once per frame: its detector never sees the linear image).
    The camera, scenario (cloud, motion blur) and sensor come from the renderer's config;
    ``rate_hz`` is the frame rate the auto-exposure's time constant is counted in.
    """

    def __init__(self, renderer, rate_hz: float):
        from .sensor import IdealSensor, PhysicalSensor, white_balance

        self.renderer, self.rate_hz, self.cam = renderer, float(rate_hz), renderer.camera
        self.metering = renderer.metering()
        self.physical = self.cam.sensor.model == "physical"
        if self.physical:
            R = camera_responsivity(self.cam)
            self.sensor = PhysicalSensor(self.cam.sensor, R, white_balance(R * self.metering.white_linear))
        else:
            self.sensor = IdealSensor(self.metering.white_balance if renderer.spectral else None)
        self._state: SensorState | None = None
        self._started = False

    def capture(self, st: WorldState, seed: int, rng: np.random.Generator, spp: int | None = None,
                states_at=None):
        """One frame in sequence: its :class:`Delivered` images; the exposure is the one
        the previous call's auto-exposure chose (the metered one first). ``states_at``:
        see :meth:`linear`."""
        if not self._started:
            self._state, self._started = self.initial_state(), True
        d = self.deliver(self.linear(st, seed, self._state, spp, states_at), self._state, rng)
        if d.next_state is not None:
            self._state = d.next_state
        return d

    @property
    def auto_exposure(self) -> bool:
        return self.physical and self.cam.sensor.exposure == "auto"

    def initial_state(self) -> SensorState | None:
        return self.sensor.initial_state(self.metering.ink_linear) if self.physical else None

    def exposure_time_s(self, state: SensorState | None) -> float:
        return state.exposure_time_s if state is not None else self.cam.sensor.exposure_time_s

    def linear(self, st: WorldState, seed: int, state: SensorState | None = None, spp: int | None = None,
               states_at=None) -> np.ndarray:
        """The frame (H, W, 3) float32 at the sensor: one render, or with motion blur the
        mean of ``motion_blur_subframes`` renders spread over the exposure (the one the
        sensor state says auto-exposure chose). A dataset's exposure is centred on
        ``st.t`` (clamped at t = 0) and its sub-frame poses come from the scenario's
        approach; ``states_at(times)`` (the closed loop's) gives them instead from a
        simulated flight, over an exposure that ENDS at ``st.t`` (the flight cannot see
        its future)."""
        n = self.cam.motion_blur_subframes
        if self.cam.row_readout_s > 0.0:
            return self._rolling(st, seed, state, spp, states_at)
        if n <= 0:
            return self.renderer.render(st, seed, spp)
        return self.renderer.render_exposure(st, self._exposure_states(st.t, state, states_at), seed, spp)

    def _exposure_times(self, t, state: SensorState | None, clamp: bool) -> np.ndarray:
        """(len(t), n) the sub-frame times of exposures at frame times ``t`` (see
        :meth:`linear`: centred on t and clamped at 0 for a dataset, ``clamp``; ending at
        t for the closed loop); one column, t itself, without motion blur."""
        n, te = self.cam.motion_blur_subframes, self.exposure_time_s(state)
        t = np.asarray(t, dtype=float)[:, None]
        if n <= 0:
            return np.maximum(t, 0.0) if clamp else t
        if clamp:
            return np.maximum(t + ((np.arange(n) + 0.5) / n - 0.5) * te, 0.0)
        return t - te + (np.arange(n) + 0.5) / n * te

    def _exposure_states(self, t: float, state: SensorState | None, states_at=None) -> list:
        """The sub-frame states of the exposure at ``t`` (:meth:`_exposure_times`)."""
        return self._states(self._exposure_times([t], state, clamp=states_at is None)[0], states_at)

    def _states(self, times: np.ndarray, states_at=None) -> list:
        """WorldStates at ``times``: the scenario's scripted ones (a dataset, in one pass
        over the trajectory) or the flown ones from ``states_at`` (the closed loop)."""
        return world_states(self.renderer.scenario, times) if states_at is None else states_at(times)

    def _rolling(self, st: WorldState, seed: int, state, spp, states_at) -> np.ndarray:
        """A rolling-shutter frame (render/shutter.py): each band at its centre row's
        time, the row reference the frame's centre (datasets) or its last row (the
        closed loop, ``states_at`` given)."""
        from .shutter import DENOISE_CONTEXT_ROWS, row_bands, row_offsets_s

        r, cam = self.renderer, self.cam
        ctx = DENOISE_CONTEXT_ROWS if r.render_cfg.denoise != "none" else 0
        bands = row_bands(cam.height_px, cam.rolling_shutter_bands, r.lens, r.render_size[1], ctx)
        ref = "centre" if states_at is None else "last"
        t_bands = st.t + row_offsets_s([b.centre_row for b in bands], cam.height_px, cam.row_readout_s, ref)
        times = self._exposure_times(t_bands, state, clamp=states_at is None)      # (bands, n)
        flat = self._states(times.ravel(), states_at)
        k = times.shape[1]
        return r.render_rolling(st, [(b, flat[i * k:(i + 1) * k]) for i, b in enumerate(bands)], seed, spp)

    def deliver(self, linear: np.ndarray, state: SensorState | None, rng: np.random.Generator) -> Delivered:
        if not self.physical:  # the ideal camera: 8-bit sRGB only
            X = self.metering.exposure
            srgb = self.sensor.deliver(linear, X, rng)
            rec = ({"model": "ideal", "white_balance": [float(w) for w in self.metering.white_balance]}
                   if self.renderer.spectral else None)
            return Delivered(srgb, None, float(X), rec, None)
        cap = self.sensor.capture(linear, state, rng)
        nxt = self.sensor.next_state(cap, self.rate_hz)
        rec = {"model": "physical", "exposure_time_s": state.exposure_time_s, "gain": state.gain,
               "exposure_factor": [float(x) for x in cap.exposure_factor],
               "white_balance": [float(w) for w in self.sensor.wb], "metered": cap.metered,
               "next": {"exposure_time_s": nxt.exposure_time_s, "gain": nxt.gain}}
        return Delivered(cap.srgb8, cap.png16, float(cap.exposure_factor[1]), rec, nxt)


def _state_of(d: dict | None) -> SensorState | None:
    return None if d is None else SensorState(float(d["exposure_time_s"]), float(d["gain"]))


# ---------------------------------------------------------------- rendering work
# This module's part of the worker process's cache (runtime.executor.worker_cache): the
# renderer of the sequence the worker last rendered, its world states and the exposure
# states it knows. One object for the process's life, so clearing it (tests do) is seen.
_worker_cache: dict = worker_cache().setdefault("alight.render.dataset", {})


def render_frames(out_dir: str, cfg_toml: str, seq_index: int, ks: list[int], threads: int = 1,
                  sensor_states: dict | None = None) -> list[str]:
    """Render frames ``ks`` of sequence ``seq_index``; write their images (atomically);
    return their record lines, in the order of ``ks``.

    A dataset's task (runs in executor workers, or in-process for one worker). A frame
    whose EXR is already on disk (a run killed after writing its images but before its
    record) is not rendered again: its delivered images and record are made from that
    EXR, the same bytes. ``sensor_states``: frame index in the sequence -> the exposure
    state ({exposure_time_s, gain}) it starts with, known from the manifest on resume
    (auto-exposure only; module doc).
    """
    from .imageio import read_exr, write_exr, write_png

    cfg = _config.loads_toml(DatasetConfig, cfg_toml)
    seq = expand(cfg)[seq_index]
    r, camera, states, known = _sequence_renderer(cfg_toml, seq, threads)
    for k, d in (sensor_states or {}).items():
        known.setdefault(int(k), _state_of(d))
    out = Path(out_dir)

    def state_before(k: int) -> SensorState | None:
        if not camera.auto_exposure:
            return camera.initial_state()
        if k in known:
            return known[k]
        j = max([m for m in known if m < k], default=0)
        state = known.get(j) or camera.initial_state()
        for m in range(j, k):  # replay: EXR on disk if there, else render
            i = seq.first_frame + m
            exr = out / f"exr/{i:06d}.exr"
            img = read_exr(exr) if exr.is_file() else camera.linear(states[m], mitsuba_seed(cfg.seed, i), state)
            state = camera.deliver(img, state, frame_rng(cfg.seed, i)).next_state
            known[m + 1] = state
        return state

    lines = []
    for k in ks:
        i = seq.first_frame + k
        seed = mitsuba_seed(cfg.seed, i)
        state = state_before(k)
        exr = out / f"exr/{i:06d}.exr"
        on_disk = exr.is_file()
        if on_disk:
            img = read_exr(exr)
            r.set_state(states[k])  # the ground truth's ray tests need the frame's poses
        else:
            img = camera.linear(states[k], seed, state)
        d = camera.deliver(img, state, frame_rng(cfg.seed, i))
        if d.next_state is not None:
            known[k + 1] = d.next_state
        rec = frame_record(r, seq, k, states[k], seed, d.exposure, sensor=d.sensor, png16=d.png16 is not None)
        if not on_disk:
            write_exr(out / rec.exr, img)
        if d.png16 is not None:
            write_png(out / rec.png16, d.png16)
        write_png(out / rec.png, d.srgb8)
        lines.append(rec.to_json())
    return lines


def _sequence_renderer(cfg_toml: str, seq: Sequence, threads: int):
    """``(renderer, camera, world states, known exposure states)`` of ``seq``, kept in the
    worker's cache while the worker renders the same sequence (one scene build and kernel
    compile per sequence and worker, not per task)."""
    from .scene import SceneRenderer

    key = (cfg_toml, seq.index, threads)
    if _worker_cache.get("key") != key:
        _worker_cache.clear()  # one renderer at a time: free the previous sequence's
        r = SceneRenderer(seq.config.scenario, seq.config.camera, seq.config.render, threads=threads)
        _worker_cache.update(key=key, renderer=r, camera=SequenceCamera(r, seq.config.rate_hz),
                             states=world_states(seq.config.scenario, seq.times()), known={})
    c = _worker_cache
    return c["renderer"], c["camera"], c["states"], c["known"]


def render_single(cfg: DatasetConfig, sequence: int, frame: int, spp: int | None = None, threads: int | None = None,
                  replay_auto_exposure: bool = True):
    """One frame as a dataset would render it (for ``alight render``): returns
    ``(linear (H, W, 3) float32, Delivered, FrameRecord)``.

    With auto-exposure the frame's exposure depends on the frames before it: they are
    rendered first (``frame`` renders more, at ``spp``) unless ``replay_auto_exposure`` is
    False, when the frame starts from the metered exposure. Raises ConfigError for an
    out-of-range ``sequence`` or ``frame``."""
    from .scene import SceneRenderer

    seqs = expand(cfg)
    if not 0 <= sequence < len(seqs):
        raise ConfigError("--sequence", f"{sequence} is out of range (0..{len(seqs) - 1})")
    seq = seqs[sequence]
    if not 0 <= frame < seq.n_frames:
        raise ConfigError("--frame", f"{frame} is out of range (0..{seq.n_frames - 1})")
    r = SceneRenderer(seq.config.scenario, seq.config.camera, seq.config.render, threads=threads)
    camera = SequenceCamera(r, seq.config.rate_hz)
    ks = list(range(frame + 1)) if (camera.auto_exposure and replay_auto_exposure) else [frame]
    states = world_states(seq.config.scenario, seq.times()[ks])
    state = camera.initial_state()
    for j, k in enumerate(ks):
        i = seq.first_frame + k
        seed = mitsuba_seed(cfg.seed, i)
        img = camera.linear(states[j], seed, state, spp)
        d = camera.deliver(img, state, frame_rng(cfg.seed, i))
        if k != frame:
            state = d.next_state
    rec = frame_record(r, seq, frame, states[-1], mitsuba_seed(cfg.seed, seq.first_frame + frame), d.exposure,
                       sensor=d.sensor, png16=d.png16 is not None)
    return img, d, rec


# ---------------------------------------------------------------- the dataset
class DatasetExistsError(RuntimeError):
    pass


def dataset_meta(cfg: DatasetConfig, seqs: list[Sequence]) -> dict:
    from .backend import choose_variant, versions

    import cv2

    try:
        import colour

        colour_v = colour.__version__
    except Exception:  # pragma: no cover
        colour_v = "unknown"
    return {
        "schema_version": SCHEMA_VERSION,
        "name": cfg.name,
        "seed": cfg.seed,
        "config": _config.to_dict(cfg),
        "camera": camera_meta(cfg.camera),
        "delivered": delivered_entry(cfg.camera.sensor.delivers_png16, cfg.camera.sensor.bit_depth,
                                     camera_label(cfg.camera)),
        "variant": choose_variant(cfg.render.variant, spectral=cfg.camera.model == "spectral").variant,
        "frames": sum(s.n_frames for s in seqs),
        "sequences": [{"index": s.index, "first_frame": s.first_frame, "n_frames": s.n_frames,
                       "overrides": {k: v for k, v in s.overrides},
                       "pad": [dataclasses.asdict(t) for t in pad_design(s.config.scenario.tag).tags]} for s in seqs],
        "software": {"alight": _alight_version(), **versions(), "numpy": np.__version__, "opencv": cv2.__version__,
                     "colour-science": colour_v, "python": _platform.python_version()},
    }


def camera_label(cam: CameraConfig) -> str:
    """How every output names the camera: its sensor ("ideal camera (no noise)" or
    "physical sensor (...)", ``render.sensor.sensor_label``), then the spectral curves
    and the lens when used."""
    lens = make_lens(cam)
    parts = [sensor_label(cam.sensor.model, cam.sensor.exposure, cam.sensor.bit_depth),
             f"spectral {cam.sensitivities}" if cam.model == "spectral" else "",
             "lens distortion" if lens is not None and lens.distorts else "",
             "vignetting" if cam.vignetting > 0 else "",
             f"rolling shutter {cam.row_readout_s * 1e6:g} us/row" if cam.row_readout_s > 0 else ""]
    return ", ".join(p for p in parts if p)


def camera_meta(cam: CameraConfig) -> dict:
    """dataset.json's ``camera``: intrinsics, lens, sensor and (spectral) the channel
    sensitivities with their peaks and the invariant's alpha (``channel_peaks_nm``
    {"R", "G", "B"} is what detectors read; None for the RGB camera)."""
    lens = make_lens(cam)
    out = {"width_px": cam.width_px, "height_px": cam.height_px, "fov_deg": cam.fov_deg,
           "K": intrinsics(cam).tolist(), "pixel_convention": "opencv: integer coordinates are pixel centres",
           "dist_coeffs": [float(c) for c in cam.distortion], "model": camera_label(cam),
           "camera_model": cam.model, "lens": lens_meta(cam),
           "sensor": sensor_meta(cam.sensor, camera_responsivity(cam) if cam.sensor.model == "physical" else None),
           "motion_blur_subframes": cam.motion_blur_subframes,
           "shutter": shutter_meta(cam.height_px, cam.row_readout_s, cam.rolling_shutter_bands),
           # The RGB renderer has no spectral channel sensitivities, so no peak
           # wavelengths: detectors estimate the invariant's a from the images.
           "channel_peaks_nm": None, "alpha": None, "sensitivities": None}
    if lens is not None and lens.distorts:
        out["render_size_px"] = list(lens.render_size)
    if cam.model == "spectral":
        s = camera_sensitivities(cam.sensitivities, cam.narrowband_peaks_nm, cam.narrowband_fwhm_nm)
        out.update(channel_peaks_nm=s.peaks_dict(), alpha=s.alpha, sensitivities=s.name,
                   sensitivities_source=s.source, sensitivities_sha256=s.sha256,
                   channel_centroid_nm=[float(x) for x in s.centroid_nm],
                   channel_bandwidth_nm=[float(x) for x in s.bandwidth_nm],
                   channel_order=["R", "G", "B"],
                   channel_definition="integral S_c(l) L(l) dl / integral S_c(l) dl (band-averaged spectral radiance)")
    return out


def _alight_version() -> str:
    from .. import __version__

    return __version__


def _valid_done_lines(out: Path, n_total: int) -> dict[int, str]:
    """Frame index -> record line for frames fully on disk (line and both images).

    Records are appended with one ``write()`` each, so only the LAST line can be torn (a
    killed run's, with no newline after it): it is dropped. Any other line that does not
    parse, or names a frame outside the dataset, means the manifest was damaged: an
    InputError names the file and line, and nothing is changed or re-rendered."""
    path = out / "frames.jsonl"
    if not path.exists():
        return {}
    lines = path.read_text().split("\n")   # the last element: after the final newline ('' if intact)
    done = {}
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = FrameRecord.from_json(line)
        except Exception as e:  # noqa: BLE001 - any parse failure
            if i == len(lines) - 1:
                continue  # the torn last line of a killed run
            raise InputError(f"{path}:{i + 1}: unparsable frame record ({type(e).__name__}: {e}); the manifest is "
                             f"damaged: repair or delete that line (its frame is then rendered again); nothing was "
                             f"changed") from e
        if not 0 <= rec.frame < n_total:
            raise InputError(f"{path}:{i + 1}: frame {rec.frame} is outside this dataset's 0..{n_total - 1}; the "
                             f"manifest is damaged or from another config: nothing was changed")
        if ((out / rec.exr).is_file() and (out / rec.png).is_file()
                and (rec.png16 is None or (out / rec.png16).is_file())):
            done[rec.frame] = line
    return done


def _clear_dataset_files(out: Path) -> None:
    for sub in ("exr", "png", "png16"):
        for f in (out / sub).glob("*"):
            f.unlink()
    (out / "frames.jsonl").unlink(missing_ok=True)


def generate(cfg: DatasetConfig, out_dir, workers: int = 1, overwrite: bool = False, progress: bool = True,
             scheduler: str | None = None, scheduler_file: str | None = None) -> dict:
    """Render the dataset ``cfg`` into ``out_dir``, resuming what is already there.

    Work runs on the executor (``runtime.executor``): ``workers`` local processes (1:
    in this process), or the workers of the dask scheduler at ``scheduler``
    ("tcp://HOST:PORT") / in ``scheduler_file``, which must see ``out_dir`` at the same
    path (a shared file system): each task writes its frames' images there itself.
    With a scheduler ``workers`` only sizes the tasks. Returns a summary dict. Raises
    DatasetExistsError when ``out_dir`` holds a dataset of a different config (unless
    ``overwrite``), RuntimeError when a render task failed (after the others finished).
    """
    from tqdm import tqdm

    from ..runtime import atomic_write_text, remove_stale_temps

    executor = ExecutorConfig(workers=max(1, workers), scheduler=scheduler, scheduler_file=scheduler_file)
    out = Path(out_dir)
    seqs = expand(cfg)
    n_total = sum(s.n_frames for s in seqs)
    meta = dataset_meta(cfg, seqs)
    cfg_toml = _config.dumps_toml(cfg)
    _prepare_folder(out, cfg, meta["variant"], overwrite)
    out.mkdir(parents=True, exist_ok=True)
    done = _valid_done_lines(out, n_total)   # first: a damaged manifest stops the run before any write
    remove_stale_temps(out)   # half-written files of a killed run (a SIGKILL skips their clean-up)
    atomic_write_text(out / "dataset.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")
    atomic_write_text(out / "config.toml", cfg_toml)

    # Keep only complete records: rewrite the manifest before appending.
    atomic_write_text(out / "frames.jsonl", "".join(done[i] + "\n" for i in sorted(done)))
    todo = [(s.index, [k for k in range(s.n_frames) if s.first_frame + k not in done]) for s in seqs]
    todo = [(s, ks) for s, ks in todo if ks]
    n_todo = sum(len(ks) for _, ks in todo)
    bar = tqdm(total=n_total, initial=n_total - n_todo, unit="frame", desc=f"dataset {cfg.name}",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    # Workers render with the variant this machine chose (and dataset.json records): a
    # worker elsewhere that cannot fails its tasks rather than mixing renders.
    task_toml = _config.dumps_toml(_config.replace_path(cfg, "render.variant", meta["variant"]))
    try:
        interrupted = _render_todo(out, task_toml, seqs, todo, done, executor, bar)
    finally:
        bar.close()
    done = _valid_done_lines(out, n_total)
    if interrupted:
        print(f"interrupted: {len(done)} of {n_total} frames are on disk; run the same command again to resume",
              file=sys.stderr)
        raise KeyboardInterrupt
    if len(done) != n_total:  # pragma: no cover - a task failed; its error was raised already
        raise RuntimeError(f"only {len(done)} of {n_total} frames were written")
    atomic_write_text(out / "frames.jsonl", "".join(done[i] + "\n" for i in sorted(done)))
    return summarize(out)


def _prepare_folder(out: Path, cfg: DatasetConfig, variant: str, overwrite: bool) -> None:
    """Make ``out`` ready for ``cfg``: keep the frames of the same dataset (to resume),
    clear another dataset's or an unknown folder's files with ``overwrite``, else raise
    DatasetExistsError. ``variant``: the Mitsuba variant this machine renders with."""
    meta_path = out / "dataset.json"
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except json.JSONDecodeError:
            old = None
        same = old is not None and _same_config(old.get("config"), cfg)
        if same and old.get("variant") != variant:
            # Resuming with another Mitsuba variant (another machine: cuda/llvm/scalar)
            # would mix renders in one dataset.
            raise DatasetExistsError(f"{out} was rendered with Mitsuba variant {old.get('variant')!r} but this machine "
                                     f"would use {variant!r}; set [render] variant = {old.get('variant')!r} to "
                                     f"resume, or use --overwrite")
        if not same and not overwrite:
            raise DatasetExistsError(f"{out} already holds a dataset with a different config; "
                                     f"use --overwrite to replace it, or choose another --out")
        if not same:
            _clear_dataset_files(out)
    elif out.exists() and not out.is_dir():
        raise DatasetExistsError(f"{out} is a file, not a folder; choose another --out")
    elif out.exists() and any(out.iterdir()):
        if not overwrite:
            raise DatasetExistsError(f"{out} exists and is not an alight dataset; use --overwrite or choose another --out")
        _clear_dataset_files(out)  # never reuse frames of an unknown run


def _render_todo(out: Path, task_toml: str, seqs: list[Sequence], todo, done: dict[int, str],
                 executor: ExecutorConfig, bar) -> bool:
    """Render the missing frames ``todo`` [(sequence, [k])] as executor tasks, appending
    each finished task's records to frames.jsonl; True when Ctrl-C stopped it (the
    frames on disk stay). Raises RuntimeError when a task failed, after the others."""
    from ..runtime import is_interrupt

    states = {s: _resume_states(seqs[s], ks, done) for s, ks in todo}
    batches = {}
    for s, ks in _batches(seqs, todo, executor.workers):
        args = (str(out), task_toml, s, ks, 1, states[s])
        batches[_task_key(args)] = args
    if not (executor.scheduler or executor.scheduler_file):
        # No more local workers than tasks (one task: in this process, no cluster to start).
        executor = dataclasses.replace(executor, workers=max(1, min(executor.workers, len(batches))))
    failed: list[TaskOutcome] = []
    fd = os.open(out / "frames.jsonl", os.O_WRONLY | os.O_APPEND)

    def on_outcome(o: TaskOutcome):
        if not o.ok:
            failed.append(o)
            return
        for line in o.result:
            os.write(fd, (line + "\n").encode())  # one write() per record: never a torn line
        bar.update(len(o.result))

    try:
        run_tasks([Task(k, render_frames, a) for k, a in batches.items()], executor, on_outcome)
    except BaseException as e:  # noqa: BLE001
        # Ctrl-C, also when Mitsuba re-raised it from inside a render as another exception.
        if not is_interrupt(e):
            raise
        return True
    finally:
        os.close(fd)
    if failed:
        _, _, s, ks, _, _ = batches[failed[0].key]
        where = f" on {failed[0].worker}" if failed[0].worker else ""
        raise RuntimeError(f"{len(failed)} of {len(batches)} render tasks failed; the first (sequence {s}, frames "
                           f"{ks[0]}-{ks[-1]}){where}: {failed[0].error}\n{failed[0].traceback or ''}")
    return False


def _batches(seqs: list[Sequence], todo, workers: int) -> list[tuple[int, list[int]]]:
    """The tasks' (sequence, frames): whole sequences, split so every worker has work, at
    most ~2 pieces per worker per sequence (each piece a worker takes after another
    sequence's pays a scene build and kernel compile); an auto-exposure sequence is one
    task, in order (its frames depend on the ones before). A frame's record reaches
    frames.jsonl when its task ends; a killed run loses the records, not the EXRs, of
    the tasks it was running (render_frames delivers such frames from their EXRs)."""
    n_seq = len(todo)
    pieces = max(1, -(-2 * workers // n_seq)) if n_seq < 2 * workers else 1
    out = []
    for s, ks in todo:
        step = len(ks) if _auto_exposure(seqs[s].config) else -(-len(ks) // pieces)
        out += [(s, ks[j:j + step]) for j in range(0, len(ks), step)]
    return out


def _task_key(args: tuple) -> str:
    """A task's identity: the hash of everything it is given."""
    import hashlib

    return "frames-" + hashlib.sha256(json.dumps(args, sort_keys=True).encode()).hexdigest()[:24]


def _same_config(old: dict | None, cfg: DatasetConfig) -> bool:
    """Is the config recorded in an existing dataset.json ``cfg``? Keys added to alight
    since it was written take their defaults (so older datasets still resume), except a
    missing ``camera.sensor``, which was the ideal camera."""
    if not isinstance(old, dict):
        return False
    cam = old.get("camera")
    if isinstance(cam, dict) and "sensor" not in cam:
        # Written before the sensor model existed: that camera was the ideal one (the
        # physical sensor became the default later), not today's default.
        old = {**old, "camera": {**cam, "sensor": {"model": "ideal"}}}
    try:
        return _config.from_dict(DatasetConfig, old) == cfg
    except (ConfigError, TypeError, ValueError):
        return False


def _auto_exposure(c: DatasetConfig) -> bool:
    return c.camera.sensor.model == "physical" and c.camera.sensor.exposure == "auto"


def _resume_states(seq: Sequence, ks: list[int], done: dict[int, str]) -> dict | None:
    """Auto-exposure: frame k -> its exposure from the record of frame k-1, where that
    frame is done and k is not (the records' ``sensor.next``)."""
    if not _auto_exposure(seq.config):
        return None
    out = {}
    for k in ks:
        prev = done.get(seq.first_frame + k - 1) if k > 0 else None
        if prev is not None:
            nxt = (json.loads(prev).get("sensor") or {}).get("next")
            if nxt is not None:
                out[k] = {"exposure_time_s": float(nxt["exposure_time_s"]), "gain": float(nxt["gain"])}
    return out


# ---------------------------------------------------------------- summaries
def summarize(dataset_dir) -> dict:
    """Frames, sequences, tag visibility and the shadow-fraction histogram of a dataset."""
    from .manifest import delivered_of, read_dataset_meta

    meta = read_dataset_meta(dataset_dir)
    recs = read_frames(dataset_dir)
    tags = [t for r in recs for t in r.tags]
    vis = [t for t in tags if t.visible]
    edges = np.linspace(0.0, 1.0, 11)
    hist, _ = np.histogram([t.shadow_fraction for t in vis], bins=edges)
    by_level = {}
    for t in tags:
        d = by_level.setdefault(f"{t.family}:{t.tag_id}", {"frames": 0, "visible": 0, "side_px": []})
        d["frames"] += 1
        d["visible"] += int(t.visible)
        if t.visible:
            d["side_px"].append(t.side_px)
    for d in by_level.values():
        s = d.pop("side_px")
        d["side_px_range"] = [float(min(s)), float(max(s))] if s else None
    return {
        "dataset": str(dataset_dir), "name": meta.get("name"), "frames": len(recs), "expected_frames": meta.get("frames"),
        "sequences": len(meta.get("sequences", [])), "variant": meta.get("variant"),
        "resolution": [meta["camera"]["width_px"], meta["camera"]["height_px"]],
        "camera": delivered_of(meta)["camera"], "delivered": delivered_of(meta),
        "tags": by_level,
        "shadow_fraction_histogram": {"edges": edges.tolist(), "counts": hist.tolist()},
    }


def format_summary(s: dict) -> str:
    from .manifest import delivered_text

    lines = [f"dataset {s['name']} at {s['dataset']}: {s['frames']}/{s['expected_frames']} frames, "
             f"{s['sequences']} sequences, {s['resolution'][0]}x{s['resolution'][1]}, variant {s['variant']}",
             f"  camera: {delivered_text(s['delivered'])}"]
    for k, d in s["tags"].items():
        rng = d["side_px_range"]
        rng_txt = f", side {rng[0]:.0f}-{rng[1]:.0f} px" if rng else ""
        lines.append(f"  tag {k}: visible in {d['visible']}/{d['frames']} frames{rng_txt}")
    h = s["shadow_fraction_histogram"]
    total = max(1, sum(h["counts"]))
    lines.append("  shadow fraction of visible tags:")
    for lo, hi, c in zip(h["edges"][:-1], h["edges"][1:], h["counts"]):
        lines.append(f"    [{lo:.1f}, {hi:.1f}{']' if hi == 1.0 else ')'} {c:5d} {'#' * int(round(40 * c / total))}")
    return "\n".join(lines)
