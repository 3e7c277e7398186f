"""``alight estimate``: a scored dataset's detections -> target-state estimates, scored against truth.

Input
    ``alight score`` writes, per detector variant, one JSON line per frame
    (``<scores>/<variant>.jsonl``: the ``chosen`` tag, every detection with its pose
    ``T_CF`` and the frame's detector ``latency_s``). :func:`run_estimate` reads it
    together with the dataset it was made from (poses and ground truth in
    ``frames.jsonl``, the resolved config in ``dataset.json``).

Measurement (per frame with a chosen detection that has a pose)
    The chosen tag's own ``T_CF`` (inner or outer level of a nested pad: all levels
    share the pad centre) is carried camera C -> gimbal G -> body-planar BP -> world W
    with the quadrotor pose of the frame (``T_WB``, at the capture time) and the
    dataset's camera mount (``scenario.camera_mount``; sweep overrides applied per
    sequence): :func:`alight.estimation.measurement.frame_chain`, which reproduces the
    renderer's camera exactly. Its covariance is
    :func:`~alight.estimation.measurement.measurement_R`
    (:class:`~alight.estimation.measurement.MeasurementNoiseConfig`: PnP-like growth
    with range by default, ``model = "constant"`` for ``ekf.meas_sigma_m`` per axis).

Timing
    The image is captured at the frame's ``t``; its detection is available at
    ``t + latency_s`` (the score record's single-thread detector latency, or
    :attr:`EstimateConfig.latency_s`). Per sequence a fresh :class:`TargetEKF` is
    ticked at ``ekf.rate_hz`` (200 Hz) on the grid ``t0 + j / rate_hz``; at each
    arrival it is predicted to the arrival time and the measurement is applied as a
    delayed measurement at its capture time (the filter re-runs its buffered history).

What is scored
    * ``realtime`` (all metrics): the estimate at each frame time ``t_k`` with every
      detection that had *arrived* by ``t_k``: what a controller had at that instant
      (frame k's own detection is not in it: it arrives ``latency_s`` later).
    * ``filtered`` (position and speed RMSE only): the estimate at ``t_k`` once frame
      k's own detection has been applied (``TargetEKF.estimate_at``).

    Truth per frame: the tag centre in W from the manifest (``T_WC @ T_CF`` of the
    pad's tags, equal to ``p_WP + (0, 0, deck_height + TAG_LIFT)``), the platform's
    ``theta, v, omega`` and ``v_z = 0``. The filter's ``(theta, v)`` and
    ``(theta + pi, -v)`` describe the same motion; the truth is taken in the form whose
    ``v`` has the estimate's sign. Heading error is only scored while the platform
    moves (``|v| >= heading_min_speed_mps``). NEES is over the full 7-D state
    ``[x, y, z, theta, v, omega, v_z]`` (all have truth), mean over the frames with an
    estimate (expected value 7 for a consistent filter).

    The rendered datasets are short (a few seconds at 10 Hz, 2 frames to lock):
    time to lock, RMSE and NEES per sequence rest on tens of frames and are rough.

Outputs in ``out_dir`` (each written to a temporary name and renamed)
    ``estimates.csv`` one row per frame (realtime estimate, truth, errors, NEES,
    the frame's measurement status, the filtered position); ``track.csv`` the
    estimate at every 200 Hz tick; ``metrics.json``; ``estimate_config.toml`` (the
    resolved :class:`EstimateConfig`); ``plots/top_view.png``,
    ``plots/position_error.png``, ``plots/speed_heading.png``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import config as _config
from ..config import InputError, configclass, param
from ..detector.pipeline import parse_variant
from ..estimation.consistency import chi2_mean_band, normalised_squared
from ..estimation.ekf import EKFConfig, TargetEKF
from ..estimation.measurement import MeasurementNoiseConfig, detector_bias_covariance, frame_chain, measurement_R
from ..frames import wrap_angle
from ..render.dataset import DatasetConfig, expand
from ..render.manifest import delivered_of, read_dataset_meta, read_frames
from ..runtime import atomic_savefig, atomic_write_text
from ..scenes.quadrotor import CameraMountConfig
from ..scenes.scenario import TAG_LIFT

__all__ = ["EstimateConfig", "ScoresNotFoundError", "resolve_inputs", "run_estimate"]


# --------------------------------------------------------------------------- config


@configclass
class EstimateConfig:
    """Settings of :func:`run_estimate`: the EKF, the measurement noise model and timing."""

    ekf: EKFConfig = field(default_factory=EKFConfig)
    noise: MeasurementNoiseConfig = field(default_factory=MeasurementNoiseConfig)
    latency_s: float | None = param(None, ge=0.0, le=10.0,
                                    doc="[s] detection latency (capture -> available); unset: each frame's "
                                        "measured detector latency from the score records")
    heading_min_speed_mps: float = param(0.2, ge=0.0, le=100.0,
                                         doc="[m/s] heading errors are scored only while the platform moves at "
                                             "least this fast (heading is unobservable at rest)")


class ScoresNotFoundError(FileNotFoundError):
    """The variant has no score records where they were looked for (message says what to run)."""


# --------------------------------------------------------------------------- inputs


def resolve_inputs(path, variant: str) -> tuple[Path, Path, str]:
    """(dataset folder, scores folder, canonical variant name) for ``path``.

    ``path``: a scores folder (from ``alight score``: ``<variant>.jsonl`` and
    ``summary.json``, whose ``dataset`` names the dataset) or a dataset folder (its
    scores are then looked for in ``<dataset>/scores``). Raises
    :class:`ScoresNotFoundError` saying which ``alight score`` to run when the
    variant's records are missing, FileNotFoundError when ``path`` is neither.
    """
    name = parse_variant(variant).name
    p = Path(path)
    if (p / "dataset.json").is_file():
        dataset, scores = p, p / "scores"
        if not (scores / f"{name}.jsonl").is_file():
            raise ScoresNotFoundError(
                f"no score records for variant {name!r} in {scores} (no {name}.jsonl): run "
                f"`alight score {p} --variants {name}` first (it writes {scores}/{name}.jsonl), or pass the "
                "scores folder it wrote")
        return dataset, scores, name
    if not p.is_dir():
        raise FileNotFoundError(f"{p}: no such folder (expected a dataset or an `alight score` output folder)")
    scored = sorted(q.stem for q in p.glob("*.jsonl"))
    if not scored and not (p / "summary.json").is_file():
        raise FileNotFoundError(f"{p}: neither a dataset (no dataset.json) nor an `alight score` output folder "
                                "(no summary.json or <variant>.jsonl)")
    if name not in scored:
        raise ScoresNotFoundError(
            f"no score records for variant {name!r} in {p} (scored here: {', '.join(scored) or 'none'}): run "
            f"`alight score DATASET --variants {name} --out {p}` first")
    return _dataset_of_scores(p, name), p, name


def _dataset_of_scores(scores: Path, name: str) -> Path:
    """The dataset a scores folder was made from: the settings stamp's absolute path, then
    summary.json's ``dataset`` (as the user typed it: relative to the working folder
    then, so tried here against the working folder and every folder above the scores
    folder), then the scores folder's parent."""
    cands = []
    stamp = scores / f".{name}.settings.json"
    for f, key in ((stamp, "dataset"), (scores / "summary.json", "dataset")):
        try:
            d = json.loads(f.read_text()).get(key)
        except (OSError, ValueError, AttributeError):
            d = None
        if d:
            cands += [Path(d)] + [a / d for a in scores.resolve().parents]
    cands.append(scores.parent)
    for c in cands:
        if (c / "dataset.json").is_file():
            return c
    raise FileNotFoundError(f"{scores}: cannot find the dataset these scores were made from (tried "
                            f"{', '.join(str(c) for c in cands)}); pass the dataset folder instead")


def _read_scores(path: Path) -> list[dict]:
    out = []
    for i, line in enumerate(path.read_text().splitlines()):
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise InputError(f"{path}:{i + 1}: corrupt score record ({e})") from e
    return out


@dataclass(frozen=True)
class _Inputs:
    """A scored dataset as :func:`run_estimate` uses it.

    ``groups``: sequence -> [(FrameRecord, score record)] in time order; ``seq_cfgs``:
    sequence -> its DatasetConfig (sweep overrides applied); ``f_px``: mean focal
    length [px] of the full-resolution image; ``pads``: sequence ->
    {(family, tag_id): size [m]}; ``overrides``: sequence -> its sweep overrides."""

    dataset: Path
    scores: Path
    variant: str
    n_frames: int
    groups: dict
    ds_cfg: DatasetConfig
    seq_cfgs: dict
    f_px: float
    pads: dict
    overrides: dict
    camera: str = ""
    input: str = "delivered"


def _load_inputs(path, variant: str) -> _Inputs:
    dataset, scores, name = resolve_inputs(path, variant)
    meta = read_dataset_meta(dataset)
    recs = read_frames(dataset)
    groups = _pair_by_sequence(recs, _read_scores(scores / f"{name}.jsonl"), scores / f"{name}.jsonl", dataset)
    ds_cfg = _config.from_dict(DatasetConfig, meta["config"])
    K = np.asarray(meta["camera"]["K"], dtype=float)
    return _Inputs(
        dataset=dataset, scores=scores, variant=name, n_frames=len(recs), groups=groups, ds_cfg=ds_cfg,
        seq_cfgs={s.index: s.config for s in expand(ds_cfg)}, f_px=0.5 * (K[0, 0] + K[1, 1]),
        pads={s["index"]: {(t["family"], t["tag_id"]): float(t["size"]) for t in s["pad"]} for s in meta["sequences"]},
        overrides={s["index"]: s.get("overrides", {}) for s in meta["sequences"]},
        camera=str(delivered_of(meta).get("camera", "")), input=_scored_input(scores))


def _scored_input(scores: Path) -> str:
    """Which images the scores were made on ("delivered", or "oracle-radiance": the EXR)."""
    try:
        return str(json.loads((scores / "summary.json").read_text()).get("input", "delivered"))
    except (OSError, ValueError):
        return "delivered"


def _pair_by_sequence(recs, score_recs: list[dict], score_path: Path, dataset: Path) -> dict:
    """sequence -> [(FrameRecord, score record)] sorted by (t, frame); ValueError when the
    score records were not made on this dataset."""
    by_frame = {r.frame: r for r in recs}
    if len(score_recs) != len(recs) or any(s["frame"] not in by_frame for s in score_recs):
        raise InputError(f"{score_path}: {len(score_recs)} score records for {len(recs)} dataset "
                         f"frames in {dataset}: were these scores made on another dataset? Re-run `alight score`.")
    groups: dict[int, list] = {}
    for sc in score_recs:
        rec = by_frame[sc["frame"]]
        if abs(float(sc["t"]) - rec.t) > 1e-9 or sc["sequence"] != rec.sequence:
            raise InputError(f"frame {rec.frame}: score record (t={sc['t']}, sequence {sc['sequence']}) does not "
                             f"match the dataset (t={rec.t}, sequence {rec.sequence})")
        groups.setdefault(rec.sequence, []).append((rec, sc))
    return {seq: sorted(groups[seq], key=lambda p: (p[0].t, p[0].frame)) for seq in sorted(groups)}


# --------------------------------------------------------------------------- per sequence


def _truth(rec) -> dict:
    """Truth of one frame: tag centre p_W (3,) [m], theta [rad], v [m/s], omega [rad/s], v_z."""
    T_WC = np.asarray(rec.T_WC, dtype=float)
    t0 = min(rec.tags, key=lambda g: g.level)
    p = T_WC[:3, :3] @ np.asarray(t0.T_CF, dtype=float)[:3, 3] + T_WC[:3, 3]
    pl = rec.platform
    return {"p_W": p, "theta": float(pl["theta"]), "v": float(pl["v"]), "omega": float(pl["omega"]), "v_z": 0.0}


def _chosen(sc: dict) -> dict | None:
    ch = sc.get("chosen")
    if not sc.get("readable", True) or not ch:
        return None
    for d in sc.get("detections", []):
        if d["family"] == ch[0] and d["tag_id"] == ch[1]:
            return d if d.get("T_CF") is not None else None
    return None


def _measurements(pairs, cam: CameraMountConfig, sizes: dict, f_px: float, cfg: EstimateConfig):
    """One row per frame and the measurements' arrivals (t_arrival [s], frame k, z (3,) [m]
    in W, R (3, 3) [m^2] in W) of one sequence."""
    rows, arrivals = [], []
    for k, (rec, sc) in enumerate(pairs):
        row = {"sequence": rec.sequence, "frame": rec.frame, "t": rec.t, "truth": _truth(rec), "est": None,
               "filtered": None, "status": "no detection", "z": None,
               "cam_W": np.asarray(rec.T_WC, dtype=float)[:3, 3]}
        rows.append(row)
        det = _chosen(sc)
        if det is None:
            continue
        size = sizes.get((det["family"], det["tag_id"]))
        if size is None:
            row["status"] = "unknown tag"
            continue
        T_CF = np.asarray(det["T_CF"], dtype=float)
        try:
            chain = frame_chain(np.asarray(rec.T_WB, dtype=float), cam)
            z = chain.position_W(T_CF)
        except ValueError as e:                 # e.g. a pose behind the camera
            row["status"] = f"invalid: {e}"
            continue
        scale = float(sc.get("scale") or 1.0)
        R = measurement_R(T_CF[:3, 3], chain.R_WC, f_px * scale, size, cfg.noise, cfg.ekf, R_CF=T_CF[:3, :3])
        lat = cfg.latency_s if cfg.latency_s is not None else float(sc.get("latency_s") or 0.0)
        row["z"] = z
        arrivals.append((rec.t + lat, k, z, R))
    return rows, arrivals


def _replay(ekf: TargetEKF, rows: list[dict], arrivals: list, t0: float, h: float, bar) -> list:
    """Tick ``ekf`` every ``h`` [s] from ``t0``, apply each arrival, fill the rows' estimates
    (in place); returns the track [(sequence, t, estimate)] at the ticks."""
    # arrivals (kind 0) before frame times (kind 1) at equal times: available by then
    events = sorted([(a, 0, k, z, R) for a, k, z, R in arrivals] + [(r["t"], 1, k, None, None)
                                                                    for k, r in enumerate(rows)],
                    key=lambda e: (e[0], e[1], e[2]))
    track = []
    j, t_last = 0, -math.inf
    eps = 1e-9
    for te, kind, k, z, R in events:
        while True:                              # 200 Hz ticks before this event
            tg = t0 + j * h
            if tg >= te - eps:
                break
            if tg > t_last + eps:
                ekf.predict_to(tg)
                t_last = tg
                e = ekf.estimate()
                if e is not None:
                    track.append((rows[0]["sequence"], tg, e))
            j += 1
        if te > t_last:
            ekf.predict_to(te)
            t_last = te
        row = rows[k]
        if kind == 0:
            res = ekf.update(row["t"], z, R)
            row["status"] = res.status
            row["nis"] = res.nis
            row["filtered"] = ekf.estimate_at(row["t"])
        else:
            row["est"] = ekf.estimate()
            if row["filtered"] is None:
                row["filtered"] = row["est"]
            if bar is not None:
                bar.update(1)
    return track


def _estimate_sequence(pairs, cam: CameraMountConfig, sizes: dict, f_px: float, cfg: EstimateConfig, bar):
    """Run one sequence. Returns (rows per frame, 200 Hz track, resets)."""
    ekf = TargetEKF(cfg.ekf)
    rows, arrivals = _measurements(pairs, cam, sizes, f_px, cfg)
    track = _replay(ekf, rows, arrivals, pairs[0][0].t, 1.0 / cfg.ekf.rate_hz, bar)
    return rows, track, ekf.n_resets


def _run_sequences(inp: _Inputs, cfg: EstimateConfig, progress: bool) -> list[dict]:
    """Every sequence's rows (with errors), track and metrics, in sequence order."""
    from tqdm import tqdm

    bar = tqdm(total=inp.n_frames, unit="frame", desc=f"estimate {inp.variant}", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    seqs = []
    for seq, pairs in inp.groups.items():
        scen = inp.seq_cfgs[seq].scenario
        rows, track, resets = _estimate_sequence(pairs, scen.camera_mount, inp.pads[seq], inp.f_px, cfg, bar)
        for r in rows:
            _errors(r, cfg, inp.f_px)
        t0 = pairs[0][0].t
        seqs.append({"sequence": seq, "rows": rows, "track": track, "metrics": _metrics(rows, resets, t0), "t0": t0,
                     "duration_s": pairs[-1][0].t - t0, "deck_z_m": scen.platform.deck_height + TAG_LIFT})
    bar.close()
    return seqs


# --------------------------------------------------------------------------- metrics


def _aligned_truth(est, tr) -> np.ndarray:
    """Truth state (7,) in the (theta, v) form whose v has the estimate's sign."""
    th, v = tr["theta"], tr["v"]
    if est.v * v < 0.0:
        th, v = th + math.pi, -v
    return np.array([*tr["p_W"], float(wrap_angle(th)), v, tr["omega"], tr["v_z"]])


def _errors(row, cfg: EstimateConfig, f_px: float) -> None:
    """Add error terms to a frame row (in place); ``f_px``: the dataset's focal length (for
    the detector's systematic error in the scored covariance)."""
    e, tr = row["est"], row["truth"]
    if e is not None:
        xt = _aligned_truth(e, tr)
        d = e.x - xt
        d[3] = float(wrap_angle(d[3]))
        row["err_p"] = d[:3]
        vt = np.array([tr["v"] * math.cos(tr["theta"]), tr["v"] * math.sin(tr["theta"]), 0.0])
        row["err_v"] = e.v_W - vt
        row["err_speed"] = abs(e.v) - abs(tr["v"])
        row["err_heading"] = d[3] if abs(tr["v"]) >= cfg.heading_min_speed_mps else None
        P = np.array(e.P, dtype=float)   # plus the detector's systematic error, which no update reveals
        P[:3, :3] += detector_bias_covariance(e.p_W - row["cam_W"], f_px, cfg.noise)
        nees, nees_pos = normalised_squared(d, P), normalised_squared(d[:3], P[:3, :3])
        row["nees_states"] = d * d / np.diag(P)
        row["nees"] = nees if math.isfinite(nees) else None
        row["nees_pos"] = nees_pos if math.isfinite(nees_pos) else None
    f = row["filtered"]
    if f is not None:
        row["err_p_f"] = f.p_W - tr["p_W"]
        row["err_speed_f"] = abs(f.v) - abs(tr["v"])


def _rms(values) -> float | None:
    v = [x for x in values if x is not None]
    return float(math.sqrt(np.mean(np.square(v)))) if v else None


def _rms_norm(vectors, dims=slice(None)) -> float | None:
    v = [np.asarray(x)[dims] for x in vectors if x is not None]
    return float(math.sqrt(np.mean([float(np.sum(np.square(x))) for x in v]))) if v else None


_STATES = ("x", "y", "z", "theta", "v", "omega", "v_z")


def _per_state(values) -> dict | None:
    """Each state's mean squared error over its variance (1 for a consistent state): which
    state a 7-state NEES off its band comes from."""
    a = [v for v in values if v is not None and np.all(np.isfinite(v))]
    if not a:
        return None
    m = np.mean(a, axis=0)
    return {k: float(x) for k, x in zip(_STATES, m)}


def _metrics(rows: list[dict], resets: int, t0: float | None = None) -> dict:
    est = [r for r in rows if r["est"] is not None]
    statuses = {}
    for r in rows:
        s = r["status"].split(":")[0]
        statuses[s] = statuses.get(s, 0) + 1
    lock = None
    if t0 is not None and est:
        lock = est[0]["t"] - t0
    nees = [r["nees"] for r in est if r.get("nees") is not None]
    nees_pos = [r["nees_pos"] for r in est if r.get("nees_pos") is not None]
    nis = [r["nis"] for r in rows if r.get("nis") is not None and r["status"] in ("updated", "gated")]
    heading = [r["err_heading"] for r in est if r.get("err_heading") is not None]
    fil = [r for r in rows if r["filtered"] is not None]
    perr = [float(np.linalg.norm(r["err_p"])) for r in est]
    return {
        "frames": len(rows),
        "frames_with_detection": sum(r["z"] is not None for r in rows),
        "frames_with_estimate": len(est),
        "position_rmse_m": _rms_norm([r["err_p"] for r in est]),
        "position_rmse_horizontal_m": _rms_norm([r["err_p"] for r in est], slice(0, 2)),
        "position_error_max_m": max(perr) if perr else None,
        "velocity_rmse_mps": _rms_norm([r["err_v"] for r in est]),
        "speed_rmse_mps": _rms([r["err_speed"] for r in est]),
        "heading_rmse_deg": None if not heading else math.degrees(_rms(heading)),
        "heading_frames": len(heading),
        "nees_mean": float(np.mean(nees)) if nees else None,
        "nees_band_95": chi2_mean_band(7, len(nees)),
        "nees_frames": len(nees),
        "nees_pos_mean": float(np.mean(nees_pos)) if nees_pos else None,
        "nees_pos_band_95": chi2_mean_band(3, len(nees_pos)),
        "nees_per_state": _per_state([r.get("nees_states") for r in est]),
        "nis_mean": float(np.mean(nis)) if nis else None,
        "nis_band_95": chi2_mean_band(3, len(nis)),
        "nis_updates": len(nis),
        "time_to_lock_s": lock,
        "resets": resets,
        "gated": statuses.get("gated", 0),
        "measurements": statuses,
        "filtered_position_rmse_m": _rms_norm([r["err_p_f"] for r in fil]),
        "filtered_position_rmse_horizontal_m": _rms_norm([r["err_p_f"] for r in fil], slice(0, 2)),
        "filtered_speed_rmse_mps": _rms([r["err_speed_f"] for r in fil]),
    }


def _overall(seqs: list[dict]) -> dict:
    """Metrics over every frame of every sequence, plus the lock times' mean and max."""
    overall = _metrics([r for s in seqs for r in s["rows"]], sum(s["metrics"]["resets"] for s in seqs))
    locks = [s["metrics"]["time_to_lock_s"] for s in seqs if s["metrics"]["time_to_lock_s"] is not None]
    overall["time_to_lock_s_mean"] = float(np.mean(locks)) if locks else None
    overall["time_to_lock_s_max"] = max(locks) if locks else None
    overall["sequences_locked"] = len(locks)
    return overall


def _span(values) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.1f}" if abs(hi - lo) < 0.05 else f"{lo:.1f}-{hi:.1f}"


def _metrics_doc(inp: _Inputs, cfg: EstimateConfig, seqs: list[dict]) -> dict:
    """``metrics.json``'s content."""
    rate = float(inp.ds_cfg.rate_hz)
    durs = [s["duration_s"] for s in seqs]
    return {
        "variant": inp.variant,
        "dataset": str(inp.dataset),
        "scores": str(inp.scores),
        "camera": inp.camera,
        "input": inp.input if inp.input == "delivered" else f"{inp.input} (ORACLE: the renderer's noiseless EXR, "
                                                            "not what a camera delivers)",
        "navigation": "dataset poses (the TRUE quadrotor pose: an idealisation; alight land flies with a "
                      "navigation estimate)",
        "sequences": len(seqs),
        "frames": inp.n_frames,
        "camera_rate_hz": rate,
        "estimate_config": _config.to_dict(cfg),
        "scored_estimate": "realtime: the estimate at each frame time with the detections that had arrived by then; "
                           "filtered_*: at the capture time once that frame's own detection was applied",
        "nees_state": "full 7-D [x, y, z, theta, v, omega, v_z] (truth v_z = 0; (theta, v) taken with the "
                      "estimate's sign of v)",
        "truth": "tag centre in W from the manifest (T_WC @ T_CF), platform theta, v, omega",
        "overall": _overall(seqs),
        "per_sequence": [{"sequence": s["sequence"], "overrides": inp.overrides.get(s["sequence"], {}),
                          "duration_s": s["duration_s"], **s["metrics"]} for s in seqs],
        "notes": [f"sequences are short ({_span(durs)} s at {rate:g} Hz, 2 detections to lock): "
                  "lock time, RMSE and NEES are rough"],
    }


# --------------------------------------------------------------------------- outputs


def _fmt(x, spec=".4f") -> str:
    return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


_CSV_COLS = ["sequence", "frame", "t", "has_estimate", "x", "y", "z", "theta", "v", "omega", "vz",
             "sigma_x", "sigma_y", "sigma_z", "x_true", "y_true", "z_true", "theta_true", "v_true", "omega_true",
             "vz_true", "err_pos_m", "err_pos_horizontal_m", "err_speed_mps", "err_heading_deg", "nees",
             "measurement", "x_meas", "y_meas", "z_meas", "x_filtered", "y_filtered", "z_filtered"]


def _estimates_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_CSV_COLS)
    for r in rows:
        e, tr, f, z = r["est"], r["truth"], r["filtered"], r["z"]
        est = [""] * 10 if e is None else [_fmt(v, ".6f") for v in (*e.x, *np.sqrt(np.diag(e.P))[:3])]
        errs = ["", "", "", "", ""]
        if e is not None:
            errs = [_fmt(float(np.linalg.norm(r["err_p"])), ".6f"), _fmt(float(np.linalg.norm(r["err_p"][:2])), ".6f"),
                    _fmt(r["err_speed"], ".6f"),
                    "" if r["err_heading"] is None else _fmt(math.degrees(r["err_heading"]), ".4f"),
                    _fmt(r.get("nees"), ".4f")]
        w.writerow([r["sequence"], r["frame"], _fmt(r["t"], ".6f"), int(e is not None), *est,
                    *[_fmt(v, ".6f") for v in (*tr["p_W"], tr["theta"], tr["v"], tr["omega"], tr["v_z"])],
                    *errs, r["status"],
                    *([""] * 3 if z is None else [_fmt(v, ".6f") for v in z]),
                    *([""] * 3 if f is None else [_fmt(v, ".6f") for v in f.p_W])])
    return buf.getvalue()


def _track_csv(track) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["sequence", "t", "x", "y", "z", "theta", "v", "omega", "vz", "sigma_x", "sigma_y", "sigma_z"])
    for seq, t, e in track:
        w.writerow([seq, _fmt(t, ".6f"), *[_fmt(v, ".6f") for v in (*e.x, *np.sqrt(np.diag(e.P))[:3])]])
    return buf.getvalue()


def _figure(**kw):
    """A bare matplotlib Figure: no pyplot, no backend (saved by atomic_savefig)."""
    from matplotlib.figure import Figure

    return Figure(**kw)


def _top_view_figure(seqs: list[dict], max_panels: int):
    """One x-y panel per sequence (the first ``max_panels``): truth, 200 Hz track, measurements."""
    shown = seqs[:max_panels]
    n = len(shown)
    ncol = min(4, n)
    nrow = math.ceil(n / ncol)
    fig = _figure(figsize=(3.6 * ncol, 3.4 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    for ax, s in zip(axes.ravel(), shown):
        tr = np.array([r["truth"]["p_W"] for r in s["rows"]])
        ax.plot(tr[:, 0], tr[:, 1], "k-", lw=1.5, label="truth (tag centre)")
        if s["track"]:
            tk = np.array([e.p_W for _, _, e in s["track"]])
            ax.plot(tk[:, 0], tk[:, 1], "-", color="tab:blue", lw=1, label="estimate (200 Hz)")
        zs = np.array([r["z"] for r in s["rows"] if r["z"] is not None])
        if len(zs):
            ax.plot(zs[:, 0], zs[:, 1], "x", color="tab:red", ms=4, label="measurement")
        ax.set_title(f"sequence {s['sequence']}", fontsize=9)
        ax.set_xlabel("x_W [m]")
        ax.set_ylabel("y_W [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7)
    fig.suptitle("top view: estimate vs truth" + (f" (first {max_panels} sequences)" if len(seqs) > n else ""),
                 fontsize=10)
    return fig


def _position_error_figure(seqs: list[dict]):
    """Realtime 3-D position error over time, one line per sequence."""
    fig = _figure(figsize=(7, 4))
    ax = fig.subplots()
    for s in seqs:
        pts = [(r["t"], float(np.linalg.norm(r["err_p"]))) for r in s["rows"] if r["est"] is not None]
        if pts:
            a = np.array(pts)
            ax.plot(a[:, 0], a[:, 1], "o-", ms=3, lw=1, label=f"seq {s['sequence']}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error (realtime, 3-D) [m]")
    ax.grid(alpha=0.3)
    if len(seqs) <= 12:
        ax.legend(fontsize=7)
    return fig


def _speed_heading_figure(seqs: list[dict]):
    """Speed and heading: the 200 Hz track (lines) against the frames' truth (dots)."""
    fig = _figure(figsize=(7, 6))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for i, s in enumerate(seqs):
        c = f"C{i % 10}"
        t = [r["t"] for r in s["rows"]]
        a1.plot(t, [abs(r["truth"]["v"]) for r in s["rows"]], "o", color=c, ms=3)
        a2.plot(t, [math.degrees(r["truth"]["theta"]) for r in s["rows"]], "o", color=c, ms=3)
        if s["track"]:
            tt = [x[1] for x in s["track"]]
            a1.plot(tt, [abs(e.v) for _, _, e in s["track"]], "-", color=c, lw=1, label=f"seq {s['sequence']}")
            a2.plot(tt, [math.degrees(e.theta if e.v >= 0 else float(wrap_angle(e.theta + math.pi)))
                         for _, _, e in s["track"]], "-", color=c, lw=1)
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("heading [deg]")
    a2.set_xlabel("t [s]")
    a1.set_title("estimate (lines, 200 Hz) vs truth (dots, frames)", fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    if len(seqs) <= 12 and any(s["track"] for s in seqs):
        a1.legend(fontsize=7)
    return fig


def _plots(seqs: list[dict], plot_dir: Path, caption: str, max_panels: int = 16) -> list[Path]:
    """Top view, position error and speed/heading plots, each captioned with what the
    detector read (``caption``); returns the files written."""
    paths = []
    for name, make in (("top_view.png", lambda: _top_view_figure(seqs, max_panels)),
                       ("position_error.png", lambda: _position_error_figure(seqs)),
                       ("speed_heading.png", lambda: _speed_heading_figure(seqs))):
        fig = make()
        fig.text(0.01, 0.005, caption, fontsize=6, color="tab:red" if "ORACLE" in caption else "0.3")
        fig.tight_layout(rect=(0, 0.02, 1, 1))
        atomic_savefig(fig, plot_dir / name, dpi=110)
        paths.append(plot_dir / name)
    return paths


def _write_outputs(out: Path, metrics: dict, seqs: list[dict], cfg: EstimateConfig) -> list[Path]:
    """Every output file of the module doc, each atomically; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "estimates.csv", out / "track.csv", out / "metrics.json", out / "estimate_config.toml"]
    atomic_write_text(files[0], _estimates_csv([r for s in seqs for r in s["rows"]]))
    atomic_write_text(files[1], _track_csv([x for s in seqs for x in s["track"]]))
    atomic_write_text(files[2], json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    atomic_write_text(files[3], _config.dumps_toml(cfg))
    caption = f"{metrics['variant']} on {metrics['input']}; {metrics['camera']}"
    return files + _plots(seqs, out / "plots", caption)


def _band(b) -> str:
    return "n/a" if b is None else f"{b[0]:.2f}-{b[1]:.2f}"


def _summary_text(m: dict, files: list[Path]) -> str:
    o = m["overall"]

    def f(x, spec=".3f", unit=""):
        return "n/a" if x is None else f"{x:{spec}}{unit}"

    lines = [
        f"alight estimate: variant {m['variant']} on {m['dataset']} "
        f"({m['sequences']} sequences, {o['frames']} frames, {o['frames_with_detection']} with a detection)",
        f"camera: {m['camera'] or 'n/a'}; detector input: {m['input']}; navigation: {m['navigation']}",
        f"realtime estimate at frame times: position RMSE {f(o['position_rmse_m'], '.4f', ' m')} "
        f"(horizontal {f(o['position_rmse_horizontal_m'], '.4f', ' m')}), velocity RMSE "
        f"{f(o['velocity_rmse_mps'], '.3f', ' m/s')}, speed RMSE {f(o['speed_rmse_mps'], '.3f', ' m/s')}, "
        f"heading RMSE {f(o['heading_rmse_deg'], '.2f', ' deg')}",
        f"filtered (at capture, own detection applied): position RMSE {f(o['filtered_position_rmse_m'], '.4f', ' m')}",
        f"consistency: NEES {f(o['nees_mean'], '.2f')} (7-D state; 95% band {_band(o['nees_band_95'])}), position "
        f"NEES {f(o['nees_pos_mean'], '.2f')} ({_band(o['nees_pos_band_95'])}), NIS {f(o['nis_mean'], '.2f')} "
        f"({_band(o['nis_band_95'])}; samples of short, correlated sequences: rough)",
        "per state (1 when consistent): " + (", ".join(f"{k} {v:.2f}" for k, v in o["nees_per_state"].items())
                                             if o.get("nees_per_state") else "n/a"),
        f"time to lock {f(o['time_to_lock_s_mean'], '.2f', ' s')} "
        f"mean / {f(o['time_to_lock_s_max'], '.2f', ' s')} max, {o['resets']} lost-target resets, "
        f"{o['gated']} gated of {o['frames_with_detection']} measurements",
        "",
        "| seq | frames | detections | lock [s] | pos RMSE [m] | speed RMSE [m/s] | heading RMSE [deg] | NEES | gated | resets |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in m["per_sequence"]:
        lines.append(f"| {s['sequence']} | {s['frames']} | {s['frames_with_detection']} | {f(s['time_to_lock_s'], '.2f')} "
                     f"| {f(s['position_rmse_m'], '.4f')} | {f(s['speed_rmse_mps'], '.3f')} | "
                     f"{f(s['heading_rmse_deg'], '.2f')} | {f(s['nees_mean'], '.2f')} | {s['gated']} | {s['resets']} |")
    lines += ["", m["notes"][0], "files: " + ", ".join(str(p) for p in files)]
    return "\n".join(lines)


# --------------------------------------------------------------------------- entry point


def run_estimate(path, variant: str, out_dir, cfg: EstimateConfig | None = None, progress: bool = True) -> dict:
    """Estimate the target state over a scored dataset and score it against the truth.

    ``path``: a scores folder (``alight score --out``) or a dataset folder (scores in
    ``<dataset>/scores``); ``variant``: detector variant name (``gray``,
    ``invariant+window``, ...); ``out_dir``: where the outputs go (module doc);
    ``cfg``: settings (default :class:`EstimateConfig()`); ``progress``: tqdm bar over
    frames on stderr. Returns the metrics (as written to ``metrics.json``) plus
    ``summary_text`` (a short human summary) and ``files`` (paths written).
    Raises :class:`ScoresNotFoundError` when the variant has not been scored.
    """
    cfg = EstimateConfig() if cfg is None else cfg
    inp = _load_inputs(path, variant)
    seqs = _run_sequences(inp, cfg, progress)
    metrics = _metrics_doc(inp, cfg, seqs)
    files = _write_outputs(Path(out_dir), metrics, seqs, cfg)
    return {**metrics, "summary_text": _summary_text(metrics, files), "files": [str(p) for p in files]}
