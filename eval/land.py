"""``alight land``: one closed-loop landing, from a scenario to a run folder.

:func:`run_landing` builds the loop (:class:`alight.eval.loop.ClosedLoop`: render ->
detect -> estimate -> plan -> control -> plant, documented there) from a
:class:`~alight.eval.loop.LandConfig`, runs it with a progress bar and writes the run
folder: ``config.toml`` (the resolved scenario, written first), ``metrics.json``,
``trajectory.csv`` (control rate), ``detections.jsonl`` (camera rate), three plots
and, with ``video``, ``camera.mp4`` (the delivered images with the detections drawn).
Every file is written through the atomic temp-then-rename path
(:mod:`alight.runtime`). Touchdown is judged against the true deck.

``camera_mode = "geometric"`` replaces rendering and detection by projected corners
(labelled in every output, never the default); ``target_estimate = "truth"`` hands the
controllers the true platform state (labelled too).
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from .. import config as _config
from ..runtime import atomic_path, atomic_savefig, atomic_write_text, interrupts_held, is_interrupt
from ..estimation.consistency import chi2_mean_band
from .loop import ClosedLoop, LandConfig, LoopResult, RatesConfig

__all__ = ["PRESET_PREFIX", "LandConfig", "RatesConfig", "load_scenario", "run_landing", "write_interrupted_start", "landing_metrics",
           "format_metrics"]

PRESET_PREFIX = "land-"


def load_scenario(name: str | None = None, config_file: str | None = None) -> LandConfig:
    """A built-in scenario (``presets/land-<name>.toml``) or a TOML file, validated."""
    from ..config import ConfigError
    from ..render.dataset import PRESET_DIR

    if config_file is not None:
        return _config.load_toml(LandConfig, config_file)
    path = PRESET_DIR / f"{PRESET_PREFIX}{name or 'default'}.toml"
    if not path.is_file():
        known = sorted(p.stem[len(PRESET_PREFIX):] for p in PRESET_DIR.glob(f"{PRESET_PREFIX}*.toml"))
        raise ConfigError("--scenario", f"unknown scenario {name!r}; built-in: {', '.join(known)}")
    return _config.load_toml(LandConfig, path)


def run_landing(cfg: LandConfig, out_dir, video: bool = False, progress: bool = True) -> dict:
    """Fly one closed-loop landing; write the run folder; return the metrics dict.

    Whatever happens, the run folder ends valid: on Ctrl-C (also during start-up: scene
    build, planner set-up) it holds everything up to the interrupt with status
    "interrupted" and KeyboardInterrupt is raised again; an exception inside the loop
    writes the outputs so far with status "error" and its traceback in ``error.txt``,
    then is raised again."""
    from tqdm import tqdm

    out = Path(out_dir)
    with interrupts_held(raise_after=False) as held:   # the folder's first files are written whole
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.toml", _config.dumps_toml(cfg))
    if held:   # config.toml is there: the metrics say the run was stopped before it started
        _write_failed_start(out, cfg, KeyboardInterrupt())
        raise KeyboardInterrupt
    bar = tqdm(total=cfg.max_time_s, unit="sim s", desc=f"land {cfg.name}", disable=not progress, file=sys.stderr,
               dynamic_ncols=True, bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]")
    try:
        try:
            loop = ClosedLoop(cfg, keep_video=video)
        except BaseException as e:  # noqa: BLE001 - the run folder is written, then it is raised again
            _write_failed_start(out, cfg, e)
            if is_interrupt(e):   # an import cut by the Ctrl-C surfaces as ImportError & co.
                raise KeyboardInterrupt from e
            raise
        wall0, error = time.perf_counter(), None
        try:
            res = loop.run(progress=lambda t: bar.update(t - bar.n))
        except BaseException as e:  # noqa: BLE001 - outputs so far, then raised again
            if is_interrupt(e):     # (the loop handles its own; this is the instant around it)
                loop.status = "interrupted"
            else:
                error, loop.status = e, "error"
            res = loop.result(time.perf_counter() - wall0)
    finally:
        bar.close()
    metrics = landing_metrics(cfg, res, loop.camera.label)
    if error is not None:
        metrics["error"] = f"{type(error).__name__}: {error}"
    _write_outputs(out, cfg, metrics, res)
    if error is not None:
        atomic_write_text(out / "error.txt", "".join(traceback.format_exception(error)))
        raise error
    if res.status == "interrupted":
        raise KeyboardInterrupt
    return metrics


def write_interrupted_start(out_dir, cfg: LandConfig) -> None:
    """The run folder of a flight interrupted before it started (``alight land`` holds a
    Ctrl-C during its imports and the config's loading, then writes this):
    ``config.toml`` and ``metrics.json`` with status ``interrupted``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.toml", _config.dumps_toml(cfg))
    _write_failed_start(out, cfg, KeyboardInterrupt())


def _write_failed_start(out: Path, cfg: LandConfig, e: BaseException) -> None:
    """metrics.json (and error.txt) of a run that never flew: interrupted or failed while
    the loop was being built."""
    status = "interrupted" if is_interrupt(e) else "error"
    m = {"scenario": cfg.name, "seed": cfg.seed, "landed": False, "status": status,
         "reason": ("interrupted by the user during start-up (scene build, planner set-up)" if status == "interrupted"
                    else f"error during start-up: {type(e).__name__}: {e}"),
         "sim_time_s": 0.0, "camera_frames": 0, "detections": 0}
    atomic_write_text(out / "metrics.json", json.dumps(m, indent=2) + "\n")
    if status == "error":
        atomic_write_text(out / "error.txt", "".join(traceback.format_exception(e)))


def _outcome(cfg: LandConfig, res: LoopResult) -> tuple[bool, str]:
    td = res.touchdown
    if res.status == "touchdown" and td is not None:
        return td.success, "landed on the deck" if td.success else "touchdown failed: " + "; ".join(td.reasons)
    if res.status == "interrupted":
        return False, "interrupted by the user (partial run)"
    if res.status == "error":
        return False, "error inside the loop (partial run; the traceback is in error.txt)"
    return False, f"no touchdown within max_time_s = {cfg.max_time_s} s"


def _rmse(errors) -> float | None:
    return float(np.sqrt(np.mean(np.square(errors)))) if len(errors) else None


def _median_ms(seconds) -> float | None:
    return float(np.median(seconds) * 1e3) if len(seconds) else None


def landing_metrics(cfg: LandConfig, res: LoopResult, camera_label: str) -> dict:
    """``metrics.json`` of a run: outcome, timing, detection, estimator and planner figures."""
    landed, why = _outcome(cfg, res)
    est = [r for r in res.rows if not math.isnan(r.est_x)]
    pos_err = [math.dist((r.est_x, r.est_y, r.est_z), (r.target_x, r.target_y, r.target_z)) for r in est]
    land_err = [r.error for r in res.rows if r.mode == "land" and not math.isnan(r.error)]
    m = {
        "scenario": cfg.name, "seed": cfg.seed, "camera": camera_label,
        "variant": cfg.variant if cfg.camera_mode == "rendered" else "geometric",
        "target_estimate": ("ekf" if cfg.target_estimate == "ekf"
                            else "truth (TRUE platform state given to the controllers; an idealisation)"),
        "gimbal_pointing": cfg.gimbal.pointing,
        "wind_estimate": "on" if cfg.wind_estimate.enabled else "off",
        "wind_estimate_rmse_mps": _rmse([math.hypot(r.wind_est_x - r.wind_x, r.wind_est_y - r.wind_y)
                                         for r in res.rows if not math.isnan(r.wind_est_x)]),
        "landed": landed, "status": res.status, "reason": why,
        "time_to_land_s": res.t_end if res.status == "touchdown" else None,
        "sim_time_s": res.t_end, "wall_time_s": res.wall_s,
        "real_time_factor": res.t_end / res.wall_s if res.wall_s > 0 else None,
        "camera_frames": res.n_frames, "detections": res.n_detections,
        "detection_rate": res.n_detections / res.n_frames if res.n_frames else 0.0,
        "measurements_gated": res.n_gated, "lost_target_count": sum(1 for tr in res.transitions if tr.to_mode == "recover"),
        "go_arounds": sum(1 for tr in res.transitions if tr.to_mode == "go-around"),
        "landing_attempts": sum(1 for tr in res.transitions if tr.to_mode == "land"),
        "ekf_resets": res.ekf_resets,
        "estimator_position_rmse_m": _rmse(pos_err), "estimator_speed_rmse_mps": _rmse([r.est_v - r.target_v for r in est]),
        "landing_error_max_m": max(land_err) if land_err else None,
        "detect_ms_median": _median_ms(res.detect_s), "render_ms_median": _median_ms(res.render_s),
        "plans": len(res.plans), "plans_failed": sum(1 for p in res.plans if not p.success),
        "plan_solvers": sorted({p.solver for p in res.plans}),
        "plan_solve_ms_median": _median_ms([p.solve_time_s for p in res.plans]),
        **_navigation_metrics(cfg, res.rows), **_consistency_metrics(res), **_fault_metrics(cfg, res),
        **_link_metrics(cfg, res),
        "transitions": [{"t": tr.t, "from": tr.from_mode, "to": tr.to_mode, "reason": tr.reason} for tr in res.transitions],
        "events": [e.to_json() for e in res.events],
    }
    if res.touchdown is not None:
        m["touchdown"] = _touchdown_metrics(res.touchdown)
    if res.steady_rtf is not None:
        m["real_time_factor_after_first_frame"] = res.steady_rtf
    return m


def _navigation_metrics(cfg: LandConfig, rows) -> dict:
    """The own-state (navigation) estimate's errors against the plant's truth, and the
    target estimate's error relative to the quadrotor (what landing needs; a drifting
    position bias cancels there) beside the world-frame one."""
    from dataclasses import asdict

    own_p = [math.dist((r.nav_x, r.nav_y, r.nav_z), (r.x, r.y, r.z)) for r in rows]
    own_v = [math.dist((r.nav_vx, r.nav_vy, r.nav_vz), (r.vx, r.vy, r.vz)) for r in rows]
    att = np.degrees([[r.nav_roll - r.roll, r.nav_pitch - r.pitch, _wrap(r.nav_yaw - r.yaw)] for r in rows]) \
        if rows else np.zeros((0, 3))
    rel = [math.dist((r.est_x - r.nav_x, r.est_y - r.nav_y, r.est_z - r.nav_z),
                     (r.target_x - r.x, r.target_y - r.y, r.target_z - r.z)) for r in rows if not math.isnan(r.est_x)]
    return {"navigation": cfg.navigation.label, "navigation_params": asdict(cfg.navigation.params()),
            "own_position_rmse_m": _rmse(own_p), "own_velocity_rmse_mps": _rmse(own_v),
            "own_attitude_rmse_deg": [float(v) for v in np.sqrt(np.mean(att ** 2, axis=0))] if len(att) else None,
            "relative_position_rmse_m": _rmse(rel)}


def _link_metrics(cfg: LandConfig, res: LoopResult) -> dict:
    """The cooperative platform's link (``[platform_link]``): whether the flight software had
    one (a cooperative platform: an assumption, so said) and its reports sent and lost."""
    c = cfg.platform_link
    if not c.enabled:
        return {"platform_link": "none (the platform reports nothing)"}
    return {"platform_link": f"cooperative: acceleration reports at {c.rate_hz:g} Hz, {1e3 * c.latency_s:.0f} ms "
                             f"latency, {c.accel_sigma_mps2:g} m/s^2 noise + {c.accel_bias_sigma_mps2:g} m/s^2 bias, "
                             f"{100 * c.loss:.0f}% loss",
            "platform_reports_sent": int(res.platform_link.get("sent", 0)),
            "platform_reports_lost": int(res.platform_link.get("lost", 0))}


def _fault_metrics(cfg: LandConfig, res: LoopResult) -> dict:
    """What the faults (``[faults]``) did: counts of each fault's events (zero when it is
    off), the delivered frames' latency, the navigation's error and reported sigma during
    GNSS outages, the gusts. Only the flight's own span counts (events after its end are
    not)."""
    f = res.faults or {}
    counts = ("frames_dropped", "frames_dropped_in_bursts", "drop_bursts", "frames_frozen", "latency_spikes",
              "false_detections_injected", "false_detections_accepted", "false_detections_gated",
              "false_detections_unused", "arrivals_out_of_order")
    lat = [fr.latency_s for fr in res.frames if fr.arrived and fr.latency_s is not None]
    outages = [(a, min(b, res.t_end)) for a, b in f.get("gnss_outages", ()) if a < res.t_end]
    in_out = [r for r in res.rows if r.gnss_ok == 0]
    gusts = [g for g in f.get("gusts", ()) if g["t0"] < res.t_end]
    return {"faults": list(f.get("enabled", cfg.faults.enabled_names)),
            **{k: int(f.get(k, 0)) for k in counts},
            "measurements_too_old": int(f.get("measurements_too_old", 0)),
            "detections_delivered": sum(1 for fr in res.frames if fr.arrived and fr.detected),
            "latency_mean_s": float(np.mean(lat)) if lat else None,
            "latency_std_s": float(np.std(lat)) if lat else None,
            "latency_max_s": float(np.max(lat)) if lat else None,
            "gnss_outages": len(outages), "gnss_outage_s": float(sum(b - a for a, b in outages)),
            "own_position_error_max_in_outage_m": (max(math.dist((r.nav_x, r.nav_y, r.nav_z), (r.x, r.y, r.z))
                                                       for r in in_out) if in_out else None),
            "nav_sigma_max_m": (max(max(r.nav_sigma_x, r.nav_sigma_y, r.nav_sigma_z) for r in res.rows)
                                if res.rows else None),
            "gusts": len(gusts), "gust_peak_mps": max((g["amplitude_mps"] for g in gusts), default=None)}


def _wrap(a: float) -> float:
    from ..frames import wrap_angle

    return float(wrap_angle(a))


def _consistency_metrics(res: LoopResult) -> dict:
    """NEES (7-state and 3-D position, in the navigation frame with the consider covariance;
    see ``ClosedLoop._nees``) and NIS of the EKF, with chi-square 95% bands. NEES samples
    are taken once a second (the filter's errors are correlated over about that), NIS at
    every update (innovations of a consistent filter are white)."""
    every = 50   # control ticks per second at the default 50 Hz: one NEES sample a second
    nees = [(r.nees, r.nees_pos) for r in res.rows[::every] if not math.isnan(r.nees)]
    nis = [f.nis for f in res.frames if f.nis is not None]
    out = {"nees_mean": None, "nees_band_95": None, "nees_pos_mean": None, "nees_pos_band_95": None,
           "nees_samples": len(nees), "nis_mean": float(np.mean(nis)) if nis else None,
           "nis_band_95": chi2_mean_band(3, len(nis)), "nis_samples": len(nis)}
    if nees:
        a = np.array(nees)
        out.update(nees_mean=float(a[:, 0].mean()), nees_band_95=chi2_mean_band(7, len(a)),
                   nees_pos_mean=float(a[:, 1].mean()), nees_pos_band_95=chi2_mean_band(3, len(a)))
    return out


def _touchdown_metrics(td) -> dict:
    return {"on_deck": td.on_deck, "success": td.success, "reasons": list(td.reasons),
            "offset_from_tag_m": float(np.linalg.norm(np.asarray(td.offset_P)[:2])),
            "offset_P": [float(v) for v in td.offset_P],
            "relative_velocity_W": [float(v) for v in td.v_rel_W],
            "descent_speed_mps": float(td.descent_speed), "horizontal_speed_mps": float(td.horizontal_speed),
            "tilt_deg": math.degrees(td.tilt), "failure_mode": td.failure_mode, "settle_time_s": td.settle_time_s,
            "peak_contact_force_n": float(td.peak_force_n),
            "rest_offset_P": None if td.rest_offset_P is None else [float(v) for v in td.rest_offset_P]}


def _draw(png: np.ndarray, fd) -> np.ndarray:
    import cv2

    img = np.ascontiguousarray(png[..., ::-1])
    if fd.roi is not None:
        cv2.rectangle(img, (fd.roi.u0, fd.roi.v0), (fd.roi.u1 - 1, fd.roi.v1 - 1), (255, 200, 0), 1)
    for d in fd.detections:
        pts = np.round(d.corners_px * 4).astype(np.int32)  # 2 fractional bits, pixel-centre coordinates
        cv2.polylines(img, [pts], True, (0, 255, 0), 1, cv2.LINE_AA, shift=2)
    return np.ascontiguousarray(img[..., ::-1])


def _write_outputs(out: Path, cfg: LandConfig, metrics: dict, res: LoopResult) -> None:
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    rows = [r.as_dict() for r in res.rows]
    if rows:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        atomic_write_text(out / "trajectory.csv", buf.getvalue())
    atomic_write_text(out / "detections.jsonl", "".join(json.dumps(f.to_json()) + "\n" for f in res.frames))
    if rows:
        _plots(out, cfg, metrics, rows)
    if res.video:
        _video(out / "camera.mp4", [_draw(img, fd) for img, fd in res.video], cfg.rates.camera_hz)


def _plots(out: Path, cfg: LandConfig, metrics: dict, rows: list[dict]) -> None:
    """top_view.png, altitude_distance.png, estimate_vs_truth.png (matplotlib Figure objects:
    no pyplot, no backend switch)."""
    from matplotlib.figure import Figure

    a = {k: np.array([r[k] for r in rows], dtype=float) for k in rows[0] if k != "mode"}
    label = f"{cfg.name}: {metrics['camera']}, {metrics['reason']}"
    fig = Figure(figsize=(6, 5))
    ax = fig.add_subplot()
    ax.plot(a["target_x"], a["target_y"], "k-", label="platform (truth)")
    ax.plot(a["x"], a["y"], "b-", label="quadrotor")
    ax.plot(a["est_x"], a["est_y"], "r:", label="target estimate")
    ax.plot(a["x"][-1], a["y"][-1], "bo")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel="East x [m]", ylabel="North y [m]")
    _finish(fig, ax, label, out / "top_view.png")

    fig = Figure(figsize=(7, 5))
    axs = fig.subplots(2, 1, sharex=True)
    axs[0].plot(a["t"], a["z"] - a["target_z"], label="height above the tag")
    axs[0].set_ylabel("[m]")
    axs[1].plot(a["t"], a["rel_distance"], label="distance to the tag")
    axs[1].set(ylabel="[m]", xlabel="t [s]")
    axs[1].legend(fontsize=8)
    _finish(fig, axs[0], label, out / "altitude_distance.png")

    fig = Figure(figsize=(7, 6))
    axs = fig.subplots(3, 1, sharex=True)
    for ax, k, name in zip(axs, ("x", "y", "v"), ("x [m]", "y [m]", "speed [m/s]")):
        ax.plot(a["t"], a[f"target_{k}"], "k-", label="truth")
        ax.plot(a["t"], a[f"est_{k}"], "r:", label="EKF" if cfg.target_estimate == "ekf" else "truth fed")
        ax.set_ylabel(name)
    axs[-1].set_xlabel("t [s]")
    _finish(fig, axs[0], label, out / "estimate_vs_truth.png")


def _finish(fig, ax, title: str, path: Path) -> None:
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)


def _video(path: Path, frames_: list[np.ndarray], fps: float) -> None:
    """MP4 through imageio-ffmpeg (a pinned dependency that ships its ffmpeg binary)."""
    import imageio.v2 as iio

    with atomic_path(path, ".mp4") as tmp:
        with iio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
            for f in frames_:
                w.append_data(f)


def _num(v, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def format_metrics(m: dict) -> str:
    lines = [f"{m['scenario']}: {'LANDED' if m['landed'] else 'NOT LANDED'} - {m['reason']}",
             f"  camera: {m['camera']}; detector: {m['variant']}"
             + ("; gimbal pointed at the target estimate" if m.get("gimbal_pointing") == "target" else ""),
             f"  sim {m['sim_time_s']:.1f} s in {m['wall_time_s']:.1f} s wall (real-time factor {m['real_time_factor']:.2f}x"
             + (f", {m['real_time_factor_after_first_frame']:.2f}x after the first frame's compile"
                if m.get("real_time_factor_after_first_frame") else "") + ")",
             f"  detections {m['detections']}/{m['camera_frames']} frames ({100 * m['detection_rate']:.0f}%), "
             f"lost target {m['lost_target_count']}x, EKF resets {m['ekf_resets']}"]
    lines.append(f"  navigation: {m['navigation']}; own-state RMSE: position {_num(m['own_position_rmse_m'], 3)} m, "
                 f"velocity {_num(m['own_velocity_rmse_mps'], 3)} m/s"
                 + (f"; wind estimate RMSE {m['wind_estimate_rmse_mps']:.2f} m/s"
                    if m.get("wind_estimate_rmse_mps") is not None else ""))
    if m.get("estimator_position_rmse_m") is not None:
        lines.append(f"  target estimate RMSE: position {m['estimator_position_rmse_m']:.3f} m (world), "
                     f"{_num(m['relative_position_rmse_m'], 3)} m (relative to the quadrotor), "
                     f"speed {m['estimator_speed_rmse_mps']:.3f} m/s")
    if m.get("nees_pos_mean") is not None:
        b, bp, bn = m["nees_band_95"], m["nees_pos_band_95"], m["nis_band_95"]
        lines.append(f"  consistency: NEES {m['nees_mean']:.2f} (95% band {b[0]:.2f}-{b[1]:.2f}), position NEES "
                     f"{m['nees_pos_mean']:.2f} ({bp[0]:.2f}-{bp[1]:.2f}), NIS {_num(m['nis_mean'], 2)}"
                     + (f" ({bn[0]:.2f}-{bn[1]:.2f})" if bn else ""))
    if "touchdown" in m:
        t = m["touchdown"]
        lines.append(f"  touchdown: {t['offset_from_tag_m']:.3f} m from the tag centre, descent {t['descent_speed_mps']:.2f} m/s, "
                     f"horizontal {t['horizontal_speed_mps']:.2f} m/s, tilt {t['tilt_deg']:.1f} deg; "
                     + (f"settled in {t['settle_time_s']:.2f} s" if t["settle_time_s"] is not None
                        else t["failure_mode"] or "-")
                     + f", peak contact force {t['peak_contact_force_n']:.0f} N")
    if m.get("faults"):
        lines.append(f"  faults ({', '.join(m['faults'])}): dropped {m['frames_dropped']} frames, frozen "
                     f"{m['frames_frozen']}, false detections {m['false_detections_injected']} (accepted "
                     f"{m['false_detections_accepted']}, gated {m['false_detections_gated']}), latency "
                     f"{_num(m['latency_mean_s'], 3)} +- {_num(m['latency_std_s'], 3)} s ({m['latency_spikes']} "
                     f"spikes, {m['measurements_too_old']} too old), GNSS outage {m['gnss_outage_s']:.1f} s, "
                     f"gusts {m['gusts']}")
    if m.get("platform_reports_sent") is not None:
        lines.append(f"  platform link: {m['platform_link']}; {m['platform_reports_sent']} reports sent, "
                     f"{m['platform_reports_lost']} lost")
    lines.append(f"  plans: {m['plans']} ({m['plans_failed']} failed), solvers {', '.join(m['plan_solvers']) or '-'}")
    return "\n".join(lines)
