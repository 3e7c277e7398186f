"""`alight calibrate` (alight.eval.calibrate): the noise model's fit recovers known corner noise
through the detectors' own pose solver, and the command works end to end on a tiny scored
dataset (the ``scored`` fixture, tests/eval/conftest.py)."""

import json
import math
import tomllib

import numpy as np
import pytest

from alight import frames
from alight.config import InputError, from_dict
from alight.detector.backends.common import pose_T_CF
from alight.eval.calibrate import CalibrationSample, fit_noise, run_calibrate
from alight.eval.estimate import EstimateConfig
from alight.scenes.tags import square_corners_F

K = np.array([[400.0, 0.0, 319.5], [0.0, 400.0, 239.5], [0.0, 0.0, 1.0]])
SIZE = 0.4


def _samples(rng, sigma, common, bias_px, n_seq=6, n_per=150):
    """Detections whose corners carry white noise sigma [px] per axis, a common shift common
    [px] per axis (new every frame) and, per sequence, a fixed image offset of bias_px [px]
    in a random direction; poses solved by the detectors' IPPE + LM solver."""
    out = []
    for seq in range(n_seq):
        d = rng.normal(size=2)
        offset = bias_px * d / np.linalg.norm(d)
        for _ in range(n_per):
            R = frames.rot_x(rng.uniform(-0.3, 0.3)) @ frames.rot_y(rng.uniform(-0.3, 0.3)) @ frames.rot_z(
                rng.uniform(-np.pi, np.pi))
            T = frames.make_T(R, [rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(2.0, 4.0)])
            uv = frames.transform_points(T, square_corners_F(SIZE)) @ K.T
            corners = uv[:, :2] / uv[:, 2:] + rng.normal(0.0, sigma, (4, 2)) + rng.normal(0.0, common, 2) + offset
            est = pose_T_CF(corners, SIZE, K)
            out.append(CalibrationSample(seq, est[:3, 3] - T[:3, 3], T[:3, 3], T[:3, :3], 400.0, SIZE))
    return out


def test_fit_recovers_known_corner_noise_and_bias(rng):
    """900 detections at 2-4 m (tags of 40-80 px), sigma 0.2 px, common 0.08 px, a 0.3 px offset
    per sequence: sigma within 7%, common within 0.04 px, each sequence's image offset within
    0.05 px of its 0.3 px and the lateral bias (a std per axis) 0.3 / sqrt(2) within 0.03 px,
    the range bias near 0 (the offset does not change the size), the normalised residual
    3 +- 0.3."""
    res = fit_noise(_samples(rng, 0.2, 0.08, 0.3), "synthetic")
    assert res.n == 900 and len(res.sequences) == 6
    assert abs(res.sigma_px / 0.2 - 1.0) < 0.07, res
    assert abs(res.sigma_common_px - 0.08) < 0.04, res
    assert all(abs(math.hypot(du, dv) - 0.3) < 0.05 for _, _, _, du, dv in res.sequences), res.sequences
    assert abs(res.bias_lateral_px - 0.3 / math.sqrt(2.0)) < 0.03, res
    assert res.bias_range_frac < 0.0005, res
    assert abs(res.mean_nis - 3.0) < 0.3, res


def test_fit_finds_no_common_shift_where_there_is_none(rng):
    res = fit_noise(_samples(rng, 0.3, 0.0, 0.0, n_seq=3), "synthetic")
    assert abs(res.sigma_px / 0.3 - 1.0) < 0.07 and res.sigma_common_px < 0.05, res


def test_too_few_detections_is_a_clear_error(rng):
    with pytest.raises(InputError, match="need at least 10"):
        fit_noise(_samples(rng, 0.2, 0.0, 0.0, n_seq=1, n_per=5))


def test_calibrate_command_on_a_scored_dataset(scored, tmp_path, capsys):
    """`alight calibrate` on the tiny rendered dataset: every chosen detection used, the fit's
    files written, noise.toml loads as an EstimateConfig and `alight estimate` runs on it; a
    range band with no detections and an unscored variant are clear errors."""
    from alight.cli import main

    ds, scores = scored
    n_chosen = sum(bool(json.loads(line).get("chosen")) for line in (scores / "gray.jsonl").read_text().splitlines())
    assert main(["calibrate", str(scores), "--variant", "gray", "--out", str(tmp_path / "cal")]) == 0
    out = capsys.readouterr().out
    assert "calibrated gray:" in out and "sigma_px" in out
    doc = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert doc["n"] == n_chosen >= 10 and sum(s["n"] for s in doc["sequences"]) == n_chosen
    assert doc["input"] == "delivered" and "ORACLE" not in out
    assert 1.8 < doc["range_m"][0] <= doc["range_m"][1] < 2.6, doc["range_m"]    # the glide: 2.2 -> 2.0 m above the pad
    noise = tomllib.loads((tmp_path / "cal" / "noise.toml").read_text())["noise"]
    assert math.isclose(noise["sigma_px"], doc["noise"]["sigma_px"], rel_tol=1e-3) and noise["sigma_px"] > 0.0
    cfg = from_dict(EstimateConfig, {"noise": noise})
    assert cfg.noise.bias_lateral_px == pytest.approx(doc["noise"]["bias_lateral_px"], rel=1e-3)
    assert main(["estimate", str(scores), "--variant", "gray", "--out", str(tmp_path / "est"),
                 "--config", str(tmp_path / "cal" / "noise.toml"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["calibrate", str(scores), "--variant", "gray", "--out", str(tmp_path / "c2"),
                 "--range", "5", "6"]) == 2
    assert "need at least 10" in capsys.readouterr().err
    assert main(["calibrate", str(ds), "--variant", "invariant", "--out", str(tmp_path / "c3")]) == 2
    assert "alight score" in capsys.readouterr().err
    with pytest.raises(InputError, match="--range"):
        run_calibrate(scores, "gray", tmp_path / "c4", (3.0, 1.0))
