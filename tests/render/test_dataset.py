"""Datasets end to end: determinism, resume after interruption, config errors, CLI."""

import contextlib
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from alight import config
from alight.cli import main
from alight.config import ConfigError, from_dict
from alight.render import dataset as ds
from alight.render.dataset import (DatasetConfig, DatasetExistsError, expand, format_summary, generate, load_config,
                                   summarize)
from alight.render.imageio import read_png
from alight.render.manifest import read_frames

from .conftest import TINY


def _digest(d: Path) -> dict:
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny dataset rendered once, uninterrupted, with one worker."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    return out


def test_dataset_layout_and_ground_truth(reference):
    meta = json.loads((reference / "dataset.json").read_text())
    assert meta["schema_version"] == 1 and meta["seed"] == 7 and meta["frames"] == 6
    assert len(meta["sequences"]) == 2 and meta["sequences"][1]["overrides"] == {"scenario.tag.print": "bluegreen"}
    K = np.array(meta["camera"]["K"])
    assert K[0, 2] == pytest.approx(79.5) and K[1, 2] == pytest.approx(59.5)
    recs = read_frames(reference)
    assert [r.frame for r in recs] == list(range(6))
    for r in recs:
        assert (reference / r.exr).is_file() and (reference / r.png).is_file()
        t = r.tags[0]
        assert t.in_frame and t.visible and 0.0 <= t.shadow_fraction <= 1.0
        assert r.t == pytest.approx(r.index_in_sequence / 10.0)
    # The resolved config written beside the data loads back to the same config.
    assert config.load_toml(DatasetConfig, reference / "config.toml") == from_dict(DatasetConfig, TINY)


def test_default_camera_is_the_physical_sensor_and_delivers_png16(reference):
    """TINY sets no sensor: the default physical sensor (auto-exposure) writes its 16-bit
    linear counts for every frame, and dataset.json says that is what it delivers."""
    meta = json.loads((reference / "dataset.json").read_text())
    d = meta["delivered"]
    assert d["camera"] == "physical sensor (auto-exposure, shot + read noise, 12-bit ADC)"
    assert meta["camera"]["sensor"]["model"] == "physical" and meta["camera"]["sensor"]["png16"] is True
    assert d["srgb8"] == {"source": "png", "bit_depth": 8, "encoding": "sRGB"}
    assert d["linear"]["source"] == "png16" and d["linear"]["bit_depth"] == 16 and d["linear"]["encoding"] == "linear"
    assert "exr" in d["not_delivered"]
    for r in read_frames(reference):
        img = read_png(reference / r.png16)
        assert r.png16 == f"png16/{r.frame:06d}.png" and img.dtype == np.uint16 and img.shape == (120, 160, 3)
        assert r.sensor["model"] == "physical" and "next" in r.sensor
        assert img.max() > 4095  # full-range counts, not the raw 12-bit ones


def test_ideal_camera_delivers_8_bit_srgb_only(tmp_path):
    cfg = from_dict(DatasetConfig, {**TINY, "sweep": [], "scenario": {**TINY["scenario"], "duration": 0.1},
                                    "camera": {**TINY["camera"], "sensor": {"model": "ideal"}}})
    out = tmp_path / "ideal"
    generate(cfg, out, workers=1, progress=False)
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["delivered"]["camera"] == "ideal camera (no noise)"
    assert meta["camera"]["model"] == "ideal camera (no noise)" and meta["camera"]["sensor"]["png16"] is False
    assert meta["delivered"]["linear"]["source"] == "png" and meta["delivered"]["linear"]["bit_depth"] == 8
    recs = read_frames(out)
    assert recs and all(r.png16 is None and r.sensor is None for r in recs)
    assert not any((out / "png16").glob("*"))
    assert "camera: ideal camera (no noise); delivers png/ 8-bit sRGB (gray) and png/ 8-bit sRGB decoded to linear " \
           "(invariant)" in format_summary(summarize(out))


def test_same_seed_same_bytes_whatever_the_worker_count(reference, tmp_path):
    out = tmp_path / "two"
    generate(from_dict(DatasetConfig, TINY), out, workers=2, progress=False)
    assert _digest(out) == _digest(reference)


def test_split_sequences_same_bytes_on_two_workers(tmp_path):
    """Without auto-exposure a sequence is split into several tasks, rendered by
    different worker processes: still the bytes of one in-process worker."""
    metered = {**TINY, "camera": {**TINY["camera"], "sensor": {"exposure": "metered"}}}
    cfg = from_dict(DatasetConfig, metered)
    assert len(ds._batches(expand(cfg), [(s.index, list(range(s.n_frames))) for s in expand(cfg)], 2)) == 4
    generate(cfg, tmp_path / "one", workers=1, progress=False)
    generate(cfg, tmp_path / "two", workers=2, progress=False)
    assert _digest(tmp_path / "two") == _digest(tmp_path / "one")


_render_frames = ds.render_frames


def _fail_second_sequence(out_dir, cfg_toml, seq_index, ks, threads=1, sensor_states=None):
    if seq_index == 1:
        raise RuntimeError("render failed on purpose")
    return _render_frames(out_dir, cfg_toml, seq_index, ks, threads, sensor_states)


def test_a_failing_task_stops_nothing_else_and_is_reported(reference, tmp_path, monkeypatch):
    out = tmp_path / "failing"
    with monkeypatch.context() as m:
        m.setattr(ds, "render_frames", _fail_second_sequence)
        with pytest.raises(RuntimeError, match=r"1 of 2 render tasks failed; the first \(sequence 1, frames 0-2\): "
                                               r"RuntimeError: render failed on purpose"):
            generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    assert [r.frame for r in read_frames(out)] == [0, 1, 2]  # the other task's frames are kept
    generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    assert _digest(out) == _digest(reference)


def test_a_frame_whose_exr_survived_is_not_rendered_again(reference, tmp_path, monkeypatch):
    """A run killed after a frame's images but before its record: the resumed run
    delivers that frame from its EXR (same bytes) instead of rendering it."""
    import shutil

    out = tmp_path / "lost-records"
    shutil.copytree(reference, out)
    lines = (out / "frames.jsonl").read_text().splitlines()
    (out / "frames.jsonl").write_text("\n".join(lines[:1]) + "\n")  # records of frames 1-5 lost
    (out / "exr" / "000004.exr").unlink()                          # frame 4 never got that far
    rendered = []
    real_linear = ds.SequenceCamera.linear

    def linear(self, st, seed, state=None, spp=None):
        rendered.append(seed)
        return real_linear(self, st, seed, state, spp)

    monkeypatch.setattr(ds.SequenceCamera, "linear", linear)
    ds._worker_cache.clear()  # a fresh renderer, as in a new worker: posed by nothing rendered before
    generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    assert rendered == [ds.mitsuba_seed(7, 4)]
    assert _digest(out) == _digest(reference)


def test_ground_truth_of_a_reused_exr_is_taken_at_its_own_poses(reference, tmp_path):
    """The worker's renderer was last posed by a later frame (here frame 5, whose
    quadrotor body hides the tag from frame 3's camera): a frame delivered from its EXR
    still gets the ground truth (line of sight, shadows) of its own poses."""
    import shutil

    out = tmp_path / "reuse"
    shutil.copytree(reference, out)
    (out / "exr" / "000005.exr").unlink()
    (out / "png" / "000003.png").unlink()
    toml = config.dumps_toml(from_dict(DatasetConfig, TINY))
    ds._worker_cache.clear()
    ds.render_frames(str(out), toml, 1, [2])                 # renders frame 5
    line = ds.render_frames(str(out), toml, 1, [0])[0]      # frame 3, from its EXR
    assert line == (reference / "frames.jsonl").read_text().splitlines()[3]
    images = lambda d: {k: v for k, v in _digest(d).items() if "/" in k}  # noqa: E731
    assert images(out) == images(reference)


def _dask_env(tmp_path) -> dict:
    """What a user gives the workers of a scheduler of their own (README): one thread per
    library, their temporary files outside the repository."""
    from alight.runtime.executor import THREAD_ENV_VARS

    return {**os.environ, **{v: "1" for v in THREAD_ENV_VARS}, "TMPDIR": str(tmp_path)}


def _start_scheduler_and_workers(tmp_path, n_workers: int = 2):
    """`dask scheduler` on loopback (scheduler file in ``tmp_path``) and ``n_workers``
    `dask worker` processes, one thread each, as a user would start them."""
    tmp_path.mkdir(exist_ok=True)
    dask = str(Path(sys.executable).with_name("dask"))
    sched_file = tmp_path / "scheduler.json"
    run = dict(cwd=tmp_path, env=_dask_env(tmp_path), start_new_session=True, stdout=subprocess.DEVNULL,
               stderr=subprocess.DEVNULL)
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)], **run)]
    deadline = time.time() + 60
    while time.time() < deadline and not (sched_file.exists() and sched_file.read_text().strip().endswith("}")):
        time.sleep(0.05)
    for i in range(n_workers):
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sched_file), "--nthreads", "1",
                                       "--nworkers", "1", "--no-dashboard", "--local-directory",
                                       str(tmp_path / f"w{i}")], **run))
    return procs, sched_file


def _stop(procs) -> None:
    for p in reversed(procs):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def test_rendered_through_a_dask_scheduler_and_two_workers(reference, tmp_path):
    """A real `dask scheduler` and two `dask worker` processes on loopback: the CLI's
    --scheduler renders the same bytes; a resume through --scheduler-file too."""
    from distributed import Client

    procs, sched_file = _start_scheduler_and_workers(tmp_path / "cluster")
    try:
        address = json.loads(sched_file.read_text())["address"]
        with Client(address, set_as_default=False, timeout=60) as c:
            c.wait_for_workers(2, timeout=60)
            pids = set(c.run(os.getpid).values())
        assert len(pids) == 2 and os.getpid() not in pids
        cfg_file = tmp_path / "tiny.toml"
        cfg_file.write_text(config.dumps_toml(from_dict(DatasetConfig, TINY)))
        out = tmp_path / "ds"
        args = ["dataset", "--config", str(cfg_file), "--out", str(out), "--workers", "2", "--quiet"]
        assert main([*args, "--scheduler", address]) == 0
        assert _digest(out) == _digest(reference)
        (out / "png" / "000001.png").unlink()
        (out / "exr" / "000005.exr").unlink()
        assert main([*args, "--scheduler-file", str(sched_file)]) == 0
        assert _digest(out) == _digest(reference)
    finally:
        _stop(procs)
    assert not list(Path.cwd().glob("dask-worker-space*"))


def test_resume_after_partial_run_is_byte_identical(reference, tmp_path):
    out = tmp_path / "partial"
    generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    # Simulate a run killed mid-way: frames 2 and 4 lost their images (one half
    # renamed, one never written), and the manifest ends in a torn line.
    (out / "png" / "000002.png").unlink()
    (out / "exr" / "000004.exr").unlink()
    lines = (out / "frames.jsonl").read_text().splitlines()
    (out / "frames.jsonl").write_text("\n".join(lines[:5]) + "\n" + lines[5][:40])
    generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    assert _digest(out) == _digest(reference)


@pytest.mark.parametrize("damage", ["unparsable", "out-of-range"])
def test_a_damaged_manifest_line_stops_the_run_and_changes_nothing(reference, tmp_path, capsys, damage):
    """Only the last line can be torn (one write() per record); a damaged line elsewhere is
    reported by file and line, and the folder is left exactly as it was."""
    import shutil

    out = tmp_path / "damaged"
    shutil.copytree(reference, out)
    lines = (out / "frames.jsonl").read_text().splitlines()
    bad = lines[2][:30] if damage == "unparsable" else json.dumps({**json.loads(lines[2]), "frame": 99})
    assert bad != lines[2]
    (out / "frames.jsonl").write_text("\n".join(lines[:2] + [bad] + lines[3:]) + "\n")
    (out / "png" / "000004.png").unlink()   # a frame to render, which must NOT be rendered
    before = _digest(out)
    cfg_file = tmp_path / "tiny.toml"
    cfg_file.write_text(config.dumps_toml(from_dict(DatasetConfig, TINY)))
    assert main(["dataset", "--config", str(cfg_file), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{out / 'frames.jsonl'}:3:" in err, err
    assert _digest(out) == before


def test_kill_9_then_rerun_finishes_identically(reference, tmp_path):
    out = tmp_path / "killed"
    cfg_file = tmp_path / "tiny.toml"
    cfg_file.write_text(config.dumps_toml(from_dict(DatasetConfig, TINY)))
    cmd = [sys.executable, "-m", "alight.cli", "dataset", "--config", str(cfg_file), "--out", str(out),
           "--workers", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    manifest = out / "frames.jsonl"
    while time.time() < deadline and proc.poll() is None:
        if manifest.exists() and manifest.read_text().count("\n") >= 2:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(read_frames(out))
    assert done < 6, "the run finished before it could be killed; make TINY slower"
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    assert _digest(out) == _digest(reference)


def test_other_config_refused_unless_overwrite(reference, tmp_path):
    out = tmp_path / "ds"
    generate(from_dict(DatasetConfig, TINY), out, workers=1, progress=False)
    other = from_dict(DatasetConfig, {**TINY, "seed": 8})
    with pytest.raises(DatasetExistsError, match="different config"):
        generate(other, out, workers=1, progress=False)
    assert _digest(out) == _digest(reference)  # nothing lost
    generate(other, out, workers=1, progress=False, overwrite=True)
    assert json.loads((out / "dataset.json").read_text())["seed"] == 8


@pytest.mark.parametrize("patch, key", [
    ({"scenario": {"tag": {"pad": "custom", "ids": [0], "sizes": [-0.5]}}}, "scenario.tag.sizes"),
    ({"scenario": {"sun": {"elevation_deg": -10.0}}}, "scenario.sun.elevation_deg"),
    ({"camera": {"fov_deg": 180.0}}, "camera.fov_deg"),
    ({"camera": {"fov_deg": "wide"}}, "camera.fov_deg"),
    ({"camera": {"width": 640}}, "camera.width"),
    ({"render": {"spp": 0}}, "render.spp"),
    ({"sweep": [{"key": "scenario.sun.elevation_deg", "values": [30.0, -1.0]}]}, "scenario.sun.elevation_deg"),
    ({"sweep": [{"key": "scenario.nope", "values": [1]}]}, "scenario.nope"),
    ({"sweep": [{"key": "camera.fov_deg", "values": [60.0, 90.0]}]}, "camera.fov_deg"),  # one K per dataset
    ({"render": {"variant": "llvm_rgb"}}, "render.variant"),
    ({"scenario": {"tag": {"pad": "nope"}}}, "scenario.tag.pad"),
    ({"scenario": {"tag": {"pad": "custom", "family": "tag16h5", "ids": [99], "sizes": [0.5]}}}, "scenario.tag"),
])
def test_config_errors_name_the_key(patch, key):
    def merge(a, b):
        out = dict(a)
        for k, v in b.items():
            out[k] = merge(a[k], v) if isinstance(v, dict) and isinstance(a.get(k), dict) else v
        return out
    with pytest.raises(ConfigError) as e:
        expand(from_dict(DatasetConfig, merge(TINY, patch)))
    assert key in str(e.value)


def test_cli_config_error_before_rendering(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[camera]\nfov_deg = 0.0\n')
    assert main(["dataset", "--config", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "camera.fov_deg" in err and str(bad) in err
    assert err.count("camera.fov_deg") == 1 and err.count(str(bad)) == 1  # said once, not repeated
    assert not (tmp_path / "out").exists()


def test_presets_load_and_validate():
    for name in ("shadow-sweep", "own-shadow", "sun-angles", "nested-descent"):
        seqs = expand(load_config(preset=name))
        assert 100 <= sum(s.n_frames for s in seqs) <= 400
    with pytest.raises(ConfigError, match="unknown preset"):
        load_config(preset="nope")


def test_cli_dataset_and_info(tmp_path, capsys):
    cfg_file = tmp_path / "tiny.toml"
    cfg_file.write_text(config.dumps_toml(from_dict(DatasetConfig, TINY)))
    out = tmp_path / "ds"
    assert main(["dataset", "--config", str(cfg_file), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["dataset", "info", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == 6 and sum(s["shadow_fraction_histogram"]["counts"]) == 6
    assert s["camera"] == "physical sensor (auto-exposure, shot + read noise, 12-bit ADC)"
    assert main(["dataset", "info", str(out)]) == 0
    assert ("camera: physical sensor (auto-exposure, shot + read noise, 12-bit ADC); delivers png/ 8-bit sRGB (gray) "
            "and png16/ 16-bit linear counts (invariant)") in capsys.readouterr().out
    assert main(["render", "--config", str(cfg_file), "--frame", "1", "--out", str(tmp_path / "f.png"), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    ref = read_frames(out)[1]
    assert rec["tags"][0]["corners_px"] == ref.tags[0].corners_px
    assert rec["sensor"]["exposure_time_s"] == ref.sensor["exposure_time_s"]  # auto-exposure replayed from frame 0
    assert main(["render", "--config", str(cfg_file), "--frame", "1", "--out", str(tmp_path / "g.png"), "--json",
                 "--no-ae-replay"]) == 0
    fast = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert fast["sensor"]["exposure_time_s"] == read_frames(out)[0].sensor["exposure_time_s"]  # the metered start
    assert fast["sensor"]["exposure_time_s"] != rec["sensor"]["exposure_time_s"]
    assert fast["tags"] == rec["tags"]


def test_what_older_datasets_deliver_is_read_from_their_sensor_entry():
    """dataset.json without ``delivered`` (written before alight recorded it): the physical
    sensor delivered its 16-bit image when it wrote one; the ideal camera's noiseless
    16-bit image was ground truth, not delivered; no sensor entry was the ideal camera."""
    from alight.render.manifest import delivered_of

    phys = delivered_of({"camera": {"sensor": {"model": "physical", "exposure": "auto", "bit_depth": 12, "png16": True}}})
    assert phys["linear"]["source"] == "png16" and phys["camera"].startswith("physical sensor (auto-exposure")
    phys8 = delivered_of({"camera": {"sensor": {"model": "physical", "exposure": "metered", "bit_depth": 10,
                                                "png16": False}}})
    assert phys8["linear"]["source"] == "png" and "10-bit ADC" in phys8["camera"]
    for sensor in ({"model": "ideal", "png16": True}, None):
        d = delivered_of({"camera": {"sensor": sensor} if sensor else {}})
        assert d["linear"]["source"] == "png" and d["camera"] == "ideal camera (no noise)"
    assert delivered_of({"delivered": phys}) is phys
