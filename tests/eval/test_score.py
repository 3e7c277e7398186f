"""`alight score` and `alight detect` end to end on a tiny rendered dataset."""

import json
from pathlib import Path

import numpy as np
import pytest

from alight.cli import main
from alight.config import from_dict
from alight.eval.score import score
from alight.render.dataset import DatasetConfig, generate
from alight.render.manifest import read_frames

TINY = {
    "name": "tiny-score", "seed": 3, "rate_hz": 10.0,
    "scenario": {"duration": 0.3, "sun": {"model": "directional", "elevation_deg": 60.0},
                 "approach": {"kind": "hover", "start_offset": [0.0, 0.0, 1.6]},
                 "platform": {"motion": {"speed": 0.3}}},
    "camera": {"width_px": 240, "height_px": 180, "fov_deg": 70.0},
    "render": {"spp": 8},
    "sweep": [{"key": "scenario.tag.print", "values": ["bw", "bluegreen"]}],
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """TINY with the default camera: the physical sensor, delivering png/ and png16/."""
    out = tmp_path_factory.mktemp("score") / "ds"
    generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def ideal_dataset(tmp_path_factory):
    """The blue/green sequence of TINY through the ideal camera: png/ only."""
    out = tmp_path_factory.mktemp("score-ideal") / "ds"
    cfg = {**TINY, "sweep": [], "scenario": {**TINY["scenario"], "tag": {"print": "bluegreen"}},
           "camera": {**TINY["camera"], "sensor": {"model": "ideal"}}}
    generate(from_dict(DatasetConfig, cfg), out, workers=1, progress=False)
    return out


def _rows(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def _spy_inputs(monkeypatch):
    """Record what every detector of ``alight score`` is given."""
    from alight.eval import score as S

    seen = []

    class Spy(S.TagDetector):
        def process(self, srgb8=None, linear=None):
            seen.append((srgb8, linear))
            return super().process(srgb8=srgb8, linear=linear)

    monkeypatch.setattr(S, "TagDetector", Spy)
    return seen


def test_score_gray_and_invariant(dataset, tmp_path):
    s = score(dataset, ["gray", "invariant"], tmp_path / "scores", progress=False)
    g, inv = s["variants"]["gray"], s["variants"]["invariant"]
    assert g["visible_tags"] == 6 and g["recall"] == 1.0 and g["false_per_frame"] == 0.0
    assert g["corner_rmse_px_median"] < 0.5 and g["t_err_pct_median"] < 2.0
    # The invariant reads the blue/green print. (Black ink and white paper are nearly
    # neutral, so for 'bw' it sees only their small chromatic difference: found here
    # under a noiseless white sun, lost under sunsky with noise, see bench/RESULTS.md.)
    assert inv["by_sweep"]["scenario.tag.print"]["bluegreen"]["recall"] == 1.0
    for f in ("gray.jsonl", "invariant.jsonl", "summary.json", "summary.md", "plots/recall_vs_shadow.png",
              "plots/latency.png"):
        assert (tmp_path / "scores" / f).is_file(), f
    rows = [json.loads(x) for x in (tmp_path / "scores" / "gray.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in rows] == list(range(6)) and all(r["latency_s"] > 0 for r in rows)
    assert all(r["input"] == "delivered" for r in rows) and s["input"] == "delivered"
    assert g["input"] == inv["input"] == "delivered"
    assert s["camera"] == "physical sensor (auto-exposure, shot + read noise, 12-bit ADC)"
    md = (tmp_path / "scores" / "summary.md").read_text()
    assert "Input: delivered images: physical sensor" in md and "ORACLE" not in md
    # Scoring again with the same settings reuses the per-frame files.
    before = (tmp_path / "scores" / "gray.jsonl").stat().st_mtime_ns
    score(dataset, ["gray"], tmp_path / "scores", progress=False)
    assert (tmp_path / "scores" / "gray.jsonl").stat().st_mtime_ns == before


def test_missing_and_corrupt_frames_reported_unreadable(dataset, tmp_path):
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(dataset, ds)
    (ds / "png" / "000001.png").write_bytes(b"\x89PNG broken")
    (ds / "png16" / "000004.png").unlink()  # the invariant's delivered image
    (ds / "exr" / "000002.exr").unlink()    # ground truth only: no detector reads it
    s = score(ds, ["gray", "invariant"], tmp_path / "scores", progress=False)
    assert s["variants"]["gray"]["unreadable"] == 1 and s["variants"]["invariant"]["unreadable"] == 1
    inv_bad = [r for r in _rows(tmp_path / "scores" / "invariant.jsonl") if not r["readable"]]
    assert [r["frame"] for r in inv_bad] == [4] and "000004.png" in inv_bad[0]["error"]
    rows = [json.loads(x) for x in (tmp_path / "scores" / "gray.jsonl").read_text().splitlines()]
    bad = [r for r in rows if not r["readable"]]
    assert [r["frame"] for r in bad] == [1] and "000001.png" in bad[0]["error"]
    assert s["variants"]["gray"]["detected"] == 5  # the other frames are still scored


def test_cli_score_and_detect(dataset, tmp_path, capsys):
    assert main(["score", str(dataset), "--variants", "gray,window", "--out", str(tmp_path / "s"), "--quiet"]) == 0
    assert "| window |" in capsys.readouterr().out
    assert main(["score", str(dataset), "--variants", "gray,invariant+windw", "--out", str(tmp_path / "s2")]) == 2
    assert "'windw'" in capsys.readouterr().err
    rec = read_frames(dataset)[0]
    K = json.loads((dataset / "dataset.json").read_text())["camera"]["K"]
    kk = f"{K[0][0]},{K[1][1]},{K[0][2]},{K[1][2]}"
    assert main(["detect", str(dataset / rec.png), "--json", "--tag-size", "0.5", "--K", kk,
                 "--overlay", str(tmp_path / "o.png")]) == 0
    dets = json.loads(capsys.readouterr().out)
    assert [d["id"] for d in dets] == [0]
    assert np.abs(np.array(dets[0]["corners_px"]) - rec.tags[0].corners()).max() < 0.5
    assert np.linalg.norm(np.array(dets[0]["T_CF"])[:3, 3] - np.asarray(rec.tags[0].T_CF)[:3, 3]) < 0.02
    assert (tmp_path / "o.png").is_file()
    assert main(["detect", str(tmp_path / "nope.png")]) == 2


def test_scoring_runs_opencv_single_threaded_and_restores_the_callers_setting(dataset, monkeypatch):
    """Latency is measured with one OpenCV thread; the caller's thread count is back afterwards."""
    import cv2

    from alight.eval import score as S

    seen = []

    class Spy(S.TagDetector):
        def process(self, *a, **kw):
            seen.append(cv2.getNumThreads())
            return super().process(*a, **kw)

    monkeypatch.setattr(S, "TagDetector", Spy)
    before = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        S.score_variant(dataset, "gray", S.ScoreConfig())
        after = cv2.getNumThreads()
    finally:
        cv2.setNumThreads(before)
    assert len(seen) == 6 and set(seen) == {1}
    assert after == 3


def test_score_plots_without_pyplot(dataset, tmp_path):
    """The plots are bare Figures: scoring neither imports pyplot nor picks a backend for the process."""
    import subprocess
    import sys

    code = ("import sys; from alight.eval.score import score; "
            f"score({str(dataset)!r}, ['gray'], {str(tmp_path / 's')!r}, progress=False); "
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    pngs = sorted(p.name for p in (tmp_path / "s" / "plots").iterdir())
    assert pngs == ["latency.png", "recall_vs_range.png", "recall_vs_shadow.png", "recall_vs_side_px.png"]


def _without_latency(rows):
    return [{k: v for k, v in r.items() if k != "latency_s"} for r in rows]


def test_score_without_the_exr_folder_reads_the_delivered_images_alone(dataset, tmp_path):
    """The EXR is ground truth, not delivered: with exr/ deleted every variant scores every
    frame, and exactly as with it."""
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(dataset, ds)
    shutil.rmtree(ds / "exr")
    variants = ["gray", "invariant", "invariant+window"]
    s = score(ds, variants, tmp_path / "without", progress=False)
    for v in variants:
        assert s["variants"][v]["unreadable"] == 0 and s["variants"][v]["frames"] == 6, v
    assert s["variants"]["invariant"]["by_sweep"]["scenario.tag.print"]["bluegreen"]["recall"] == 1.0
    score(dataset, variants, tmp_path / "with", progress=False)
    for v in variants:
        assert _without_latency(_rows(tmp_path / "without" / f"{v}.jsonl")) == \
            _without_latency(_rows(tmp_path / "with" / f"{v}.jsonl")), v


def test_score_reads_exactly_what_the_dataset_delivers(dataset, ideal_dataset, tmp_path, monkeypatch):
    """gray: the delivered 8-bit sRGB; invariant: the physical sensor's 16-bit linear
    counts, or the ideal camera's 8-bit sRGB decoded to linear."""
    from alight.render.imageio import read_png
    from alight.render.sensor import srgb_decode

    seen = _spy_inputs(monkeypatch)
    for ds, expect_png16 in ((dataset, True), (ideal_dataset, False)):
        recs = read_frames(ds)
        seen.clear()
        score(ds, ["gray", "invariant"], tmp_path / ds.parent.name, progress=False)
        assert len(seen) == 2 * len(recs)
        for rec, (srgb8, linear) in zip(recs, seen[:len(recs)]):          # gray
            assert linear is None and np.array_equal(srgb8, read_png(ds / rec.png))
        for rec, (srgb8, linear) in zip(recs, seen[len(recs):]):          # invariant
            assert srgb8 is None
            if expect_png16:
                assert linear.dtype == np.uint16 and np.array_equal(linear, read_png(ds / rec.png16))
            else:
                assert rec.png16 is None and linear.dtype == np.float32
                np.testing.assert_array_equal(linear, srgb_decode(read_png(ds / rec.png)))
                assert len(np.unique(linear)) <= 256  # the 8-bit quantisation is kept


def test_oracle_radiance_is_labelled_everywhere_and_never_mixed(dataset, tmp_path, monkeypatch):
    from alight.eval import score as S
    from alight.render.imageio import read_exr

    titles = []
    real_save = S.atomic_savefig
    monkeypatch.setattr(S, "atomic_savefig", lambda fig, p, **kw: (titles.append((p.parent.parent.name, [
        a.get_title() for a in fig.axes])), real_save(fig, p, **kw)))
    out = tmp_path / "scores"
    delivered = score(dataset, ["gray", "invariant"], out, progress=False)
    before = (out / "summary.json").read_text()
    seen = _spy_inputs(monkeypatch)
    s = score(dataset, ["gray", "invariant"], out, S.ScoreConfig(input="oracle-radiance"), progress=False)
    oracle = out / "oracle-radiance"
    assert s["out"] == str(oracle) and (out / "summary.json").read_text() == before  # delivered scores untouched
    assert delivered["input"] == "delivered" and s["input"] == "oracle-radiance" and "ORACLE" in s["input_label"]
    j = json.loads((oracle / "summary.json").read_text())
    assert j["input"] == "oracle-radiance" and all(v["input"] == "oracle-radiance" for v in j["variants"].values())
    md = (oracle / "summary.md").read_text()
    assert md.startswith("# ORACLE-radiance detector scores") and "| gray [ORACLE radiance] |" in md
    assert "| invariant [ORACLE radiance] |" in md and "| gray |" not in md
    assert "Input: ORACLE radiance input" in s["table"]
    for v in ("gray", "invariant"):
        assert all(r["input"] == "oracle-radiance" for r in _rows(oracle / f"{v}.jsonl"))
    assert titles and all(("ORACLE" in t) == (folder == "oracle-radiance") for folder, ts in titles for t in ts)
    assert all("delivered images" in t for folder, ts in titles if folder != "oracle-radiance" for t in ts)
    # the invariant read the EXR itself
    recs = read_frames(dataset)
    for rec, (_, linear) in zip(recs, seen[len(recs):]):
        np.testing.assert_array_equal(linear, read_exr(dataset / rec.exr))
    # the input is part of the cache key: each folder's stamp names its own
    stamps = [json.loads((d / ".invariant.settings.json").read_text()) for d in (out, oracle)]
    assert [st["input"] for st in stamps] == ["delivered", "oracle-radiance"]
    before = (oracle / "invariant.jsonl").stat().st_mtime_ns
    score(dataset, ["invariant"], out, S.ScoreConfig(input="oracle-radiance"), progress=False)
    assert (oracle / "invariant.jsonl").stat().st_mtime_ns == before


def test_oracle_gray_is_the_noiseless_image_at_the_frames_exposure(dataset, ideal_dataset):
    """For the ideal RGB camera the oracle's 8-bit image is exactly its delivered PNG;
    for the physical sensor the noiseless image of the same exposure (mean within a code)."""
    from alight.eval.score import read_inputs
    from alight.render.imageio import read_png
    from alight.render.manifest import delivered_of, read_dataset_meta

    for ds, exact in ((ideal_dataset, True), (dataset, False)):
        d = delivered_of(read_dataset_meta(ds))
        for rec in read_frames(ds):
            srgb8, lin = read_inputs(ds, rec, False, "oracle-radiance", d)
            png = read_png(ds / rec.png)
            assert lin is None and srgb8.dtype == np.uint8 and srgb8.shape == png.shape
            diff = srgb8.astype(float) - png
            if exact:
                np.testing.assert_array_equal(srgb8, png)
            else:
                assert abs(diff.mean()) < 1.0 and 0.3 < diff.std() < 6.0, (diff.mean(), diff.std())  # noise only


def test_cli_score_oracle_input(dataset, tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["score", str(dataset), "--variants", "gray,invariant", "--input", "oracle-radiance",
                 "--out", str(out), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "| invariant [ORACLE radiance] |" in cap.out and f"wrote {out / 'oracle-radiance'}/summary.json" in cap.out
    assert "ORACLE input" in cap.err
    assert not (out / "summary.json").exists()
    with pytest.raises(SystemExit) as e:  # argparse names the choices
        main(["score", str(dataset), "--input", "exr"])
    assert e.value.code == 2 and "oracle-radiance" in capsys.readouterr().err


def test_alpha_estimate_and_its_error_are_in_the_summary(tmp_path):
    """Under a coloured sky (sunsky-fast) the dataset records the a that cancels a shadow
    (from the sun's and sky's RGB irradiances) and `alight score` reports the invariant's
    per-sequence estimate against it."""
    from alight.scenes.spectra import alpha_cancelling

    cfg = {**TINY, "sweep": [], "scenario": {**TINY["scenario"], "tag": {"print": "bluegreen"},
                                             "sun": {"model": "sunsky-fast", "elevation_deg": 20.0}}}
    ds = tmp_path / "ds"
    generate(from_dict(DatasetConfig, cfg), ds, workers=1, progress=False)
    refs = {r.sun["alpha_shadow_cancelling"] for r in read_frames(ds)}
    assert len(refs) == 1
    ref = refs.pop()
    assert 0.45 < ref < 0.58                      # sun at 20 deg under sunsky: about 0.51
    # it is the lit/shadow change of sun+sky against sky alone
    assert alpha_cancelling([1.0, 1.2, 1.1], [0.5, 0.7, 0.9]) == pytest.approx(
        (np.log(1.2 / 0.7) - np.log(1.0 / 0.5)) / (np.log(1.1 / 0.9) - np.log(1.0 / 0.5)))
    summary = score(ds, ["invariant"], tmp_path / "s", progress=False)
    a = summary["variants"]["invariant"]["alpha_estimate"]
    assert a is not None and a["with_reference"] == 1
    est = a["per_sequence"][0]
    assert est["estimate"] is not None
    assert est["reference"] == pytest.approx(ref) and est["error"] == pytest.approx(est["estimate"] - ref)
    assert "Invariant a of invariant: estimated per sequence" in (tmp_path / "s" / "summary.md").read_text()


def test_scores_are_reused_only_for_the_same_manifest_and_software(dataset, tmp_path, monkeypatch):
    """A second run reuses the per-frame scores; a changed manifest or software version rescores."""
    import shutil

    from alight.eval import score as S

    ds = tmp_path / "ds"
    shutil.copytree(dataset, ds)
    runs = []
    real = S.score_variant
    monkeypatch.setattr(S, "score_variant", lambda *a, **k: runs.append(a[1]) or real(*a, **k))
    score(ds, ["gray"], tmp_path / "s", progress=False)
    score(ds, ["gray"], tmp_path / "s", progress=False)
    assert runs == ["gray"]                                  # the second run reused it
    (ds / "frames.jsonl").write_text((ds / "frames.jsonl").read_text() + "\n")   # same frames, other bytes
    score(ds, ["gray"], tmp_path / "s", progress=False)
    assert runs == ["gray", "gray"]                          # the manifest changed: rescored
    monkeypatch.setattr(S, "_software", lambda: {"alight": "99.0"})
    score(ds, ["gray"], tmp_path / "s", progress=False)
    assert runs == ["gray", "gray", "gray"]                  # other software: rescored


def test_a_rerun_removes_the_temp_files_a_killed_run_left(dataset, tmp_path):
    """A SIGKILL skips the temp-then-rename clean-up; the next run removes alight's temps
    (and only them) and ends with exactly the files of a clean run."""
    out = tmp_path / "s"
    score(dataset, ["gray"], out, progress=False)
    clean = sorted(p.relative_to(out) for p in out.rglob("*"))
    stale = [out / ".gray.~tmpAbC123xy.tmp", out / "plots" / ".recall.~tmpZZ99zz00.png"]
    for p in stale:
        p.parent.mkdir(exist_ok=True)
        p.write_bytes(b"half")
    (out / "notes.txt").write_text("mine")   # not alight's: kept
    score(dataset, ["gray"], out, progress=False)
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == sorted(clean + [Path("notes.txt")])
