"""``alight calibrate``: the measurement noise model fitted to a scored dataset.

What the filter's measurement model (:class:`~alight.estimation.measurement.MeasurementNoiseConfig`,
``model = "pnp"``) needs from a detector, read off its detections against the dataset's
ground truth, for one detector variant:

* Per detection, the error of the chosen tag's position in the camera frame,
  ``e = p_CF(detected) - p_CF(true)`` (3,) [m] (the detector's own pose, LM-refined; the
  truth from ``frames.jsonl``, the same tag level).
* The SYSTEMATIC part: each sequence's mean error, as the range error's fraction of the
  range (``(|p| - |p_true|) / |p_true|``) and the tag centre's image offset [px] per axis
  (``f (x/z - x_true/z_true)``, the same for y); ``bias_range_frac`` and
  ``bias_lateral_px`` are their RMS over the sequences (a consider covariance in the
  filter: it does not average out).
* The WHITE part: the errors less their sequence's mean, ``r``, whose model covariance
  is ``sigma_px^2 A + sigma_common_px^2 B`` (the four-corner pose's Jacobian covariance,
  :func:`~alight.estimation.measurement.pnp_covariance_C`, at the true pose: ``A`` for
  independent corner noise, ``B`` for a shift common to the four corners), times
  ``1 - 1/n`` for a sequence of n detections (its own mean was taken out). Maximum
  likelihood of (``sigma_px``, ``sigma_common_px``) over all residuals: a log grid, then
  a finer one around its best point. The mean normalised error ``r^T S^-1 r`` at the fit
  is reported (3 expected).

The detections used: every frame whose score record has a chosen tag with a pose, that
tag in frame in the truth, optionally within a range band (``--range``). Outputs
``calibration.json`` (the fit, per-sequence biases, settings) and ``noise.toml`` (the
fitted ``[noise]`` table, for ``alight estimate --config`` or a landing's ``[noise]``)
in the output folder, both written to a temporary name and renamed.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import InputError
from ..estimation.measurement import pnp_covariance_C
from ..runtime import atomic_write_text
from .estimate import _chosen, _load_inputs

__all__ = ["CalibrationResult", "CalibrationSample", "calibrate", "fit_noise", "run_calibrate"]


@dataclass(frozen=True)
class CalibrationResult:
    """The fitted noise model of one detector variant on one scored dataset.

    ``sigma_px``, ``sigma_common_px`` [px]: the white corner noise; ``bias_range_frac``,
    ``bias_lateral_px``: the systematic terms; ``mean_nis``: the mean normalised residual
    at the fit (3 expected); ``n``: detections used; ``sequences``: per sequence
    (index, n, mean range fraction, mean image offset u, v [px]); ``input``: the images the
    variant was scored on ("delivered", or "oracle-radiance": the renderer's EXR, labelled)."""

    variant: str
    n: int
    sigma_px: float
    sigma_common_px: float
    bias_range_frac: float
    bias_lateral_px: float
    mean_nis: float
    range_m: tuple[float, float]
    sequences: tuple[tuple[int, int, float, float, float], ...]
    input: str = "delivered"


@dataclass(frozen=True)
class CalibrationSample:
    """One detection: its sequence, its position error and the true pose it was made at."""

    sequence: int
    err_C: np.ndarray        # (3,) [m]
    p_C: np.ndarray          # (3,) [m] the true tag centre in C
    R_CF: np.ndarray         # (3, 3) the true rotation
    f_px: float              # [px] at the detection's scale
    size_m: float            # [m] the tag's side


def _truth_of(rec, det: dict):
    for tag in rec.tags:
        if tag.family == det["family"] and int(tag.tag_id) == int(det["tag_id"]):
            return tag
    return None


def _samples(inp, range_m: tuple[float, float]) -> list[CalibrationSample]:
    out = []
    for seq, pairs in inp.groups.items():
        sizes = inp.pads.get(seq, {})
        for rec, sc in pairs:
            det = _chosen(sc)
            tag = _truth_of(rec, det) if det is not None else None
            size = sizes.get((det["family"], det["tag_id"])) if det is not None else None
            if tag is None or size is None or not tag.in_frame:
                continue
            T_true = np.asarray(tag.T_CF, dtype=float)
            p_true = T_true[:3, 3]
            if not range_m[0] <= float(np.linalg.norm(p_true)) <= range_m[1]:
                continue
            p = np.asarray(det["T_CF"], dtype=float)[:3, 3]
            out.append(CalibrationSample(seq, p - p_true, p_true, T_true[:3, :3],
                                         inp.f_px * float(sc.get("scale") or 1.0), size))
    return out


def _sequence_bias(samples: list[CalibrationSample]) -> tuple[dict, tuple]:
    """(sequence -> mean error (3,) [m], per-sequence rows (index, n, range frac, du, dv))."""
    means, rows = {}, []
    for seq in sorted({s.sequence for s in samples}):
        ss = [s for s in samples if s.sequence == seq]
        means[seq] = np.mean([s.err_C for s in ss], axis=0)
        frac = [(np.linalg.norm(s.p_C + s.err_C) - np.linalg.norm(s.p_C)) / np.linalg.norm(s.p_C) for s in ss]
        duv = np.mean([s.f_px * ((s.p_C + s.err_C)[:2] / (s.p_C + s.err_C)[2] - s.p_C[:2] / s.p_C[2]) for s in ss],
                      axis=0)                                 # the tag centre's image offset (u, v) [px]
        rows.append((seq, len(ss), float(np.mean(frac)), float(duv[0]), float(duv[1])))
    return means, tuple(rows)


def _nll_grid(r: np.ndarray, A: np.ndarray, B: np.ndarray, sig: np.ndarray, com: np.ndarray) -> np.ndarray:
    """(len(sig), len(com)) negative log-likelihood (up to a constant) of residuals r (N, 3)
    under covariances sig^2 A + com^2 B, A and B (N, 3, 3)."""
    out = np.empty((sig.size, com.size))
    for i, s in enumerate(sig):
        S = s * s * A[None] + (com * com)[:, None, None, None] * B[None]      # (C, N, 3, 3)
        _, logdet = np.linalg.slogdet(S)
        q = np.einsum("cni,cni->cn", np.linalg.solve(S, r[None, :, :, None])[..., 0], r[None])
        out[i] = np.sum(logdet + q, axis=1)
    return out


def _fit_white(r: np.ndarray, A: np.ndarray, B: np.ndarray) -> tuple[float, float, float]:
    """(sigma_px, sigma_common_px, mean normalised residual) by maximum likelihood."""
    sig, com = np.geomspace(0.01, 5.0, 64), np.concatenate([[0.0], np.geomspace(0.002, 5.0, 63)])
    for _ in range(2):
        nll = _nll_grid(r, A, B, sig, com)
        i, j = np.unravel_index(np.argmin(nll), nll.shape)
        s_best, c_best = sig[i], com[j]
        sig = np.linspace(sig[max(i - 1, 0)], sig[min(i + 1, sig.size - 1)], 41)
        com = np.linspace(com[max(j - 1, 0)], com[min(j + 1, com.size - 1)], 41)
    S = s_best ** 2 * A + c_best ** 2 * B
    nis = np.einsum("ni,ni->n", np.linalg.solve(S, r[..., None])[..., 0], r)
    return float(s_best), float(c_best), float(np.mean(nis))


def fit_noise(samples: list[CalibrationSample], variant: str = "") -> CalibrationResult:
    """Fit the noise model (module doc) to detections. InputError below 10 of them."""
    if len(samples) < 10:
        raise InputError(f"{len(samples)} usable detections of variant {variant!r}: need at least 10 to calibrate")
    means, rows = _sequence_bias(samples)
    n_of = {row[0]: row[1] for row in rows}
    r = np.array([s.err_C - means[s.sequence] for s in samples])
    shrink = np.array([1.0 - 1.0 / n_of[s.sequence] for s in samples])[:, None, None]
    A = np.array([pnp_covariance_C(s.p_C, s.R_CF, s.f_px, s.size_m, 1.0, 0.0) for s in samples]) * shrink
    B = np.array([pnp_covariance_C(s.p_C, s.R_CF, s.f_px, s.size_m, 0.0, 1.0) for s in samples]) * shrink
    sigma, common, nis = _fit_white(r, A, B)
    ranges = [float(np.linalg.norm(s.p_C)) for s in samples]
    return CalibrationResult(
        variant=variant, n=len(samples), sigma_px=sigma, sigma_common_px=common,
        bias_range_frac=float(np.sqrt(np.mean([row[2] ** 2 for row in rows]))),
        bias_lateral_px=float(np.sqrt(np.mean([(row[3] ** 2 + row[4] ** 2) / 2.0 for row in rows]))),
        mean_nis=nis, range_m=(min(ranges), max(ranges)), sequences=rows)


def calibrate(inp, range_m: tuple[float, float] = (0.0, math.inf)) -> CalibrationResult:
    """Fit the measurement noise model to the detections of a loaded scored dataset
    (module doc). InputError, naming the scores, when fewer than 10 detections qualify."""
    samples = _samples(inp, range_m)
    if len(samples) < 10:
        raise InputError(f"{inp.scores}: {len(samples)} usable detections of variant {inp.variant!r} "
                         f"(a chosen tag with a pose, in frame, range {range_m[0]:g}-{range_m[1]:g} m): "
                         "need at least 10 to calibrate")
    return dataclasses.replace(fit_noise(samples, inp.variant), input=inp.input)


def _noise_toml(res: CalibrationResult, dataset: Path) -> str:
    return (f"# alight calibrate: variant {res.variant!r} on {dataset}, {res.n} detections at "
            f"{res.range_m[0]:.2f}-{res.range_m[1]:.2f} m; mean normalised residual {res.mean_nis:.2f} (3 expected)\n"
            "[noise]\n"
            'model = "pnp"\n'
            f"sigma_px = {res.sigma_px:.4g}\n"
            f"sigma_common_px = {res.sigma_common_px:.4g}\n"
            f"bias_range_frac = {res.bias_range_frac:.4g}\n"
            f"bias_lateral_px = {res.bias_lateral_px:.4g}\n")


def summary_text(res: CalibrationResult) -> str:
    oracle = "" if res.input == "delivered" else f" (scored on {res.input.upper()}, not the delivered images)"
    lines = [f"calibrated {res.variant}{oracle}: {res.n} detections at {res.range_m[0]:.2f}-{res.range_m[1]:.2f} m",
             f"  white corner noise   sigma_px = {res.sigma_px:.3f} px, sigma_common_px = {res.sigma_common_px:.3f} px "
             f"(mean normalised residual {res.mean_nis:.2f}, 3 expected)",
             f"  systematic (RMS over sequences)   bias_range_frac = {res.bias_range_frac:.5f}, "
             f"bias_lateral_px = {res.bias_lateral_px:.3f} px",
             "  per sequence: index, detections, range error [%], image offset u, v [px]"]
    lines += [f"    {seq:3d} {n:4d} {100 * fr:+.3f} {du:+.3f} {dv:+.3f}" for seq, n, fr, du, dv in res.sequences]
    return "\n".join(lines)


def run_calibrate(path, variant: str, out_dir, range_m: tuple[float, float] = (0.0, math.inf)) -> CalibrationResult:
    """Calibrate on ``path`` (a dataset folder with ``scores/`` or an ``alight score``
    output folder) for ``variant``; writes ``calibration.json`` and ``noise.toml`` into
    ``out_dir``."""
    if not range_m[0] < range_m[1]:
        raise InputError(f"--range: expected MIN < MAX [m], got {range_m[0]:g}-{range_m[1]:g}")
    inp = _load_inputs(path, variant)
    res = calibrate(inp, range_m)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"dataset": str(inp.dataset), "scores": str(inp.scores), "variant": res.variant, "n": res.n,
           "input": inp.input, "camera": inp.camera,
           "range_m": list(res.range_m), "requested_range_m": [range_m[0], range_m[1] if math.isfinite(range_m[1])
                                                               else None],
           "noise": {"model": "pnp", "sigma_px": res.sigma_px, "sigma_common_px": res.sigma_common_px,
                     "bias_range_frac": res.bias_range_frac, "bias_lateral_px": res.bias_lateral_px},
           "mean_normalised_residual": res.mean_nis,
           "sequences": [{"index": s, "n": n, "range_error_frac": fr, "image_offset_px": [du, dv]}
                         for s, n, fr, du, dv in res.sequences]}
    atomic_write_text(out / "calibration.json", json.dumps(doc, indent=2) + "\n")
    atomic_write_text(out / "noise.toml", _noise_toml(res, inp.dataset))
    return res
