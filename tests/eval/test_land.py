"""Closed-loop landings: geometric camera at 5 m/s, and a short rendered run."""

import json
import re
import signal
import subprocess
import sys

import pytest

from alight.cli import main
from alight.config import from_dict
from alight.eval.land import LandConfig, format_metrics, load_scenario, run_landing


def test_geometric_camera_lands_at_5_mps(tmp_path):
    cfg = load_scenario("fast-geometric")
    assert cfg.scenario.platform.motion.speed == 5.0
    m = run_landing(cfg, tmp_path / "run", progress=False)
    assert m["landed"], m["reason"]
    assert m["touchdown"]["offset_from_tag_m"] < 0.15
    assert m["touchdown"]["descent_speed_mps"] < 1.0
    assert "NOT rendered" in m["camera"]
    assert m["gimbal_pointing"] == "nadir" and "gimbal pointed" not in format_metrics(m)
    assert "gimbal pointed at the target" in format_metrics({**m, "gimbal_pointing": "target"})
    assert [t["to"] for t in m["transitions"]] == ["track", "land", "touchdown"]
    # GNSS navigation (the default): the target's world estimate inherits the own-position
    # bias, its position relative to the quadrotor does not
    assert m["navigation"] == "gnss" and m["own_position_rmse_m"] > 0.3
    assert m["relative_position_rmse_m"] < 0.15
    for key in ("nees_mean", "nees_pos_mean", "nis_mean", "nees_band_95", "nis_band_95", "own_attitude_rmse_deg"):
        assert m[key] is not None, key
    for f in ("metrics.json", "trajectory.csv", "detections.jsonl", "top_view.png", "altitude_distance.png",
              "estimate_vs_truth.png", "config.toml"):
        assert (tmp_path / "run" / f).is_file(), f
    # Same seed, same flight (the geometric loop is deterministic).
    m2 = run_landing(cfg, tmp_path / "run2", progress=False)
    assert m2["touchdown"]["offset_P"] == m["touchdown"]["offset_P"]


def test_short_rendered_run_lands(tmp_path):
    """Mitsuba in the loop at 160x120, 1 spp, a slow platform and short timers. A short
    flight is marginal, and which seed fails moves with the CPU's vector instructions
    (Mitsuba's last bits: with 1 s of tracking seed 0 landed on an AVX2 machine and went off
    the edge on an AVX-512 one). Rendered here (AVX-512), seeds 0-29: 1 s of tracking 24 of
    30 with the acceleration unweighted (the phantom acceleration of its 1-spp measurements
    held over the blind last 0.9 s), 29 of 30 weighted by the model probability (the
    default); 2 s of tracking, which this test flies, 30 of 30 at a median 9.1 cm, the
    largest offset 0.26 m (seed 0: 0.10 m). With the constant-jerk acceleration filter (the
    default since), on an AVX2 machine: 29 of 30 at 9.4 cm (seed 28 off the edge, 0.38 m;
    seed 0: 0.06 m), the constant-acceleration filter there 30 of 30 at 6.5 cm."""
    cfg = from_dict(LandConfig, {
        "name": "tiny-rendered", "variant": "invariant+window",
        "scenario": {"tag": {"print": "bluegreen"}, "sun": {"model": "directional", "elevation_deg": 60.0},
                     "platform": {"motion": {"speed": 0.5}}},
        "camera": {"width_px": 160, "height_px": 120, "fov_deg": 70.0},
        "render": {"spp": 1},
        "mission": {"tracking_time_s": 2.0},
        "start_offset": [-1.0, 0.0, 3.0], "track_offset": [-0.5, 0.0, 2.0], "max_time_s": 15.0,
    })
    m = run_landing(cfg, tmp_path / "run", progress=False)
    assert m["landed"], m["reason"]
    assert m["camera"].startswith("rendered")
    assert m["detection_rate"] > 0.5  # the last frames before touchdown see the tag too close to decode
    assert m["touchdown"]["offset_from_tag_m"] < 0.3
    rows = (tmp_path / "run" / "trajectory.csv").read_text().splitlines()
    assert rows[0].startswith("t,mode,") and len(rows) > 50


def test_bad_scenario_and_variant_named(tmp_path, capsys):
    assert main(["land", "--scenario", "nope", "--out", str(tmp_path / "r")]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="'windw'"):
        from_dict(LandConfig, {"variant": "invariant+windw"})
    with pytest.raises(ValueError, match="camera_hz"):
        from_dict(LandConfig, {"rates": {"camera_hz": 30.0}})  # 200 / 30 is not a whole number of steps


def test_ctrl_c_leaves_a_valid_partial_run(tmp_path):
    """SIGINT once the flight is under way (the progress bar shows simulated time), never
    after a fixed sleep: the default scenario, made to track for 30 s so that it cannot
    land before the interrupt however fast the machine."""
    import threading

    from alight.config import dumps_toml, replace_path

    cfg_file = tmp_path / "long.toml"
    cfg_file.write_text(dumps_toml(replace_path(load_scenario("default"), "mission.tracking_time_s", 30.0)))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "alight.cli", "land", "--config", str(cfg_file), "--out", str(out)]
    p = subprocess.Popen(cmd, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    flying, err = threading.Event(), bytearray()

    def watch():   # tqdm redraws "... 1.3/40 sim s ..." on stderr
        for chunk in iter(lambda: p.stderr.read1(4096), b""):
            err.extend(chunk)
            if re.search(rb"(\d+\.\d)/40 sim s", err) and float(re.findall(rb"(\d+\.\d)/40 sim s", err)[-1]) >= 1.0:
                flying.set()

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    assert flying.wait(timeout=300), err.decode(errors="replace")[-2000:]
    p.send_signal(signal.SIGINT)
    p.wait(timeout=120)
    t.join(timeout=10)
    assert p.returncode == 130, err.decode(errors="replace")[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and not m["landed"] and m["camera_frames"] > 0
    assert m["sim_time_s"] >= 1.0
    assert (out / "trajectory.csv").read_text().count("\n") > 1


def test_ctrl_c_while_the_config_loads_leaves_a_run_folder_that_says_so(tmp_path, monkeypatch, capsys):
    """A real SIGINT to this process while `alight land` imports and loads its config (the
    part before the run folder exists): held, then answered with config.toml and
    metrics.json status 'interrupted', exit 130; nothing flown."""
    import os

    from alight.eval import land as L

    real = L.load_scenario

    def load_then_ctrl_c(name, path):
        cfg = real(name, path)
        os.kill(os.getpid(), signal.SIGINT)   # delivered now, in the main thread
        return cfg

    monkeypatch.setattr(L, "load_scenario", load_then_ctrl_c)
    out = tmp_path / "run"
    assert main(["land", "--scenario", "fast-geometric", "--out", str(out), "--quiet"]) == 130
    m = json.loads((out / "metrics.json").read_text())
    assert (m["status"], m["landed"], m["camera_frames"], m["sim_time_s"]) == ("interrupted", False, 0, 0.0)
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "metrics.json"]
    assert "interrupted" in capsys.readouterr().err


def test_a_ctrl_c_that_python_swallowed_still_exits_130(tmp_path, monkeypatch, capsys):
    """Python drops a KeyboardInterrupt raised inside a finalizer ('Exception ignored
    in ...'): the flight then completes, its outputs are whole, and the command still
    answers the Ctrl-C with 130."""
    import gc
    import os

    from alight.eval import land as L

    real = L.run_landing

    class CtrlCOnDel:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)

    def run_with_a_swallowed_ctrl_c(*a, **kw):
        CtrlCOnDel()   # collected at once: the KeyboardInterrupt is raised in __del__ and dropped
        gc.collect()
        return real(*a, **kw)

    monkeypatch.setattr(L, "run_landing", run_with_a_swallowed_ctrl_c)
    out = tmp_path / "run"
    assert main(["land", "--scenario", "fast-geometric", "--out", str(out), "--quiet"]) == 130
    assert json.loads((out / "metrics.json").read_text())["status"] == "touchdown"
    assert "Ctrl-C came while Python could not stop the flight" in capsys.readouterr().err


def test_an_error_inside_the_loop_writes_the_run_so_far_and_raises(tmp_path, monkeypatch):
    from alight.eval import loop as L

    real = L.make_camera

    def failing_camera(cfg, rng):
        cam = real(cfg, rng)
        capture, n = cam.capture, [0]

        def capture_then_fail(world, seed):
            n[0] += 1
            if n[0] > 10:
                raise RuntimeError("camera driver fell over")
            return capture(world, seed)

        cam.capture = capture_then_fail
        return cam

    monkeypatch.setattr(L, "make_camera", failing_camera)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="camera driver fell over"):
        run_landing(load_scenario("fast-geometric"), out, progress=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "error" and "camera driver fell over" in m["error"] and not m["landed"]
    assert m["camera_frames"] == 10 and "error.txt" in m["reason"]
    assert "RuntimeError: camera driver fell over" in (out / "error.txt").read_text()
    assert (out / "trajectory.csv").read_text().count("\n") > 10     # the flight so far
