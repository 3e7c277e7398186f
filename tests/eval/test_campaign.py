"""Campaigns (eval/campaign.py): the design, one trial, resume, the executor, the presets.

The smoke preset (8 geometric flights and one rendered at 160x120) is flown once in this
process (``smoke`` fixture) and once on a LocalCluster of two workers; everything else
that needs flights uses a few geometric ones (about a second each)."""

from __future__ import annotations

import csv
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
from alight.config import ConfigError
from alight.eval import campaign as cp
from alight.runtime.executor import ExecutorConfig

GEOMETRIC = """
name = "geo"
trials_per_cell = {seeds}

[base]
scenario = "fast-geometric"

[base.overrides]
max_time_s = 15.0

[[axis]]
key = "scenario.platform.motion.speed"
values = [3.0]
"""


def _geometric(tmp_path: Path, seeds: int) -> tuple[cp.CampaignConfig, Path]:
    path = tmp_path / "geo.toml"
    path.write_text(GEOMETRIC.format(seeds=seeds))
    return cp.load_campaign(config_file=str(path))


def _table(out: Path, drop=cp.TIMING_COLUMNS) -> list[dict]:
    with open(out / "trials.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def _metrics_bytes(out: Path) -> dict[str, bytes]:
    return {p.parent.name: p.read_bytes() for p in (out / "trials").glob("*/metrics.json")}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    cfg, src = cp.load_campaign("smoke")
    out = tmp_path_factory.mktemp("smoke") / "in-process"
    summary = cp.run_campaign(cfg, out, ExecutorConfig(workers=1), source=src, progress=False)
    return out, summary


# ------------------------------------------------------------------ the design


def test_latin_hypercube_is_seeded_and_fills_every_stratum():
    u = cp.latin_hypercube(10, 3, np.random.default_rng(7))
    assert u.shape == (10, 3) and np.all((u >= 0) & (u < 1))
    for j in range(3):   # one point in each tenth of every column
        assert sorted(np.floor(u[:, j] * 10).astype(int)) == list(range(10))
    assert np.array_equal(u, cp.latin_hypercube(10, 3, np.random.default_rng(7)))
    assert not np.array_equal(u, cp.latin_hypercube(10, 3, np.random.default_rng(8)))


def test_range_axes_are_sampled_over_their_range_and_seeded(tmp_path):
    path = tmp_path / "lhs.toml"
    path.write_text("""
name = "lhs"
seed = 3
samples = 7
[base]
scenario = "fast-geometric"
[[axis]]
key = "scenario.platform.motion.speed"
range = [2.0, 30.0]
[[axis]]
key = "variant"
values = ["gray", "invariant+window"]
""")
    cfg, src = cp.load_campaign(config_file=str(path))
    trials = cp.expand(cfg, src)
    assert len(trials) == 14
    speeds = [t.config.scenario.platform.motion.speed for t in trials]
    # the grid axis is crossed with each sampled point: both variants fly the same speeds
    assert speeds[0::2] == speeds[1::2] and [t.config.variant for t in trials[:2]] == ["gray", "invariant+window"]
    strata = sorted(int((s - 2.0) / 4.0) for s in speeds[0::2])
    assert strata == list(range(7))   # 7 strata of 4 m/s over 2-30 m/s, one point each
    assert [t.key for t in cp.expand(cfg, src)] == [t.key for t in trials]   # seeded: the same design again
    other = cp.expand(config.replace_path(cfg, "seed", 4), src)
    assert [t.config.scenario.platform.motion.speed for t in other] != speeds


def test_per_seed_axes_draw_one_value_per_flight_seed_in_every_cell(tmp_path):
    path = tmp_path / "phase.toml"
    path.write_text("""
name = "phase"
seed = 5
trials_per_cell = 40
[base]
scenario = "fast-geometric"
[base.overrides]
"scenario.platform.motion.profile" = "stop-and-go"
[[axis]]
key = "scenario.platform.motion.speed"
values = [6.0, 10.0]
[[axis]]
key = "scenario.platform.motion.cycle_offset_s"
name = "cycle_offset_s"
per_seed = [0.0, 8.0]
""")
    cfg, src = cp.load_campaign(config_file=str(path))
    trials = cp.expand(cfg, src)
    assert len(trials) == 80   # a covariate, not a cell: 2 speeds x 40 seeds
    offsets = [t.config.scenario.platform.motion.cycle_offset_s for t in trials]
    assert offsets == [dict(t.values)["cycle_offset_s"] for t in trials]   # the table's column is what flew
    assert offsets[:40] == offsets[40:]   # the same seed draws the same phase at both speeds
    assert [t.seed for t in trials[:40]] == list(range(40))
    assert all(0.0 <= o < 8.0 for o in offsets) and len(set(offsets[:40])) == 40
    # uniform over the cycle: 40 draws leave no quarter of it empty, and none holds over 20
    quarters = np.bincount(np.floor(np.array(offsets[:40]) / 2.0).astype(int), minlength=4)
    assert quarters.min() >= 1 and quarters.max() <= 20
    assert [t.key for t in cp.expand(cfg, src)] == [t.key for t in trials]   # seeded: the same design again
    other = cp.expand(config.replace_path(cfg, "seed", 6), src)
    assert [t.config.scenario.platform.motion.cycle_offset_s for t in other][:40] != offsets[:40]


@pytest.mark.parametrize("text, message", [
    ('[[axis]]\nkey = "scenario.platform.motion.sped"\nvalues = [1.0]\n',
     r"axis\[0\]\.scenario\.platform\.motion\.sped.*bad\.toml.*no such key"),
    ('[[axis]]\nkey = "scenario.platform.motion.speed"\nvalues = [40.0]\n',
     r"axis\[0\]\.scenario\.platform\.motion\.speed.*bad\.toml.*out of range"),
    ('[[axis]]\nkey = "scenario.sun.elevation_deg"\nrange = [60.0, 20.0]\n', r"axis\[0\]\.range.*bad\.toml.*low < high"),
    ('[[axis]]\nkey = "variant"\nvalues = ["gray"]\nrange = [1.0, 2.0]\n', r"axis\[0\].*bad\.toml.*exactly one"),
    ('[[axis]]\nkey = "scenario.platform.motion.cycle_offset_s"\nper_seed = [8.0]\n',
     r"axis\[0\]\.per_seed.*bad\.toml.*low < high"),
    ('[[axis]]\nkey = "scenario.platform.motion.cycle_offset_s"\nper_seed = [3000.0, 4000.0]\n',
     r"axis\[0\]\.scenario\.platform\.motion\.cycle_offset_s.*bad\.toml.*out of range"),
    ('trials_per_cell = 0\n', r"trials_per_cell.*bad\.toml"),
    ('[[axis]]\nkey = "variant"\nvalues = ["gray", "gray"]\n', r"axis.*bad\.toml.*same flight"),
    ('[[axis]]\nkey = "casters"\nvalues = ["forest"]\n', r"axis\[0\].*bad\.toml.*casters"),
])
def test_config_errors_name_the_key_and_the_file(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text('[base]\nscenario = "fast-geometric"\n' + text)
    with pytest.raises(ConfigError, match=message):
        cp.expand(*cp.load_campaign(config_file=str(path)))


def test_the_cli_names_a_bad_key_in_one_line(tmp_path, capsys):
    from alight.cli import main

    path = tmp_path / "bad.toml"
    path.write_text('[base]\nscenario = "nope"\n')
    assert main(["campaign", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "base.scenario" in err[0] and "bad.toml" in err[0] and "unknown scenario" in err[0]


def test_presets_validate_and_expand(capsys):
    from alight.cli import main
    from alight.detector.pipeline import parse_variant

    assert main(["campaign", "--list-presets"]) == 0
    assert capsys.readouterr().out.split() == ["detector-ablation", "envelope", "faults", "shadow-stress", "smoke", "speed"]
    trials = {}
    for name in cp.list_presets():
        cfg, src = cp.load_campaign(name)
        trials[name] = cp.expand(cfg, src)
        assert all(t.config.render_threads == 1 for t in trials[name])
    assert {k: len(v) for k, v in trials.items()} == {"smoke": 9, "envelope": 384, "shadow-stress": 128,
                                                        "detector-ablation": 48, "faults": 900, "speed": 2000}
    env = trials["envelope"]
    for part, hi, profile in (("straight", 30.0, "straight"), ("circle-30m", 12.0, "circle")):
        ts = [t for t in env if t.part == part]
        speeds = sorted({t.config.scenario.platform.motion.speed for t in ts})
        assert len(speeds) == 16 and sorted(int((s - 2.0) / ((hi - 2.0) / 16)) for s in speeds) == list(range(16))
        assert {t.config.scenario.platform.motion.profile for t in ts} == {profile}
        assert all(15.0 <= t.config.scenario.sun.elevation_deg <= 75.0 for t in ts)
        for t in ts:   # the named shadow layout became one caster of that kind, with the own shadow
            kind = dict(t.values)["casters"]
            assert [c.kind for c in t.config.scenario.casters] == [kind] and t.config.scenario.quadrotor.cast_shadow
            assert {"gray": "bw", "invariant+window": "bluegreen"}[t.config.variant] == t.config.scenario.tag.print
    assert {t.config.scenario.platform.motion.turn_radius for t in env if t.part == "circle-30m"} == {30.0}
    abl = trials["detector-ablation"]
    assert len({t.config.variant for t in abl}) == 16 and all(parse_variant(t.config.variant) for t in abl)
    assert {t.config.scenario.tag.pad for t in abl} == {"tagCustom48h12-2level"}
    ss = trials["shadow-stress"]
    assert {t.config.scenario.sun.cloud.transmittance for t in ss} == {1.0, 0.25}
    assert all(15.0 <= t.config.scenario.sun.elevation_deg <= 30.0 for t in ss)
    assert {dict(t.values)["casters"] for t in ss} == {"own-shadow-only", "building"}


def _shadowed(trial, at: float) -> float:
    """Shadow fraction of the outer tag at time ``at`` with the platform at its place,
    from the scene's geometry (the renderer's occlusion rays)."""
    from alight.eval.loop import world_state
    from alight.render.scene import SceneRenderer
    from alight.scenes import motion, plant
    from alight.scenes.scenario import pad_design

    c = trial.config
    r = SceneRenderer(c.scenario, c.camera, c.render, threads=1)
    ps = motion.trajectory(c.scenario.platform.motion, np.array([at]))[0]
    q = plant.QuadState.hover(np.array([ps.x, ps.y, 4.0]), yaw=ps.theta)
    T_WC = np.eye(4)
    T_WC[:3, :3], T_WC[:3, 3] = np.diag([1.0, -1.0, -1.0]), [ps.x, ps.y, 4.0]
    st = world_state(c, at, ps, q, T_WC)
    r.set_state(st)
    return r.shadow_fraction(st, pad_design(c.scenario.tag).tags[0])


def test_shadow_layouts_put_the_shadow_on_the_path_when_asked():
    """Rendered geometry, not the layout's own arithmetic: the tree's crown shades the tag
    at tree_at_s (not 1 s before or after); the building's edge crosses it at building_at_s."""
    cfg, src = cp.load_campaign("envelope")
    trials = cp.expand(cfg, src)
    lay = cfg.casters
    tree = next(t for t in trials if t.part == "straight" and dict(t.values)["casters"] == "tree")
    assert _shadowed(tree, lay.tree_at_s) > 0.9
    assert _shadowed(tree, lay.tree_at_s - 1.5) == 0.0 and _shadowed(tree, lay.tree_at_s + 1.5) == 0.0
    bld = next(t for t in trials if t.part == "straight" and dict(t.values)["casters"] == "building")
    assert _shadowed(bld, lay.building_at_s - 0.5) == 0.0 and _shadowed(bld, lay.building_at_s + 0.5) == 1.0


# ------------------------------------------------------------------ flights


def test_smoke_campaign_in_process(smoke):
    out, s = smoke
    assert (s["trials"], s["ran"], s["reused"], s["errors"], s["lost"]) == (9, 9, 0, 0, 0)
    rows = _table(out, drop=())
    assert [int(r["trial"]) for r in rows] == list(range(9))
    assert (out / "trials.parquet").is_file() and (out / "campaign.toml").is_file() and (out / "base.toml").is_file()
    assert config.loads_toml(cp.CampaignConfig, (out / "campaign.toml").read_text()) == cp.load_campaign("smoke")[0]
    geo = [r for r in rows if r["part"] == "geometric"]
    # 3 m/s lands; at 24 m/s the platform outruns the airframe (the smoke preset's comment says so)
    assert all(r["landed"] == "True" for r in geo if r["scenario.platform.motion.speed"] == "3.0")
    fast = [r for r in geo if r["scenario.platform.motion.speed"] == "24.0"]
    assert len(fast) == 4 and {r["failure_mode"] for r in fast} <= {"lost-target", "timeout"}
    assert all(r["landed"] == "False" and float(r["sim_time_s"]) == 20.0 for r in fast)
    for r in geo:
        m = json.loads((out / "trials" / r["key"] / "metrics.json").read_text())
        assert r["landed"] == str(m["landed"]) and float(r["detection_rate"]) == m["detection_rate"]
        assert r["sun_elevation_deg"] == r["scenario.sun.elevation_deg"] and m["tag_view"] is None
        assert "wall_time_s" not in m   # timings live in run.json
        if r["landed"] == "True":
            assert float(r["touchdown_offset_m"]) == m["touchdown"]["offset_from_tag_m"]
        else:   # no touchdown: no touchdown columns
            assert r["touchdown_offset_m"] == "" and "touchdown" not in m
    ren = next(r for r in rows if r["part"] == "rendered")
    tv = json.loads((out / "trials" / ren["key"] / "metrics.json").read_text())["tag_view"]
    assert tv["frames"] == int(ren["camera_frames"]) and sum(tv["bin_visible"]) == tv["visible_frames"] > 50
    assert tv["bin_visible"][0] > 0 and tv["bin_visible"][-1] > 0   # lit, then in the building's shadow
    assert sum(tv["bin_detected"]) == tv["detected_visible"] <= tv["visible_frames"]
    assert ren["shadow_casters"] == "building" and ren["detector_variant"] == "invariant+window"


def test_smoke_on_a_local_cluster_gives_the_same_table(smoke, tmp_path):
    out, _ = smoke
    cfg, src = cp.load_campaign("smoke")
    s = cp.run_campaign(cfg, tmp_path / "cluster", ExecutorConfig(workers=2), source=src, progress=False,
                        report=False)
    assert (s["trials"], s["ran"]) == (9, 9)
    assert _table(tmp_path / "cluster") == _table(out)
    assert _metrics_bytes(tmp_path / "cluster") == _metrics_bytes(out)
    workers = {r["worker"] for r in _table(tmp_path / "cluster", drop=())}
    assert len(workers) == 2 and not any(w.endswith(f":{os.getpid()}") for w in workers)


def test_rerun_flies_nothing_and_rewrites_the_same_tables(smoke):
    out, _ = smoke
    before = {p: (p.stat().st_mtime_ns, p.stat().st_ino) for p in (out / "trials").glob("*/*.json")}
    csv_text, pq = (out / "trials.csv").read_bytes(), (out / "trials.parquet").read_bytes()
    cfg, src = cp.load_campaign("smoke")
    s = cp.run_campaign(cfg, out, ExecutorConfig(workers=1), source=src, progress=False, report=False)
    assert (s["ran"], s["reused"]) == (0, 9)
    assert (out / "trials.csv").read_bytes() == csv_text and (out / "trials.parquet").read_bytes() == pq
    assert {p: (p.stat().st_mtime_ns, p.stat().st_ino) for p in (out / "trials").glob("*/*.json")} == before


def test_another_campaign_in_the_same_folder_is_refused(smoke):
    out, _ = smoke
    cfg, src = cp.load_campaign("smoke")
    with pytest.raises(ConfigError, match="another campaign"):
        cp.run_campaign(config.replace_path(cfg, "seed", 1), out, ExecutorConfig(workers=1), source=src,
                        progress=False)


def test_the_refly_command_reproduces_the_trial(smoke, tmp_path):
    """The report's command for a failing geometric trial and for the rendered one flies
    exactly the trial (alight land, no cached renderer, no tag-view tap)."""
    from alight.cli import main

    out, _ = smoke
    rows = {r["key"]: r for r in _table(out, drop=())}
    md = (out / "report.md").read_text()
    for key in (next(k for k, r in rows.items() if r["part"] == "geometric" and r["landed"] == "False"),
                next(k for k, r in rows.items() if r["part"] == "rendered")):
        cmd = next(line for line in md.splitlines() if f"trials/{key}/config.toml" in line)
        argv = cmd[cmd.index("alight land"):].rstrip(" |").split()[1:]
        assert argv[argv.index("--seed") + 1] == rows[key]["seed"]
        argv[argv.index("--out") + 1] = str(tmp_path / key)
        main(argv + ["--quiet"])
        again = json.loads((tmp_path / key / "metrics.json").read_text())
        trial = json.loads((out / "trials" / key / "metrics.json").read_text())
        trial.pop("tag_view")
        assert {k: v for k, v in again.items() if k not in cp.TIMING_METRICS} == trial


def test_a_raising_trial_is_recorded_and_the_campaign_completes(tmp_path, monkeypatch):
    cfg, src = _geometric(tmp_path, seeds=3)
    real = cp._fly

    def fly(land, tag_view, cache):
        if land.seed == 1:
            raise RuntimeError("injected failure")
        return real(land, tag_view, cache)

    monkeypatch.setattr(cp, "_fly", fly)
    out = tmp_path / "c"
    s = cp.run_campaign(cfg, out, ExecutorConfig(workers=1), source=src, progress=False)
    assert (s["trials"], s["ran"], s["errors"], s["landed"]) == (3, 3, 1, 2)
    rows = _table(out, drop=())
    bad = rows[1]
    assert (bad["seed"], bad["status"], bad["failure_mode"]) == ("1", "error", "error")
    assert bad["error"] == "RuntimeError: injected failure"
    err = json.loads((out / "trials" / bad["key"] / "error.json").read_text())
    assert err["kind"] == "trial" and "injected failure" in err["traceback"] and "in fly" in err["traceback"]
    assert not (out / "trials" / bad["key"] / "metrics.json").exists()
    assert "RuntimeError: injected failure" in (out / "report.md").read_text()
    # a trial's own error is its result: not flown again, unless asked
    assert cp.run_campaign(cfg, out, ExecutorConfig(workers=1), source=src, progress=False, report=False)["ran"] == 0
    monkeypatch.setattr(cp, "_fly", real)
    s = cp.run_campaign(cfg, out, ExecutorConfig(workers=1), source=src, progress=False, report=False,
                        retry_failed=True)
    assert (s["ran"], s["errors"], s["landed"]) == (1, 0, 3)
    assert not (out / "trials" / bad["key"] / "error.json").exists()


def _reference_and_command(tmp_path: Path, seeds: int, workers: int, out_name: str):
    """A geometric campaign flown once in this process (the reference table), and the CLI
    command that flies it again into ``tmp_path / out_name``."""
    cfg, src = _geometric(tmp_path, seeds=seeds)
    ref = tmp_path / "reference"
    cp.run_campaign(cfg, ref, ExecutorConfig(workers=1), source=src, progress=False, report=False)
    out = tmp_path / out_name
    cmd = [sys.executable, "-m", "alight.cli", "campaign", "--config", str(src), "--out", str(out), "--workers",
           str(workers), "--quiet", "--no-report"]
    return cfg, src, ref, out, cmd


def test_kill_9_of_the_client_then_rerun_flies_only_the_unfinished(tmp_path):
    cfg, src, ref, out, cmd = _reference_and_command(tmp_path, seeds=6, workers=1, out_name="killed")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and len(list(out.glob("trials/*/metrics.json"))) < 2:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = {p: (p.stat().st_mtime_ns, p.stat().st_ino) for p in out.glob("trials/*/metrics.json")}
    assert 2 <= len(done) < 6, "the campaign finished before it could be killed"
    s = cp.run_campaign(cfg, out, ExecutorConfig(workers=1), source=src, progress=False, report=False)
    assert (s["ran"], s["reused"]) == (6 - len(done), len(done))   # the finished ones were not flown again
    assert {p: (p.stat().st_mtime_ns, p.stat().st_ino) for p in done} == done
    assert _table(out) == _table(ref) and _metrics_bytes(out) == _metrics_bytes(ref)
    assert not list(out.rglob(".*~tmp*"))


TINY_RENDERED = {
    "name": "tiny", "camera_mode": "rendered", "variant": "invariant+window", "render_threads": 1,
    "scenario": {"tag": {"print": "bluegreen"}, "sun": {"model": "directional", "elevation_deg": 60.0},
                 "platform": {"motion": {"speed": 0.5}}},
    "camera": {"width_px": 160, "height_px": 120, "fov_deg": 70.0}, "render": {"spp": 1},
    "mission": {"tracking_time_s": 1.0}, "start_offset": [-1.0, 0.0, 3.0], "track_offset": [0.0, 0.0, 2.0],
    "max_time_s": 2.5,
}


def test_a_cached_renderer_and_planner_fly_a_trial_as_fresh_ones_do(tmp_path):
    from alight.eval.cameras import RenderedCamera
    from alight.eval.loop import LandConfig
    from alight.runtime.executor import worker_cache
    from alight.scenes.scenario import pad_design

    a = config.from_dict(LandConfig, TINY_RENDERED)
    b = config.replace_path(a, "scenario.platform.motion.speed", 1.0)   # same scene layout, other motion
    cfg = cp.CampaignConfig()
    ta, tb = (cp.Trial(0, cp.trial_key(c, cfg), "", (), 0, c) for c in (a, b))
    cache = worker_cache()
    for k in [k for k in cache if isinstance(k, tuple) and k[0] == "alight.eval.campaign"]:
        del cache[k]
    first = cp.run_trial(ta, str(tmp_path / "1"), {"tag_view": True})
    renderers = cache[("alight.eval.campaign", "renderer")]
    (renderer,) = renderers.values()
    cp.run_trial(tb, str(tmp_path / "1"), {"tag_view": True})
    again = cp.run_trial(ta, str(tmp_path / "2"), {"tag_view": True})
    assert list(renderers.values()) == [renderer] and len(cache[("alight.eval.campaign", "planner")]) == 1
    assert first["camera_frames"] == 50 and first["detection_rate"] > 0.3
    m1, m2 = ((tmp_path / d / "trials" / ta.key / "metrics.json").read_bytes() for d in ("1", "2"))
    assert m1 == m2
    assert {k: v for k, v in again.items() if k not in cp.TIMING_COLUMNS} == \
        {k: v for k, v in first.items() if k not in cp.TIMING_COLUMNS}
    other = config.replace_path(a, "scenario.tag.print", "bw")
    with pytest.raises(ValueError, match="another scene layout"):
        RenderedCamera(other.scenario, other.camera, other.render, 20.0, "gray", other.detector,
                       pad_design(other.scenario.tag), np.random.default_rng(0), renderer=renderer)


def test_a_worker_running_other_sources_refuses_the_trial(tmp_path):
    cfg, src = _geometric(tmp_path, seeds=1)
    (trial,) = cp.expand(cfg, src)
    with pytest.raises(RuntimeError, match="other|keyed with 0000"):
        cp.run_trial(trial, str(tmp_path / "c"), {}, code_sha256="0000")
    assert not (tmp_path / "c").exists()   # nothing filed under the key


# ------------------------------------------------------------------ the report


def test_wilson_interval_against_hand_computed_values():
    from alight.eval.report import wilson_interval

    # 8 of 10: p = 0.8, z = 1.95996, z^2 = 3.84146; centre (0.8 + 0.192073) / 1.384146 = 0.716740,
    # half-width 1.95996 sqrt(0.016 + 0.0096037) / 1.384146 = 0.226578
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.490162, abs=2e-6) and hi == pytest.approx(0.943318, abs=2e-6)
    # 0 of 5: centre = half-width = (z^2 / 10) / (1 + z^2 / 5) = 0.21724
    assert wilson_interval(0, 5) == pytest.approx((0.0, 0.43448), abs=2e-5)
    assert wilson_interval(5, 5) == pytest.approx((1 - 0.43448, 1.0), abs=2e-5)
    assert all(np.isnan(wilson_interval(0, 0)))
    # the interval always holds the observed rate (a 5/5 cell once came out 1 - 1e-16 and
    # crashed the report's error bars); all-success and all-failure end exactly at 1 and 0
    for n in range(1, 301):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n, lo, hi)
        assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0


def test_the_report_is_self_contained_and_lists_the_failing_trials(smoke):
    import base64
    import re

    from alight.eval.report import wilson_interval

    out, _ = smoke
    html = (out / "report.html").read_text()
    pngs = sorted((out / "plots").glob("*.png"))
    assert [p.name for p in pngs] == ["detection.png", "failures_by_axis.png", "success_vs_speed.png",
                                      "time_to_land.png", "touchdown.png"]
    embedded = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert sorted(base64.b64decode(e) for e in embedded) == sorted(p.read_bytes() for p in pngs)
    assert not re.search(r'(src|href)="(?!data:)', html)   # nothing to fetch: opens offline
    md = (out / "report.md").read_text()
    assert all(f"](plots/{p.name})" in md for p in pngs)
    failing = [r for r in _table(out, drop=()) if r["landed"] == "False"]
    assert len(failing) == 5
    for r in failing:
        cmd = f"alight land --config {out}/trials/{r['key']}/config.toml --seed {r['seed']}"
        assert cmd in md and cmd in html
    lo, hi = wilson_interval(9 - len(failing), 9)
    assert f"| all | 9 | {9 - len(failing)} | {100 * (9 - len(failing)) / 9:.1f}% | {100 * lo:.1f}-{100 * hi:.1f}% |" in md


def test_alight_report_rewrites_the_report(smoke, capsys):
    from alight.cli import main

    out, _ = smoke
    (out / "report.html").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "report.html").is_file() and "report.html" in capsys.readouterr().out
    assert main(["report", str(out / "trials")]) == 2


@pytest.mark.slow
def test_report_opens_in_headless_chromium_and_shows_the_success_plot(smoke, tmp_path):
    """Setup: Debian's `chromium` (setup.sh installs it when the slow tests are to run)."""
    chromium = Path("/usr/bin/chromium")
    if not chromium.exists():
        pytest.skip("no /usr/bin/chromium (Debian package `chromium`) for the screenshot test")
    out, _ = smoke
    shot = tmp_path / "report.png"
    r = subprocess.run([str(chromium), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        f"--screenshot={shot}", "--window-size=1280,2200", (out / "report.html").as_uri()],
                       capture_output=True, timeout=120)
    assert r.returncode == 0 and shot.is_file(), r.stderr.decode()[-2000:]
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)[..., :3]
    assert img.shape[0] == 2200 and img.shape[1] == 1280
    # the success-vs-speed plot (the first one) is drawn: its blue and orange curves show
    blue = np.all(np.abs(img - np.array([0x1f, 0x77, 0xb4]) / 255) < 0.08, axis=-1)
    orange = np.all(np.abs(img - np.array([0xff, 0x7f, 0x0e]) / 255) < 0.08, axis=-1)
    assert blue.sum() > 200 and orange.sum() > 50


@pytest.mark.slow
def test_the_smoke_campaign_on_a_dask_scheduler_with_two_workers_gives_the_same_table(smoke, tmp_path):
    """`dask scheduler` + two `dask worker` processes on loopback, reached by --scheduler-file:
    the smoke preset (its rendered trial included) gives the in-process run's table."""
    local, _ = smoke
    sched = tmp_path / "scheduler.json"
    dask = str(Path(sys.executable).with_name("dask"))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env=env)]
    try:
        deadline = time.time() + 60
        while not sched.exists() and time.time() < deadline:
            time.sleep(0.05)
        procs += [subprocess.Popen([dask, "worker", "--scheduler-file", str(sched), "--nthreads", "1", "--host",
                                    "127.0.0.1", "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}")],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env) for i in range(2)]
        r = subprocess.run([sys.executable, "-m", "alight.cli", "campaign", "--preset", "smoke", "--out",
                            str(tmp_path / "dask"), "--scheduler-file", str(sched), "--quiet", "--no-report"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    assert _table(tmp_path / "dask") == _table(local)
    assert _metrics_bytes(tmp_path / "dask") == _metrics_bytes(local)
    assert len(_metrics_bytes(local)) == 9


@pytest.mark.slow
def test_kill_9_of_a_worker_midway_the_campaign_completes_with_the_same_table(tmp_path):
    """`alight campaign --workers 2` (its own LocalCluster): kill -9 the worker process
    that finished the first trial while the others fly; its trial in flight is flown
    again elsewhere (or by its restarted worker) and the table is the uninterrupted one."""
    _, _, ref, out, cmd = _reference_and_command(tmp_path, seeds=8, workers=2, out_name="killed-worker")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 180
        while time.time() < deadline and proc.poll() is None and not list(out.glob("trials/*/metrics.json")):
            time.sleep(0.02)
        first = list(out.glob("trials/*/metrics.json"))
        assert first, "no trial finished"
        victim = json.loads((first[0].parent / "run.json").read_text())["pid"]
        assert victim != proc.pid
        os.kill(victim, signal.SIGKILL)
        out_text, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-3000:]
    assert len(list(out.glob("trials/*/metrics.json"))) == 8
    later = {json.loads(p.read_text())["pid"] for p in out.glob("trials/*/run.json")}
    assert len(later - {victim}) >= 1   # the others were flown by the other (or a restarted) worker
    assert _table(out) == _table(ref) and _metrics_bytes(out) == _metrics_bytes(ref)
