"""Scoring detector variants on a rendered dataset (``alight score``).

For each variant and frame: detections are matched to the ground-truth tags by
(family, id). A ground-truth tag counts for recall when ``visible``; a detection is
false when its id is none of the frame's pad tags, or when it lies more than
``match_px`` from the true corners of the tag with its id (wrong place), or when no tag
is visible at all. Matched detections give the corner RMSE [px] and, with a pose, the
translation error [m and % of range] and rotation error [deg] of ``T_CF``.

Input (``ScoreConfig.input``): ``delivered`` (the default) reads exactly what the
dataset's camera delivers (dataset.json ``delivered``): ``gray`` the 8-bit sRGB PNG,
``invariant`` the 16-bit linear PNG when the camera delivers one, else the 8-bit PNG
decoded to linear. ``oracle-radiance`` reads the EXR instead, the renderer's noiseless
linear radiance before any sensor (``gray``: its 8-bit sRGB at the frame's exposure,
without noise): ground truth for research, not what a camera gives, and labelled
"ORACLE" in every output. It is written to its own folder, ``<out_dir>/oracle-radiance/``,
so that oracle and delivered scores never share a summary, a table or a plot, and
``alight estimate <out_dir>`` never picks oracle detections up by accident.

Outputs in ``out_dir`` (or its ``oracle-radiance/``): ``<variant>.jsonl`` (one line per
frame, each with its ``input``), ``summary.json`` (``input`` at the top and per variant),
``summary.md`` (the table that is also printed) and ``plots/*.png`` (the input in every
title). A variant whose jsonl is complete for the same dataset, settings and input is
not scored again (rerun to resume an interrupted scoring).
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
from pathlib import Path

import numpy as np

from .. import config as _config
from ..config import InputError, configclass, param
from ..detector.invariant import alpha_from_peaks
from ..detector.pipeline import DetectorConfig, TagDetector, parse_variant
from ..render.imageio import read_exr, read_png
from ..render.manifest import FrameRecord, delivered_of, delivered_text, read_dataset_meta, read_frames
from ..render.sensor import IdealSensor, delivered_linear
from ..runtime import atomic_savefig, atomic_write_text, remove_stale_temps
from ..scenes import tags as _tags

SHADOW_BINS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0001)
SIDE_BINS = (0.0, 10.0, 20.0, 40.0, 80.0, 160.0, 1e9)
RANGE_BINS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 1e9)


ORACLE = "oracle-radiance"
INPUTS = ("delivered", ORACLE)


@configclass
class ScoreConfig:
    detector: DetectorConfig = DetectorConfig()
    match_px: float = param(10.0, gt=0.0, doc="a detection further than this (max corner distance) from its tag is false [px]")
    input: str = param("delivered", choices=INPUTS,
                       doc="'delivered': the images the dataset's camera delivers (dataset.json 'delivered'); "
                           "'oracle-radiance': the EXR, the renderer's noiseless radiance before the sensor "
                           "(ground truth, labelled ORACLE, written to <out>/oracle-radiance/)")


def input_label(cfg: ScoreConfig, delivered: dict) -> str:
    """How every output names what the detectors read."""
    if cfg.input == ORACLE:
        return ("ORACLE radiance input: exr/, the renderer's noiseless linear image before the sensor "
                "(not what the camera delivers)")
    return f"delivered images: {delivered_text(delivered)}"


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _pad_of(meta: dict, seq: int) -> _tags.PadDesign:
    tags = meta["sequences"][seq]["pad"]
    return _tags.PadDesign(tuple(_tags.TagSpec(t["family"], t["tag_id"], t["size"]) for t in tags))


def _alpha_of(meta: dict, cfg: DetectorConfig) -> float | None:
    if cfg.alpha is not None:
        return cfg.alpha
    peaks = meta.get("camera", {}).get("channel_peaks_nm")
    if peaks:
        return alpha_from_peaks(peaks["B"], peaks["G"], peaks["R"])
    return None  # estimated by entropy per sequence


@contextlib.contextmanager
def _cv2_threads(n: int):
    """OpenCV's thread count set to ``n`` for the block, the caller's restored after it.

    The score records' ``latency_s`` is defined as the single-thread detector latency
    (``alight estimate`` uses it as the detection delay), so :func:`score_variant` sets
    it itself for whoever calls it (CLI, tests, a notebook) rather than leaving it to
    the CLI, and restores it so that scoring leaves no process-wide trace."""
    import cv2

    prev = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(prev)


def score_frame(rec: FrameRecord, fd, match_px: float) -> dict:
    """Per-frame score of one variant's detections ``fd`` against ``rec``'s ground truth."""
    truths = {(t.family, t.tag_id): t for t in rec.tags}
    any_visible = any(t.visible for t in rec.tags)
    tags_out, n_false, matched = [], 0, {}
    for d in fd.detections:
        key = (d.family, d.tag_id)
        t = truths.get(key)
        if t is None or not any_visible or t.corners_px is None:
            n_false += 1
            continue
        err = np.linalg.norm(d.corners_px - t.corners(), axis=1)
        if err.max() > match_px or key in matched:
            n_false += 1  # far from its tag, or a second detection of one tag
            continue
        matched[key] = d
    for t in rec.tags:
        key = (t.family, t.tag_id)
        entry = {"family": t.family, "tag_id": t.tag_id, "level": t.level, "visible": t.visible,
                 "shadow_fraction": t.shadow_fraction, "side_px": t.side_px,
                 "range_m": float(np.linalg.norm(np.asarray(t.T_CF)[:3, 3])), "detected": key in matched}
        if key in matched:
            d = matched[key]
            err = d.corners_px - t.corners()
            entry["corner_rmse_px"] = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
            if d.T_CF is not None:
                T_true = np.asarray(t.T_CF)
                dt = float(np.linalg.norm(d.T_CF[:3, 3] - T_true[:3, 3]))
                entry["t_err_m"] = dt
                entry["t_err_pct"] = 100.0 * dt / max(entry["range_m"], 1e-9)
                entry["rot_err_deg"] = rotation_error_deg(d.T_CF[:3, :3], T_true[:3, :3])
        tags_out.append(entry)
    return {
        "frame": rec.frame, "sequence": rec.sequence, "t": rec.t, "readable": True,
        "sun_elevation_deg": rec.sun["elevation_deg"], "latency_s": fd.latency_s,
        "roi": None if fd.roi is None else [fd.roi.u0, fd.roi.v0, fd.roi.u1, fd.roi.v1],
        "scale": fd.scale, "alpha": fd.alpha, "n_false": n_false,
        "alpha_reference": rec.sun.get("alpha_shadow_cancelling"),
        "chosen": None if fd.chosen is None else [fd.chosen.family, fd.chosen.tag_id],
        "detections": [{"family": d.family, "tag_id": d.tag_id, "corners_px": d.corners_px.tolist(),
                        "hamming": d.hamming, "margin": d.margin,
                        "T_CF": None if d.T_CF is None else d.T_CF.tolist()} for d in fd.detections],
        "tags": tags_out,
    }


def score_variant(dataset_dir, variant: str, cfg: ScoreConfig, progress=None, meta: dict | None = None,
                  recs: list[FrameRecord] | None = None) -> list[dict]:
    """Per-frame records of one variant over a dataset (a detector per sequence), each
    detector reading ``cfg.input`` (module doc). ``meta``/``recs``: the dataset's
    already-read dataset.json and frames (read here if None)."""
    meta = read_dataset_meta(dataset_dir) if meta is None else meta
    recs = read_frames(dataset_dir) if recs is None else recs
    K = np.asarray(meta["camera"]["K"], dtype=float)
    v = parse_variant(variant)
    alpha = _alpha_of(meta, cfg.detector)
    delivered = delivered_of(meta)
    out, det, cur_seq, first = [], None, None, 0
    root = Path(dataset_dir)
    with _cv2_threads(1):  # latency is measured single-threaded
        for rec in recs:
            if rec.sequence != cur_seq:
                _note_alpha(out, first, det)
                det = TagDetector(v, cfg.detector, K, _pad_of(meta, rec.sequence), alpha=alpha)
                cur_seq, first = rec.sequence, len(out)
            out.append(_score_or_unreadable(root, rec, v, det, cfg, delivered))
            if progress is not None:
                progress.update(1)
    _note_alpha(out, first, det)
    return out


def _note_alpha(out: list[dict], first: int, det) -> None:
    """Put the sequence's estimate of the invariant's a (when it was estimated) on its
    first frame record, with its error against the dataset's shadow-cancelling a."""
    est = getattr(det, "alpha_estimate", None)
    if det is None or est is None or first >= len(out):
        return
    ref = out[first].get("alpha_reference")
    out[first]["alpha_estimate"] = est.to_json(reference=ref)


def _read_image(path: Path, name: str, dtype) -> np.ndarray:
    img = read_png(path)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != dtype:
        raise InputError(f"{name}: expected a {np.dtype(dtype).itemsize * 8}-bit RGB PNG, got {img.dtype} {img.shape}")
    return img


def _oracle_srgb8(exr: np.ndarray, rec: FrameRecord) -> np.ndarray:
    """The oracle radiance as 8-bit sRGB at the frame's exposure, white balance and
    per-channel exposure factors, without noise (what the ideal camera would deliver; for
    the RGB ideal camera exactly its PNG)."""
    if rec.sensor is None:
        return IdealSensor().deliver(exr, rec.exposure)
    gains = np.asarray(rec.sensor.get("white_balance", (1.0, 1.0, 1.0)), dtype=float)
    if "exposure_factor" in rec.sensor:  # physical sensor: its channels' own exposure
        ef = np.asarray(rec.sensor["exposure_factor"], dtype=float)
        gains = gains * ef / ef[1]
    return IdealSensor(gains).deliver(exr, rec.exposure)


def read_inputs(root: Path, rec: FrameRecord, invariant: bool, image_input: str,
                delivered: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(srgb8, linear)`` of one frame as a variant reads it (module doc): the delivered
    8-bit sRGB for grey detectors, the delivered linear image for the invariant, or with
    ``image_input = "oracle-radiance"`` both from the EXR. Raises OSError/ValueError naming
    the file that cannot be read."""
    if image_input == ORACLE:
        exr = read_exr(root / rec.exr)
        if exr.ndim != 3 or exr.shape[2] != 3:
            raise InputError(f"{rec.exr}: expected an RGB EXR, got shape {exr.shape}")
        return (None, exr) if invariant else (_oracle_srgb8(exr, rec), None)
    if not invariant:
        return _read_image(root / rec.png, rec.png, np.uint8), None
    if delivered["linear"]["source"] != "png16":
        return None, delivered_linear(_read_image(root / rec.png, rec.png, np.uint8), None)
    if rec.png16 is None:
        raise InputError(f"frame {rec.frame}: the camera delivers png16/ but its record names no 16-bit image")
    return None, _read_image(root / rec.png16, rec.png16, np.uint16)


def _score_or_unreadable(root: Path, rec: FrameRecord, v, det: TagDetector, cfg: ScoreConfig, delivered: dict) -> dict:
    """The frame's score record, or an unreadable-frame record when its image cannot be read."""
    try:  # only the image reads: a detector error is a bug to see, not an unreadable frame
        srgb, lin = read_inputs(root, rec, v.invariant, cfg.input, delivered)
    except (OSError, ValueError) as e:
        det.reset()  # a lost frame breaks the window's continuity
        return {"frame": rec.frame, "sequence": rec.sequence, "t": rec.t, "input": cfg.input, "readable": False,
                "error": str(e), "tags": [{"family": t.family, "tag_id": t.tag_id, "level": t.level,
                                           "visible": t.visible, "detected": False,
                                           "shadow_fraction": t.shadow_fraction, "side_px": t.side_px,
                                           "range_m": float(np.linalg.norm(np.asarray(t.T_CF)[:3, 3]))}
                                          for t in rec.tags],
                "n_false": 0, "detections": []}
    return {"input": cfg.input} | score_frame(rec, det.process(srgb8=srgb, linear=lin), cfg.match_px)


def _binned(rows: list[tuple[float, bool]], edges) -> list[dict]:
    res = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = [d for x, d in rows if lo <= x < hi]
        res.append({"lo": lo, "hi": min(hi, 1e9), "n": len(sel), "recall": (sum(sel) / len(sel)) if sel else None})
    return res


def summarize_variant(frames: list[dict], sequences: list[dict] | None = None) -> dict:
    """Summary metrics of one variant's per-frame records; ``sequences`` (dataset.json's)
    adds a recall breakdown by every swept config value (e.g. the print)."""
    vis = [t | {"sun": f.get("sun_elevation_deg"), "seq": f["sequence"]} for f in frames for t in f["tags"] if t["visible"]]
    det = [t for t in vis if t["detected"]]
    lat = np.array([f["latency_s"] for f in frames if f.get("readable")], dtype=float)
    rm = [t["corner_rmse_px"] for t in det if "corner_rmse_px" in t]
    te = [t["t_err_m"] for t in det if "t_err_m" in t]
    tp = [t["t_err_pct"] for t in det if "t_err_pct" in t]
    re = [t["rot_err_deg"] for t in det if "rot_err_deg" in t]
    levels = sorted({t["level"] for t in vis})
    suns = sorted({t["sun"] for t in vis if t["sun"] is not None})
    med = lambda a: float(np.median(a)) if len(a) else None  # noqa: E731
    return {
        "frames": len(frames), "unreadable": sum(1 for f in frames if not f.get("readable")),
        "visible_tags": len(vis), "detected": len(det), "recall": len(det) / len(vis) if vis else None,
        "false_per_frame": sum(f["n_false"] for f in frames) / max(1, len(frames)),
        "corner_rmse_px_median": med(rm), "corner_rmse_px_mean": float(np.mean(rm)) if rm else None,
        "t_err_m_median": med(te), "t_err_pct_median": med(tp), "rot_err_deg_median": med(re),
        "latency_ms_median": float(np.median(lat) * 1e3) if lat.size else None,
        "latency_ms_p95": float(np.percentile(lat, 95) * 1e3) if lat.size else None,
        "by_shadow_fraction": _binned([(t["shadow_fraction"], t["detected"]) for t in vis], SHADOW_BINS),
        "by_side_px": _binned([(t["side_px"], t["detected"]) for t in vis], SIDE_BINS),
        "by_range_m": _binned([(t["range_m"], t["detected"]) for t in vis], RANGE_BINS),
        "by_sun_elevation_deg": [{"sun_elevation_deg": s, "n": len(x), "recall": sum(t["detected"] for t in x) / len(x)}
                                 for s in suns for x in [[t for t in vis if t["sun"] == s]]],
        "by_level": [{"level": lv, "n": len(x), "recall": sum(t["detected"] for t in x) / len(x)}
                     for lv in levels for x in [[t for t in vis if t["level"] == lv]]],
        "by_sweep": _by_sweep(vis, sequences or []),
        "alpha_estimate": _alpha_summary(frames),
    }


def _alpha_summary(frames: list[dict]) -> dict | None:
    """The per-sequence estimates of the invariant's a and their errors against the
    shadow-cancelling a (None when a came from the camera or the variant has no invariant)."""
    ests = [dict(f["alpha_estimate"], sequence=f["sequence"]) for f in frames if f.get("alpha_estimate")]
    if not ests:
        return None
    err = [abs(e["error"]) for e in ests if e.get("error") is not None]
    return {"per_sequence": ests, "accepted": sum(1 for e in ests if e["accepted"]),
            "rejected": sum(1 for e in ests if not e["accepted"]),
            "error_abs_mean": float(np.mean(err)) if err else None, "error_abs_max": max(err) if err else None,
            "with_reference": len(err)}


def _by_sweep(vis: list[dict], sequences: list[dict]) -> dict:
    out: dict = {}
    for seq in sequences:
        for key, value in seq.get("overrides", {}).items():
            d = out.setdefault(key, {}).setdefault(str(value), {"n": 0, "detected": 0})
            sel = [t for t in vis if t["seq"] == seq["index"]]
            d["n"] += len(sel)
            d["detected"] += sum(t["detected"] for t in sel)
    for vals in out.values():
        for d in vals.values():
            d["recall"] = d["detected"] / d["n"] if d["n"] else None
    return out


def _fmt(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def _row(name: str, summary: dict) -> str:
    """A variant's row name in tables and legends: oracle rows say so themselves, so a
    row copied out of its table cannot pass for a delivered-image score."""
    return f"{name} [ORACLE radiance]" if summary.get("input") == ORACLE else name


def _alpha_lines(summary: dict) -> list[str]:
    out = []
    for name, s in summary["variants"].items():
        a = s.get("alpha_estimate")
        if not a:
            continue
        err = ("" if a["error_abs_mean"] is None else
               f"; |error| against the shadow-cancelling a: mean {a['error_abs_mean']:.3f}, max {a['error_abs_max']:.3f} "
               f"({a['with_reference']} sequences)")
        out.append(f"Invariant a of {_row(name, summary)}: estimated per sequence, {a['accepted']} accepted, "
                   f"{a['rejected']} rejected (fallback used){err}.")
    return out


def markdown_table(summary: dict) -> str:
    lines = [f"Input: {summary['input_label']}", "",
             "| variant | recall | false/frame | corner RMSE px (median) | pose err m (median) | pose err % | rot err deg | "
             "latency ms (median) | latency ms (p95) | unreadable |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    rows = {_row(name, summary): s for name, s in summary["variants"].items()}
    for name, s in rows.items():
        lines.append(f"| {name} | {_fmt(s['recall'])} | {_fmt(s['false_per_frame'], '.2f')} | "
                     f"{_fmt(s['corner_rmse_px_median'])} | {_fmt(s['t_err_m_median'], '.4f')} | {_fmt(s['t_err_pct_median'], '.2f')} | "
                     f"{_fmt(s['rot_err_deg_median'], '.2f')} | {_fmt(s['latency_ms_median'], '.2f')} | "
                     f"{_fmt(s['latency_ms_p95'], '.2f')} | {s['unreadable']} |")
    lines += ["", "Recall by shadow fraction of the tag:", "",
              "| variant | " + " | ".join(f"[{lo:.1f}, {min(hi, 1.0):.1f}{']' if hi > 1 else ')'}" for lo, hi in zip(SHADOW_BINS[:-1], SHADOW_BINS[1:])) + " |",
              "|---|" + "---|" * (len(SHADOW_BINS) - 1)]
    for name, s in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{_fmt(b['recall'], '.2f')} (n={b['n']})" for b in s["by_shadow_fraction"]) + " |")
    first = next(iter(rows.values()), None)
    for key in (first or {}).get("by_sweep", {}):
        values = list(first["by_sweep"][key])
        lines += ["", f"Recall by {key}:", "", "| variant | " + " | ".join(values) + " |", "|---|" + "---|" * len(values)]
        for name, s in rows.items():
            row = s["by_sweep"].get(key, {})
            lines.append(f"| {name} | " + " | ".join(_fmt(row.get(v, {}).get("recall"), ".2f") for v in values) + " |")
    alpha = _alpha_lines(summary)
    return "\n".join(lines + (["", *alpha] if alpha else []))


def _plot_title(summary: dict) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(summary["input_label"], 80))


def plot(summary: dict, out_dir: Path) -> list[Path]:
    """Recall against shadow fraction, tag side and range, and the latency bars; returns
    the files written (matplotlib Figures: no pyplot, no backend switch)."""
    from matplotlib.figure import Figure

    paths = []
    for key, xlabel, fname in (("by_shadow_fraction", "shadow fraction of the tag", "recall_vs_shadow.png"),
                               ("by_side_px", "tag side [px]", "recall_vs_side_px.png"),
                               ("by_range_m", "range camera-tag [m]", "recall_vs_range.png")):
        fig = Figure(figsize=(6, 4))
        ax = fig.subplots()
        for name, s in summary["variants"].items():
            b = [x for x in s[key] if x["recall"] is not None]
            if not b:
                continue
            xs = [0.5 * (x["lo"] + min(x["hi"], 2 * x["lo"] + 1 if x["hi"] > 1e8 else x["hi"])) for x in b]
            ax.plot(xs, [x["recall"] for x in b], "o-", label=_row(name, summary))
        ax.set_title(_plot_title(summary), fontsize=7)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("recall")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out_dir / fname
        atomic_savefig(fig, p, dpi=110)
        paths.append(p)
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    names = list(summary["variants"])
    med = [summary["variants"][n]["latency_ms_median"] or 0 for n in names]
    p95 = [summary["variants"][n]["latency_ms_p95"] or 0 for n in names]
    x = np.arange(len(names))
    ax.bar(x - 0.2, med, 0.4, label="median")
    ax.bar(x + 0.2, p95, 0.4, label="p95")
    ax.set_xticks(x, [_row(n, summary) for n in names], rotation=20, ha="right", fontsize=8)
    ax.set_title(_plot_title(summary), fontsize=7)
    ax.set_ylabel("latency per frame [ms] (1 thread)")
    ax.legend()
    fig.tight_layout()
    p = out_dir / "latency.png"
    atomic_savefig(fig, p, dpi=110)
    paths.append(p)
    return paths


def score(dataset_dir, variants: list[str], out_dir, cfg: ScoreConfig = ScoreConfig(), progress: bool = True) -> dict:
    """Score ``variants`` on the dataset; write per-frame jsonl, summary and plots into
    ``out_dir`` (``out_dir/oracle-radiance`` for ``cfg.input = "oracle-radiance"``); return
    the summary (its ``out`` names the folder written)."""
    from tqdm import tqdm

    for v in variants:
        parse_variant(v)  # every name checked before any work
    meta = read_dataset_meta(dataset_dir)
    recs = read_frames(dataset_dir)  # read once for every variant
    delivered = delivered_of(meta)
    n = len(recs)
    out = Path(out_dir) / ORACLE if cfg.input == ORACLE else Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(out)   # half-written files of a killed run
    settings = {"dataset": str(Path(dataset_dir).resolve()), "dataset_config": meta["config"],
                "score_config": _config.to_dict(cfg), "input": cfg.input, "delivered": delivered,
                "manifest_sha256": _sha256(Path(dataset_dir) / "frames.jsonl"), "software": _software()}
    summary = {"dataset": str(dataset_dir), "input": cfg.input, "input_label": input_label(cfg, delivered),
               "camera": delivered["camera"], "delivered": delivered, "frames": n, "settings": _config.to_dict(cfg),
               "variants": {}}
    bar = tqdm(total=n * len(variants), unit="frame", desc="score", disable=not progress, file=sys.stderr, dynamic_ncols=True)
    for v in variants:
        name = parse_variant(v).name
        frames = _cached_frames(out, name, settings, n)
        if frames is not None:
            bar.update(n)
        else:
            bar.set_description(f"score {name}")
            frames = score_variant(dataset_dir, v, cfg, progress=bar, meta=meta, recs=recs)
            atomic_write_text(out / f"{name}.jsonl", "".join(json.dumps(f, separators=(",", ":")) + "\n" for f in frames))
            atomic_write_text(out / f".{name}.settings.json", json.dumps(settings, sort_keys=True))
        summary["variants"][name] = {"input": cfg.input, **summarize_variant(frames, meta.get("sequences"))}
    bar.close()
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    table = markdown_table(summary)
    title = f"ORACLE-radiance detector scores on {dataset_dir}" if cfg.input == ORACLE else f"Detector scores on {dataset_dir}"
    atomic_write_text(out / "summary.md", f"# {title}\n\n{table}\n")
    plot(summary, out / "plots")
    summary["table"] = table
    summary["out"] = str(out)
    return summary


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _software() -> dict:
    """The versions a score depends on: alight's and its detector libraries'."""
    import cv2
    from importlib.metadata import PackageNotFoundError, version

    from .. import __version__

    out = {"alight": __version__, "opencv": cv2.__version__, "numpy": np.__version__}
    try:
        out["pupil-apriltags"] = version("pupil-apriltags")
    except PackageNotFoundError:  # pragma: no cover
        out["pupil-apriltags"] = None
    return out


def _cached_frames(out: Path, name: str, settings: dict, n: int) -> list[dict] | None:
    """A variant's per-frame records from an earlier run with the same dataset (its
    config and a hash of its manifest), settings, input and software versions (the stamp),
    when complete; else None: scores never go stale silently."""
    path, stamp = out / f"{name}.jsonl", out / f".{name}.settings.json"
    if not (path.exists() and stamp.exists() and json.loads(stamp.read_text()) == settings):
        return None
    frames = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    return frames if len(frames) == n else None
