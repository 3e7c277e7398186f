"""Datasets: a config -> sequences of rendered frames with exact ground truth on disk.

Folder layout (README "Dataset format")::

    dataset.json      schema version, resolved config, seed, intrinsics, variant, versions, sequences
    config.toml       the resolved config as TOML (re-runnable with --config)
    frames.jsonl      one FrameRecord per line, appended atomically as frames finish,
                      rewritten sorted by frame index when the run completes
    exr/000000.exr    linear radiance (float32 RGB)
    png/000000.png    the delivered image (8-bit sRGB)

Determinism: every frame is rendered with ONE Dr.Jit thread (with more, parallel
accumulation order changes results by ~1e-7) and a Mitsuba seed derived from
(run seed, frame index), and work is spread over ``workers`` processes, so the same
config and seed give byte-identical files whatever the worker count, and a resumed run
ends byte-identical to an uninterrupted one.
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
from typing import Any, Callable

import numpy as np

from .. import config as _config
from ..config import ConfigError, param
from ..scenes import tags as _tags
from ..scenes.scenario import ScenarioConfig, WorldState, pad_design, world_states
from .camera import CameraConfig, intrinsics, project
from .manifest import SCHEMA_VERSION, FrameRecord, TagTruth, read_frames
from .scene import RenderConfig

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"


@dataclass(frozen=True)
class SweepAxis:
    key: str = param("", doc="dotted config key to vary, e.g. 'scenario.sun.elevation_deg'")
    values: tuple[Any, ...] = param((), min_len=1, doc="values it takes; sequences are the product of all axes")


@dataclass(frozen=True)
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
        n = frames_per_sequence(c)
        out.append(Sequence(s, tuple(combo), c, first, n))
        first += n
    return out


def load_config(preset: str | None = None, config_file: str | None = None) -> DatasetConfig:
    if (preset is None) == (config_file is None):
        raise ConfigError("", "give exactly one of --preset NAME or --config FILE.toml")
    if preset is not None:
        path = PRESET_DIR / f"{preset}.toml"
        if not path.is_file():
            raise ConfigError("", f"unknown preset {preset!r}; presets: {', '.join(list_presets())}")
        cfg = _config.load_toml(DatasetConfig, path)
    else:
        cfg = _config.load_toml(DatasetConfig, config_file)
    expand(cfg)  # every override checked before anything renders
    return cfg


def list_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def mitsuba_seed(run_seed: int, frame: int) -> int:
    return int(np.random.SeedSequence([int(run_seed), int(frame)]).generate_state(1, dtype=np.uint32)[0])


def frame_rng(run_seed: int, frame: int) -> np.random.Generator:
    """Generator for the sensor model of one frame (independent of worker scheduling)."""
    return np.random.default_rng(np.random.SeedSequence([int(run_seed), int(frame), 1]))


# ---------------------------------------------------------------- ground truth
def _mat(T) -> list:
    return [[float(x) for x in row] for row in np.asarray(T)]


def tag_truths(renderer, st: WorldState) -> tuple[TagTruth, ...]:
    """Ground truth of every tag level for the renderer's current pose ``st``."""
    K = renderer.K
    W, H = renderer.camera.width_px, renderer.camera.height_px
    T_CW = np.linalg.inv(st.T_WC)
    out = []
    for level, spec in enumerate(renderer.design.tags):
        T_CF = T_CW @ st.T_WF
        p_C = _tags.tag_corners_F(spec) @ T_CF[:3, :3].T + T_CF[:3, 3]
        front = bool(np.all(p_C[:, 2] > 1e-3))
        corners = project(K, p_C) if front else None
        in_frame = front and bool(np.all((corners >= -0.5) & (corners <= np.array([W - 0.5, H - 0.5]))))
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1))) if front else 0.0
        vis = renderer.visible_fraction(st, spec) if in_frame else 0.0
        out.append(TagTruth(
            family=spec.family, tag_id=int(spec.tag_id), size=float(spec.size), level=level,
            corners_px=None if corners is None else [[float(u), float(v)] for u, v in corners],
            T_CF=_mat(T_CF), in_frame=in_frame, visible=bool(in_frame and vis >= 0.99), visible_fraction=vis,
            side_px=side, shadow_fraction=renderer.shadow_fraction(st, spec),
        ))
    return tuple(out)


def frame_record(renderer, seq: Sequence, k: int, st: WorldState, seed: int, exposure: float) -> FrameRecord:
    i = seq.first_frame + k
    ps = st.platform
    return FrameRecord(
        frame=i, sequence=seq.index, index_in_sequence=k, t=float(st.t), mitsuba_seed=seed,
        exr=f"exr/{i:06d}.exr", png=f"png/{i:06d}.png",
        T_WB=_mat(st.T_WB), T_WC=_mat(st.T_WC), T_WP=_mat(st.T_WP),
        platform={"x": ps.x, "y": ps.y, "theta": ps.theta, "v": ps.v, "omega": ps.omega},
        sun={"direction_W": [float(x) for x in st.d_sun_W], "elevation_deg": st.sun_elevation_deg,
             "azimuth_deg": st.sun_azimuth_deg},
        exposure=float(exposure), tags=tag_truths(renderer, st),
    )


# ---------------------------------------------------------------- rendering work
_worker_cache: dict = {}  # per worker process: the renderer of the sequence it last rendered


def render_frames(out_dir: str, cfg_toml: str, seq_index: int, ks: list[int], emit: Callable[[str], None] | None = None,
                  threads: int = 1) -> list[str]:
    """Render frames ``ks`` of sequence ``seq_index``; write their images; return record lines.

    Runs in worker processes (and in-process for one worker). ``emit`` is called with
    each record line as soon as its images are on disk.
    """
    from .imageio import write_exr, write_png
    from .scene import SceneRenderer
    from .sensor import IdealSensor

    cfg = _config.loads_toml(DatasetConfig, cfg_toml)
    seq = expand(cfg)[seq_index]
    key = (cfg_toml, seq_index)
    if _worker_cache.get("key") != key:
        _worker_cache.clear()
        r = SceneRenderer(seq.config.scenario, seq.config.camera, seq.config.render, threads=threads)
        _worker_cache.update(key=key, renderer=r, exposure=r.metering_exposure(),
                             states=world_states(seq.config.scenario, seq.times()))
    r, exposure, states = _worker_cache["renderer"], _worker_cache["exposure"], _worker_cache["states"]
    sensor = IdealSensor()
    out = Path(out_dir)
    lines = []
    for k in ks:
        i = seq.first_frame + k
        seed = mitsuba_seed(cfg.seed, i)
        img = r.render(states[k], seed)
        rec = frame_record(r, seq, k, states[k], seed, exposure)
        write_exr(out / rec.exr, img)
        write_png(out / rec.png, sensor.deliver(img, exposure, frame_rng(cfg.seed, i)))
        line = rec.to_json()
        lines.append(line)
        if emit is not None:
            emit(line)
    return lines


def _worker_init(q):
    global _queue
    _queue = q


def _worker_task(out_dir, cfg_toml, seq_index, ks):
    render_frames(out_dir, cfg_toml, seq_index, ks, emit=_queue.put, threads=1)
    return len(ks)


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
        "camera": {"width_px": cfg.camera.width_px, "height_px": cfg.camera.height_px, "fov_deg": cfg.camera.fov_deg,
                   "K": intrinsics(cfg.camera).tolist(), "pixel_convention": "opencv: integer coordinates are pixel centres",
                   "model": "ideal: fixed exposure, 8-bit sRGB, no noise, no distortion",
                   # The RGB renderer has no spectral channel sensitivities, so no peak
                   # wavelengths: detectors estimate the invariant's a from the images.
                   "channel_peaks_nm": None},
        "variant": choose_variant(cfg.render.variant).variant,
        "frames": sum(s.n_frames for s in seqs),
        "sequences": [{"index": s.index, "first_frame": s.first_frame, "n_frames": s.n_frames,
                       "overrides": {k: v for k, v in s.overrides},
                       "pad": [dataclasses.asdict(t) for t in pad_design(s.config.scenario.tag).tags]} for s in seqs],
        "software": {"alight": _alight_version(), **versions(), "numpy": np.__version__, "opencv": cv2.__version__,
                     "colour-science": colour_v, "python": _platform.python_version()},
    }


def _alight_version() -> str:
    from .. import __version__

    return __version__


def _valid_done_lines(out: Path, n_total: int) -> dict[int, str]:
    """Frame index -> record line for frames fully on disk (line and both images)."""
    path = out / "frames.jsonl"
    if not path.exists():
        return {}
    done = {}
    for line in path.read_text().split("\n"):
        if not line.strip():
            continue
        try:
            rec = FrameRecord.from_json(line)
        except Exception:
            continue  # a partial last line from a killed run
        if 0 <= rec.frame < n_total and (out / rec.exr).is_file() and (out / rec.png).is_file():
            done[rec.frame] = line
    return done


def generate(cfg: DatasetConfig, out_dir, workers: int = 1, overwrite: bool = False, progress: bool = True) -> dict:
    """Render the dataset ``cfg`` into ``out_dir``, resuming what is already there.

    Returns a summary dict. Raises DatasetExistsError when ``out_dir`` holds a dataset
    of a different config (unless ``overwrite``).
    """
    from tqdm import tqdm

    from .imageio import atomic_write_text

    out = Path(out_dir)
    seqs = expand(cfg)
    n_total = sum(s.n_frames for s in seqs)
    meta = dataset_meta(cfg, seqs)
    meta_text = json.dumps(meta, indent=2, sort_keys=True) + "\n"
    cfg_toml = _config.dumps_toml(cfg)
    meta_path = out / "dataset.json"
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except json.JSONDecodeError:
            old = None
        same = old is not None and old.get("config") == meta["config"]
        if not same and not overwrite:
            raise DatasetExistsError(f"{out} already holds a dataset with a different config; "
                                     f"use --overwrite to replace it, or choose another --out")
        if not same:
            for sub in ("exr", "png"):
                for f in (out / sub).glob("*"):
                    f.unlink()
            (out / "frames.jsonl").unlink(missing_ok=True)
    elif out.exists() and any(out.iterdir()) and not overwrite:
        raise DatasetExistsError(f"{out} exists and is not an alight dataset; use --overwrite or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(meta_path, meta_text)
    atomic_write_text(out / "config.toml", cfg_toml)

    done = _valid_done_lines(out, n_total)
    # Keep only complete records: rewrite the manifest before appending.
    atomic_write_text(out / "frames.jsonl", "".join(done[i] + "\n" for i in sorted(done)))
    todo = [(s.index, [k for k in range(s.n_frames) if s.first_frame + k not in done]) for s in seqs]
    todo = [(s, ks) for s, ks in todo if ks]
    n_todo = sum(len(ks) for _, ks in todo)

    fd = os.open(out / "frames.jsonl", os.O_WRONLY | os.O_APPEND)

    def append(line: str):
        os.write(fd, (line + "\n").encode())  # one write() per record: never a torn line

    bar = tqdm(total=n_total, initial=n_total - n_todo, unit="frame", desc=f"dataset {cfg.name}",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    interrupted = False
    try:
        if n_todo and workers <= 1:
            for s, ks in todo:
                render_frames(str(out), cfg_toml, s, ks, emit=lambda line: (append(line), bar.update(1)), threads=1)
        elif n_todo:
            _run_pool(str(out), cfg_toml, todo, workers, lambda line: (append(line), bar.update(1)))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        os.close(fd)
        bar.close()
    done = _valid_done_lines(out, n_total)
    if interrupted:
        print(f"interrupted: {len(done)} of {n_total} frames are on disk; run the same command again to resume",
              file=sys.stderr)
        raise KeyboardInterrupt
    if len(done) != n_total:  # pragma: no cover - a worker failed; its error was raised already
        raise RuntimeError(f"only {len(done)} of {n_total} frames were written")
    atomic_write_text(out / "frames.jsonl", "".join(done[i] + "\n" for i in sorted(done)))
    return summarize(out)


def _run_pool(out_dir: str, cfg_toml: str, todo, workers: int, on_line):
    import multiprocessing as mp
    import queue as _q
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")  # Dr.Jit's threads do not survive fork
    q = ctx.Queue()
    # Chunks: whole sequences, split so every worker has work, at most ~2 chunks per
    # worker per sequence (each chunk pays one scene build + kernel compile).
    n_seq = len(todo)
    pieces = max(1, -(-2 * workers // n_seq)) if n_seq < 2 * workers else 1
    chunks = []
    for s, ks in todo:
        step = -(-len(ks) // pieces)
        chunks += [(s, ks[j:j + step]) for j in range(0, len(ks), step)]
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=(q,))
    try:
        pending = {ex.submit(_worker_task, out_dir, cfg_toml, s, ks) for s, ks in chunks}
        while pending:
            try:
                while True:
                    on_line(q.get(timeout=0.2))
            except _q.Empty:
                pass
            finished, pending = wait(pending, timeout=0, return_when=FIRST_COMPLETED)
            for f in finished:
                f.result()  # re-raise a worker's error
        try:
            while True:
                on_line(q.get(timeout=0.5))
        except _q.Empty:
            pass
    except BaseException:
        for p in list(getattr(ex, "_processes", {}).values()):
            p.terminate()
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


# ---------------------------------------------------------------- summaries
def summarize(dataset_dir) -> dict:
    """Frames, sequences, tag visibility and the shadow-fraction histogram of a dataset."""
    from .manifest import read_dataset_meta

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
        "tags": by_level,
        "shadow_fraction_histogram": {"edges": edges.tolist(), "counts": hist.tolist()},
    }


def format_summary(s: dict) -> str:
    lines = [f"dataset {s['name']} at {s['dataset']}: {s['frames']}/{s['expected_frames']} frames, "
             f"{s['sequences']} sequences, {s['resolution'][0]}x{s['resolution'][1]}, variant {s['variant']}"]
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
