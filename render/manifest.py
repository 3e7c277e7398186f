"""The dataset's per-frame ground truth as typed records, and their JSON form.

``frames.jsonl`` holds one :class:`FrameRecord` per line (see README "Dataset format").
Poses are 4x4 row-major nested lists; pixel coordinates follow the OpenCV pixel-centre
convention (``render.camera``). Reading needs no Mitsuba.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..config import InputError

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class TagTruth:
    """Ground truth of one tag (a nested pad has one per level) in one frame.

    ``corners_px`` (4, 2): the detected square's corners in the order of
    ``scenes.tags.tag_corners_F``, OpenCV pixel convention (valid even when outside
    the image, None when behind the camera); ``T_CF`` (4, 4) tag pose in the camera
    frame; ``in_frame``: all four corners inside the image and in front of the camera;
    ``visible``: in frame and the line of sight unobstructed (``visible_fraction``
    >= 0.99); ``side_px``: mean edge length of the projected square;
    ``shadow_fraction``: fraction of the printed tag area in the sun's shadow, from
    occlusion rays (not pixels). With a distorting lens ``corners_px`` are the
    distorted corners (as delivered) and ``corners_undistorted_px`` the ideal pinhole
    ones; without one the latter is None and not written. ``corners_model``: how the
    corners were projected when not at the frame's time alone (a rolling shutter:
    ``render.shutter.rolling_corners``); None (not written): at the frame's time."""

    family: str
    tag_id: int
    size: float
    level: int
    corners_px: list | None
    T_CF: list
    in_frame: bool
    visible: bool
    visible_fraction: float
    side_px: float
    shadow_fraction: float
    corners_undistorted_px: list | None = None
    corners_model: str | None = None

    def corners(self) -> np.ndarray | None:
        return None if self.corners_px is None else np.asarray(self.corners_px, dtype=float)


@dataclass(frozen=True)
class FrameRecord:
    """One frame: index, sequence, time [s], files, poses, platform state, sun, exposure, tags.

    Optional (written only when set, so datasets without them keep their bytes):
    ``sensor`` the frame's sensor state (exposure time, gain, white balance, auto-exposure
    metering and the next frame's exposure), ``png16`` the 16-bit linear image's path."""

    frame: int
    sequence: int
    index_in_sequence: int
    t: float
    mitsuba_seed: int
    exr: str
    png: str
    T_WB: list
    T_WC: list
    T_WP: list
    platform: dict
    sun: dict
    exposure: float
    tags: tuple[TagTruth, ...]
    sensor: dict | None = None
    png16: str | None = None

    _OPTIONAL = ("sensor", "png16")
    _TAG_OPTIONAL = ("corners_undistorted_px", "corners_model")

    def to_json(self) -> str:
        d = asdict(self)
        d["tags"] = [{k: v for k, v in asdict(t).items() if not (k in self._TAG_OPTIONAL and v is None)}
                     for t in self.tags]
        for k in self._OPTIONAL:
            if d[k] is None:
                del d[k]
        return json.dumps(d, separators=(",", ":"), sort_keys=True)

    @staticmethod
    def from_json(line: str) -> "FrameRecord":
        d = json.loads(line)
        d["tags"] = tuple(TagTruth(**t) for t in d["tags"])
        return FrameRecord(**d)


def read_frames(dataset_dir) -> list[FrameRecord]:
    """All complete frame records of a dataset, sorted by frame index.

    A trailing partial line (a run killed mid-write) is ignored; any other unreadable
    line is an error naming the file and line number.
    """
    path = Path(dataset_dir) / "frames.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no frames.jsonl (is {dataset_dir} an alight dataset?)")
    lines = path.read_text().split("\n")
    out = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(FrameRecord.from_json(line))
        except (json.JSONDecodeError, TypeError, KeyError) as e:
            if i == len(lines) - 1:  # last line without newline: killed mid-write
                break
            raise InputError(f"{path}:{i + 1}: corrupt frame record ({e})") from e
    return sorted(out, key=lambda r: r.frame)


class SchemaVersionError(InputError):
    """A dataset written by a newer alight whose format this one cannot read."""


def read_dataset_meta(dataset_dir) -> dict:
    """dataset.json of ``dataset_dir``. Older schema versions are read (what they lack
    takes its former meaning, e.g. :func:`delivered_of`); a NEWER one is refused with a
    :class:`SchemaVersionError` naming both versions, rather than misread."""
    path = Path(dataset_dir) / "dataset.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no dataset.json (is {dataset_dir} an alight dataset?)")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    version = meta.get("schema_version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InputError(f"{path}: schema_version must be a positive integer, got {version!r}")
    if version > SCHEMA_VERSION:
        raise SchemaVersionError(f"{path}: schema_version {version} is newer than this alight reads "
                                 f"(up to {SCHEMA_VERSION}); update alight to read this dataset")
    return meta


def delivered_of(meta: dict) -> dict:
    """What a dataset's camera delivers (dataset.json ``delivered``, see
    ``render.sensor.delivered_entry``). Datasets written before alight recorded it are
    read by their sensor entry: the physical sensor delivers its 16-bit linear image when
    it wrote one, the ideal camera 8-bit sRGB only (a noiseless 16-bit image it may have
    written is ground truth, not delivered)."""
    if "delivered" in meta:
        return meta["delivered"]
    from .sensor import delivered_entry, sensor_label

    sensor = (meta.get("camera") or {}).get("sensor") or {"model": "ideal"}
    model = sensor.get("model", "ideal")
    bits = int(sensor.get("bit_depth", 8))
    return delivered_entry(model == "physical" and bool(sensor.get("png16")), bits,
                           sensor_label(model, sensor.get("exposure"), bits))


def delivered_text(delivered: dict) -> str:
    """One line for humans: the camera and the image each detector input reads."""
    lin = delivered["linear"]
    lin_txt = ("png16/ 16-bit linear counts" if lin["source"] == "png16"
               else "png/ 8-bit sRGB decoded to linear")
    return f"{delivered['camera']}; delivers png/ 8-bit sRGB (gray) and {lin_txt} (invariant)"
