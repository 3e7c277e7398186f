"""Closed-loop landings: geometric camera at 5 m/s, and a short rendered run."""

import json
import signal
import subprocess
import sys
import time

import pytest

from alight.config import from_dict
from alight.eval.land import LandConfig, load_scenario, run_landing


def test_geometric_camera_lands_at_5_mps(tmp_path):
    cfg = load_scenario("fast-geometric")
    assert cfg.scenario.platform.motion.speed == 5.0
    m = run_landing(cfg, tmp_path / "run", progress=False)
    assert m["landed"], m["reason"]
    assert m["touchdown"]["offset_from_tag_m"] < 0.15
    assert m["touchdown"]["descent_speed_mps"] < 1.0
    assert "NOT rendered" in m["camera"]
    assert [t["to"] for t in m["transitions"]] == ["track", "land", "touchdown"]
    assert m["estimator_position_rmse_m"] < 0.15
    for f in ("metrics.json", "trajectory.csv", "detections.jsonl", "top_view.png", "altitude_distance.png",
              "estimate_vs_truth.png", "config.toml"):
        assert (tmp_path / "run" / f).is_file(), f
    # Same seed, same flight (the geometric loop is deterministic).
    m2 = run_landing(cfg, tmp_path / "run2", progress=False)
    assert m2["touchdown"]["offset_P"] == m["touchdown"]["offset_P"]


def test_short_rendered_run_lands(tmp_path):
    """Mitsuba in the loop at 160x120, 1 spp, a slow platform and short timers."""
    cfg = from_dict(LandConfig, {
        "name": "tiny-rendered", "variant": "invariant+window",
        "scenario": {"tag": {"print": "bluegreen"}, "sun": {"model": "directional", "elevation_deg": 60.0},
                     "platform": {"motion": {"speed": 0.5}}},
        "camera": {"width_px": 160, "height_px": 120, "fov_deg": 70.0},
        "render": {"spp": 1},
        "mission": {"tracking_time_s": 1.0},
        "start_offset": [-1.0, 0.0, 3.0], "track_offset": [0.0, 0.0, 2.0], "max_time_s": 15.0,
    })
    m = run_landing(cfg, tmp_path / "run", progress=False)
    assert m["landed"], m["reason"]
    assert m["camera"].startswith("rendered")
    assert m["detection_rate"] > 0.5  # the last frames before touchdown see the tag too close to decode
    assert m["touchdown"]["offset_from_tag_m"] < 0.2
    rows = (tmp_path / "run" / "trajectory.csv").read_text().splitlines()
    assert rows[0].startswith("t,mode,") and len(rows) > 50


def test_bad_scenario_and_variant_named(tmp_path, capsys):
    from alight.cli import main

    assert main(["land", "--scenario", "nope", "--out", str(tmp_path / "r")]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="'windw'"):
        from_dict(LandConfig, {"variant": "invariant+windw"})
    with pytest.raises(ValueError, match="camera_hz"):
        from_dict(LandConfig, {"rates": {"camera_hz": 30.0}})  # 200 / 30 is not a whole number of steps


def test_ctrl_c_leaves_a_valid_partial_run(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "alight.cli", "land", "--scenario", "default", "--out", str(out), "--quiet"]
    p = subprocess.Popen(cmd, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "config.toml").exists():
        time.sleep(0.1)
    time.sleep(4.0)  # some frames into the flight
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and not m["landed"] and m["camera_frames"] > 0
    assert (out / "trajectory.csv").read_text().count("\n") > 1
