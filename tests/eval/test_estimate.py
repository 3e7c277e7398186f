"""`alight estimate` (alight.eval.estimate) as a function: chain against the renderer's truth, end to end
on a tiny dataset.

One rendered dataset (2 sequences x 10 frames at 160x120, 2 spp: a stabilised and a
body-fixed camera tilted 5 deg forward, the quadrotor gliding 2.2 -> 2.0 m above a pad
moving straight at 1 m/s), scored once with the ``gray`` variant (the ``scored`` fixture,
tests/eval/conftest.py).
"""

import csv
import json
import math
import os
import shutil

import numpy as np
import pytest

from alight.config import ConfigError, from_dict
from alight.estimation.ekf import EKFConfig
from alight.estimation.measurement import frame_chain
from alight.eval.estimate import EstimateConfig, ScoresNotFoundError, resolve_inputs, run_estimate
from alight.scenes.quadrotor import T_WC_from_body

@pytest.fixture(scope="module")
def result(scored, tmp_path_factory):
    ds, scores = scored
    out = tmp_path_factory.mktemp("est_out")
    return out, run_estimate(scores, "gray", out, progress=False)


# ----------------------------------------------------------------------------- chain


def test_chain_on_true_poses_reproduces_truth_on_every_frame(scored):
    from alight.render.dataset import DatasetConfig, expand
    from alight.render.manifest import read_dataset_meta, read_frames
    from alight.scenes.scenario import TAG_LIFT

    ds, _ = scored
    meta = read_dataset_meta(ds)
    seqs = {s.index: s.config for s in expand(from_dict(DatasetConfig, meta["config"]))}
    recs = read_frames(ds)
    assert len(recs) == 20 and {seqs[0].scenario.camera_mount.mount, seqs[1].scenario.camera_mount.mount} == {
        "gimbal", "body"}
    tilt = []
    for rec in recs:
        scen = seqs[rec.sequence].scenario
        T_WB, T_WC = np.asarray(rec.T_WB), np.asarray(rec.T_WC)
        np.testing.assert_allclose(T_WC_from_body(T_WB, scen.camera_mount), T_WC, atol=1e-12)
        ch = frame_chain(T_WB, scen.camera_mount)
        np.testing.assert_allclose(ch.R_WC, T_WC[:3, :3], atol=1e-12)
        p_deck = np.asarray(rec.T_WP)[:3, 3] + [0.0, 0.0, scen.platform.deck_height + TAG_LIFT]
        for tag in rec.tags:
            T_CF = np.asarray(tag.T_CF)
            p_true = (T_WC @ T_CF)[:3, 3]
            assert np.linalg.norm(ch.position_W(T_CF) - p_true) < 1e-9
            assert np.linalg.norm(p_true - p_deck) < 1e-9
        tilt.append(math.degrees(math.acos(min(1.0, T_WB[2, 2]))))
    assert max(tilt) > 0.05          # the glide tilts the body: the body mount's angles are non-trivial


def test_config_validation():
    cfg = from_dict(EstimateConfig, {"ekf": {"q_v": 0.5}, "noise": {"model": "constant"}, "latency_s": 0.03})
    assert cfg.ekf.q_v == 0.5 and cfg.noise.model == "constant" and cfg.latency_s == 0.03
    with pytest.raises(ConfigError, match="noise.model"):
        from_dict(EstimateConfig, {"noise": {"model": "quadratic"}})
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(EstimateConfig, {"latency": 0.1})
    with pytest.raises(ConfigError, match="latency_s"):
        from_dict(EstimateConfig, {"latency_s": -1.0})


# ----------------------------------------------------------------------------- end to end


def test_run_estimate_accuracy_and_outputs(result):
    out, m = result
    o = m["overall"]
    assert m["variant"] == "gray" and m["sequences"] == 2 and m["frames"] == 20
    assert o["frames_with_detection"] >= 18
    assert o["position_rmse_m"] < 0.05, o
    assert o["filtered_position_rmse_m"] < 0.05, o
    assert o["speed_rmse_mps"] < 0.3 and o["heading_rmse_deg"] < 20.0, o
    assert o["resets"] == 0 and o["gated"] == 0
    assert all(s["time_to_lock_s"] == pytest.approx(0.2) for s in m["per_sequence"])   # 2 frames at 10 Hz
    for name in ("estimates.csv", "track.csv", "metrics.json", "estimate_config.toml",
                 "plots/top_view.png", "plots/position_error.png", "plots/speed_heading.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]      # no temporaries left
    disk = json.loads((out / "metrics.json").read_text())
    for key in ("variant", "dataset", "estimate_config", "overall", "per_sequence", "nees_state", "notes"):
        assert key in disk, key
    for key in ("position_rmse_m", "position_rmse_horizontal_m", "velocity_rmse_mps", "speed_rmse_mps",
                "heading_rmse_deg", "nees_mean", "time_to_lock_s", "resets", "gated", "measurements"):
        assert key in disk["overall"] and key in disk["per_sequence"][0], key
    assert disk["estimate_config"]["ekf"]["rate_hz"] == 200.0
    rows = list(csv.DictReader((out / "estimates.csv").open()))
    assert len(rows) == 20 and {"sequence", "t", "x", "y", "z", "theta", "v", "omega", "vz", "x_true", "nees"} <= set(rows[0])
    assert "position RMSE" in m["summary_text"] and "short" in m["summary_text"]
    assert all(p.endswith((".csv", ".json", ".toml", ".png")) for p in m["files"])


def test_dataset_folder_works_and_latency_semantics(scored, tmp_path):
    """A dataset folder finds <dataset>/scores. With zero latency a frame's detection arrives at
    its own frame time, so the realtime estimate there equals the filtered one; with latency it
    does not (it only holds the previous frames)."""
    ds, _ = scored
    m0 = run_estimate(ds, "gray", tmp_path / "a", EstimateConfig(latency_s=0.0), progress=False)
    run_estimate(ds, "gray", tmp_path / "b", EstimateConfig(latency_s=0.03), progress=False)
    assert m0["dataset"] == str(ds) and m0["overall"]["position_rmse_m"] < 0.05

    def rows(d):
        return [r for r in csv.DictReader((d / "estimates.csv").open()) if r["measurement"] == "updated"]

    r0, r1 = rows(tmp_path / "a"), rows(tmp_path / "b")
    assert r0 and r1
    for r in r0:
        assert float(r["x"]) == pytest.approx(float(r["x_filtered"]), abs=1e-9)
    assert max(abs(float(r["x"]) - float(r["x_filtered"])) for r in r1) > 1e-4


def test_compiled_backend_gives_the_same_metrics(scored, result, tmp_path):
    _, scores = scored
    m = run_estimate(scores, "gray", tmp_path, EstimateConfig(ekf=EKFConfig(backend="numba")), progress=False)
    a, b = m["overall"], result[1]["overall"]
    for key in ("position_rmse_m", "speed_rmse_mps", "nees_mean", "filtered_position_rmse_m"):
        assert a[key] == pytest.approx(b[key], rel=1e-9), key


def test_missing_variant_and_bad_paths(scored, tmp_path):
    ds, scores = scored
    with pytest.raises(ScoresNotFoundError, match=r"alight score .* --variants invariant\+window"):
        run_estimate(ds, "window+invariant", tmp_path, progress=False)       # canonical name in the hint
    with pytest.raises(ScoresNotFoundError, match="scored here: gray"):
        run_estimate(scores, "invariant", tmp_path, progress=False)
    with pytest.raises(FileNotFoundError, match="neither a dataset"):
        run_estimate(tmp_path, "gray", tmp_path / "out", progress=False)
    with pytest.raises(ValueError, match="unknown detector variant"):
        run_estimate(ds, "sharpen", tmp_path, progress=False)


def test_scores_folder_elsewhere_with_plus_variant(scored, tmp_path, monkeypatch):
    """A scores folder outside the dataset, whose summary.json names the dataset relative to
    the folder `alight score` ran in (and no settings stamp), and a '+' variant file name."""
    ds, scores = scored
    other = tmp_path / "scores_elsewhere"
    other.mkdir()
    shutil.copy(scores / "gray.jsonl", other / "invariant+window.jsonl")
    summary = json.loads((scores / "summary.json").read_text())
    summary["dataset"] = os.path.relpath(ds, tmp_path.parent)      # `alight score` run from there
    (other / "summary.json").write_text(json.dumps(summary))
    monkeypatch.chdir(tmp_path)
    d, s, name = resolve_inputs(other, "window+invariant")
    assert (d.resolve(), s, name) == (ds.resolve(), other, "invariant+window")
    m = run_estimate(other, "invariant+window", tmp_path / "out", progress=False)
    assert m["variant"] == "invariant+window" and (tmp_path / "out" / "metrics.json").is_file()


def test_estimate_plots_without_pyplot(scored, tmp_path):
    """The plots are bare Figures: `run_estimate` neither imports pyplot nor picks a backend."""
    import subprocess
    import sys

    _, scores = scored
    code = ("import sys; from alight.eval.estimate import EstimateConfig, run_estimate; "
            f"run_estimate({str(scores)!r}, 'gray', {str(tmp_path / 'e')!r}, "
            "EstimateConfig(), progress=False); "
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "e" / "plots").iterdir()) == [
        "position_error.png", "speed_heading.png", "top_view.png"]
