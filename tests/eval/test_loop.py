"""The closed loop (eval/loop.py): its steps, a truth-fed landing, and the regression trajectories.

The regression files in tests/eval/regression/ guard the loop's arithmetic.
fast-geometric.csv (seed 0) is flown with the idealisations of its first recording (commit
47666d2, before the loop was split into steps): ``_AS_RECORDED`` sets perfect navigation
and the constant 5 cm measurement noise; both files were re-recorded when issue 12 changed
the physics by design (DJI M100 airframe, body-frame drag, contact touchdown, a trimmed
start). default.csv is the rendered
default scenario with the honest defaults (physical camera, delivered images, GNSS
navigation), re-recorded when those defaults changed the flight by design (default.json
says when). The geometric loop is pure numpy/CasADi arithmetic and must agree row by row
to 1e-6 m. The rendered loop reads Mitsuba images, whose last bits depend on the CPU's
vector instructions; on the machine they were recorded on (the fingerprint in
default.json) it must agree to 1e-6 m too, elsewhere it must fly the same flight (same
modes, positions within 2 cm, the same landing within 1 cm).
"""

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from alight.config import from_dict
from alight.eval.cameras import GeometricCamera, GeometricCameraConfig
from alight.eval.land import load_scenario, run_landing
from alight.eval.loop import ClosedLoop, LandConfig
from alight.scenes.scenario import pad_design

REG = Path(__file__).parent / "regression"


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _max_diff(a, b, columns):
    worst = 0.0
    for ra, rb in zip(a, b):
        for k in columns:
            x, y = float(ra[k]), float(rb[k])
            if not (math.isnan(x) and math.isnan(y)):
                worst = max(worst, abs(x - y))
    return worst


NUMERIC = ("t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "target_x", "target_y", "target_z",
           "target_theta", "target_v", "rel_distance", "error", "est_x", "est_y", "est_z", "est_theta", "est_v")


_AS_RECORDED = {"fast-geometric": (("navigation.preset", "perfect"), ("measurement_noise.model", "constant")),
                "default": ()}


def _as_recorded(name: str) -> LandConfig:
    from alight.config import replace_path

    cfg = load_scenario(name)
    for key, value in _AS_RECORDED[name]:
        cfg = replace_path(cfg, key, value)
    return cfg


def test_geometric_scenario_reproduces_the_recorded_trajectory(tmp_path):
    m = run_landing(_as_recorded("fast-geometric"), tmp_path / "run", progress=False)
    got, want = _rows(tmp_path / "run" / "trajectory.csv"), _rows(REG / "fast-geometric.csv")
    assert m["landed"]
    assert len(got) == len(want)
    assert [r["mode"] for r in got] == [r["mode"] for r in want]
    assert list(got[0])[:len(want[0])] == list(want[0])     # the recorded columns first, in order (added after)
    assert _max_diff(got, want, NUMERIC) <= 1e-6


def _render_fingerprint() -> dict:
    import re

    from alight.render.backend import choose_variant, versions

    flags = set()
    try:
        flags = set(re.search(r"^flags\s*:(.*)$", Path("/proc/cpuinfo").read_text(), re.M).group(1).split())
    except (OSError, AttributeError):
        pass
    return {"variant": choose_variant("auto").variant, **versions(),
            "cpu_flags": sorted(flags & {"avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl"})}


def test_rendered_default_scenario_reproduces_the_recorded_trajectory(tmp_path):
    m = run_landing(_as_recorded("default"), tmp_path / "run", progress=False)
    got, want = _rows(tmp_path / "run" / "trajectory.csv"), _rows(REG / "default.csv")
    recorded_on = json.loads((REG / "default.json").read_text())
    assert m["landed"] and m["camera"].startswith("rendered")
    if _render_fingerprint() == recorded_on["fingerprint"]:
        assert len(got) == len(want)
        assert [r["mode"] for r in got] == [r["mode"] for r in want]
        assert _max_diff(got, want, NUMERIC) <= 1e-6
    else:  # another CPU: Mitsuba's last bits differ, the flight must not
        assert abs(len(got) - len(want)) <= 2
        n = min(len(got), len(want))
        assert _max_diff(got[:n], want[:n], ("x", "y", "z", "est_x", "est_y", "est_z")) <= 0.02
        assert abs(m["touchdown"]["offset_from_tag_m"] - recorded_on["touchdown_offset_from_tag_m"]) <= 0.01


def _truth_fed_config(speed: float, heading_deg: float) -> LandConfig:
    """The controller study the old tests flew with their own copy of the loop: the true
    target state to the controllers, the geometric camera for the mission's detections."""
    return from_dict(LandConfig, {
        "name": "truth-fed", "camera_mode": "geometric", "target_estimate": "truth",
        "navigation": {"preset": "perfect"},
        "scenario": {"platform": {"motion": {"speed": speed, "start_heading_deg": heading_deg}}},
        "start_offset": [-4.0, 1.0, 5.0], "track_offset": [-1.5, 0.0, 4.0], "max_time_s": 20.0,
    })


def test_truth_fed_loop_lands_on_a_5mps_platform_with_warm_replans():
    loop = ClosedLoop(_truth_fed_config(5.0, 20.0))
    res = loop.run()
    assert res.status == "touchdown"
    assert [(tr.from_mode, tr.to_mode) for tr in res.transitions] == [("discover", "track"), ("track", "land"),
                                                                      ("land", "touchdown")]
    td = res.touchdown
    assert td.on_deck and td.success, td.reasons
    assert np.linalg.norm(td.offset_P) < 0.15          # within 15 cm of the tag centre
    assert td.descent_speed < 0.9 and td.horizontal_speed < 0.3
    land_err = [r.error for r in res.rows if r.mode == "land"]
    assert land_err and max(land_err) < 0.3            # never near the 1 m abort bound
    assert res.plans[0].success and res.plans[0].solver == "ipopt"
    assert len(res.plans) > 1 and all(p.success and p.solver == "sqpmethod" for p in res.plans[1:])
    # touchdown before the plan ended: the gear meets the deck while still descending
    assert res.transitions[-1].t <= res.plans[-1].t_end + 0.5
    # the controllers were given the truth: the logged "estimate" is the platform itself
    r = res.rows[-1]
    assert (r.est_x, r.est_y, r.est_v) == (r.target_x, r.target_y, r.target_v)


def test_a_noiseless_measurement_is_the_true_tag_position_and_arrives_after_the_latency():
    cfg = from_dict(LandConfig, {"camera_mode": "geometric", "latency_s": 0.05, "start_offset": [0.0, 0.3, 4.0],
                                 "geometric": {"pixel_sigma": 0.0, "dropout": 0.0}, "navigation": {"preset": "perfect"}})
    loop = ClosedLoop(cfg)
    arrivals = {}
    while loop.t < 0.3:
        t, n = loop.t, len(loop.frames)
        loop.tick()
        arrivals.update({f.t: (t, f) for f in loop.frames[n:]})
    assert len(arrivals) == 5                 # captured at 0, 0.05, ..., 0.2; the 0.25 frame still in flight
    assert [f.t_arrival for f in loop.in_flight] == [pytest.approx(0.3)]
    for t_cap, (t_arr, f) in arrivals.items():
        assert t_arr == pytest.approx(t_cap + 0.05)
        assert f.detected and (f.nis is not None or t_cap < 0.1)   # the first two initialise the filter
        # PnP on exact corners through the chain: the true tag centre within a millimetre
        np.testing.assert_allclose(f.z_W, f.true_W, atol=1e-3)
    assert loop.ekf.initialised                             # the arrivals reached the filter


def test_loop_uses_an_injected_camera_and_labels_it():
    cfg = load_scenario("fast-geometric")
    design = pad_design(cfg.scenario.tag)
    cam = GeometricCamera(GeometricCameraConfig(dropout=1.0), cfg.camera, design, np.random.default_rng(0))
    res = ClosedLoop(dataclasses.replace(cfg, max_time_s=1.0), camera=cam).run()
    assert res.n_frames == 20 and res.n_detections == 0     # every frame dropped: nothing measured
    assert res.status == "timeout" and not res.plans
    assert {r.mode for r in res.rows} == {"discover"}
    assert cam.label.endswith("NOT rendered)")


def test_geometric_camera_measures_the_true_pose_and_drops_small_tags():
    from alight.eval.loop import world_state
    from alight.scenes import plant

    cfg = LandConfig(camera_mode="geometric")
    design = pad_design(cfg.scenario.tag)
    exact = GeometricCameraConfig(pixel_sigma=0.0, dropout=0.0)
    loop = ClosedLoop(cfg, camera=GeometricCamera(exact, cfg.camera, design, np.random.default_rng(0)))
    T_WC = plant.camera_pose(loop.q.T_WB, plant.gimbal_state(loop.q.R_WB), cfg.scenario.camera_mount)
    st = world_state(cfg, 0.0, loop.ps, loop.q, T_WC)
    true_T_CF = np.linalg.inv(st.T_WC) @ st.T_WF
    d = loop.sense(0.0).detections.chosen
    assert d is not None and d.T_CF is not None
    np.testing.assert_allclose(d.T_CF[:3, 3], true_T_CF[:3, 3], atol=1e-6)   # 5 m away, exact corners
    np.testing.assert_allclose(d.T_CF[:3, :3], true_T_CF[:3, :3], atol=1e-6)
    tiny = dataclasses.replace(exact, min_side_px=1e4)   # larger than the image: never detectable
    loop2 = ClosedLoop(cfg, camera=GeometricCamera(tiny, cfg.camera, design, np.random.default_rng(0)))
    assert loop2.sense(0.0).detections.chosen is None


def _exact_geometric(**nav):
    """Exact corners, perfect navigation but for ``nav``, and the constant 5 cm measurement
    noise (so that the errors a test plants are not gated away)."""
    return from_dict(LandConfig, {"camera_mode": "geometric", "geometric": {"pixel_sigma": 0.0, "dropout": 0.0},
                                  "navigation": {"preset": "perfect", **nav}, "measurement_noise": {"model": "constant"}})


def test_the_chain_reads_the_pose_at_the_time_stamp():
    """An image stamped 20 ms late is carried through the pose of 20 ms later: the tag
    lands ahead by the quadrotor's velocity times 20 ms (the geometry of a stamp error)."""
    loop = ClosedLoop(_exact_geometric(camera_time_offset_s=0.02))
    ms = []
    while loop.t < 6.0:
        n = len(loop.frames)
        loop.tick()
        ms += [f for f in loop.frames[n:] if f.z_W is not None and 3.5 <= f.t]
    assert loop.mission.mode == "track" and len(ms) >= 30     # steady tracking: flying with the platform
    v = np.array([1.0, 0.0, 0.0])                             # the default platform: 1 m/s along +x
    for f in ms:
        np.testing.assert_allclose(np.array(f.z_W) - f.true_W, v * 0.02, atol=0.005)


def test_gnss_bias_moves_quadrotor_and_target_estimates_together():
    """The flight software knows itself only through a drifting GNSS: its own position and
    the target's world estimate are both metres off, their difference is not, and it lands."""
    cfg = from_dict(LandConfig, {"camera_mode": "geometric", "navigation": {"preset": "gnss",
                                                                             "pos_bias_sigma_m": [3.0, 3.0, 1.0]},
                                 "scenario": {"platform": {"motion": {"speed": 3.0}}}})
    loop = ClosedLoop(cfg)
    res = loop.run()
    assert res.status == "touchdown" and res.touchdown.success, res.touchdown and res.touchdown.reasons
    rows = [r for r in res.rows if not math.isnan(r.est_x)]
    own = np.array([[r.nav_x - r.x, r.nav_y - r.y, r.nav_z - r.z] for r in rows])
    world = np.array([[r.est_x - r.target_x, r.est_y - r.target_y, r.est_z - r.target_z] for r in rows])
    rel = world - own
    assert np.linalg.norm(own.mean(axis=0)) > 1.0                   # metres of own-position error ...
    assert np.linalg.norm(world.mean(axis=0)) > 1.0                 # ... inherited by the target's world estimate
    assert np.sqrt(np.mean(np.sum(rel ** 2, axis=1))) < 0.2         # ... and cancelled in the relative estimate
    nees = [r.nees_pos for r in rows if not math.isnan(r.nees_pos)]
    assert nees and np.mean(nees) < 10.0                            # scored in the navigation frame: not absurd


class _HidingCamera:
    """The scenario's geometric camera with the tag hidden (occluded: no detection) over
    ``[t0, t1)`` [s] of capture time."""

    def __init__(self, inner, t0: float, t1: float):
        self.inner, self.t0, self.t1 = inner, t0, t1
        self.label, self.rendered = inner.label, inner.rendered

    def capture(self, world, seed):
        frame = self.inner.capture(world, seed)
        if self.t0 <= world.t < self.t1:
            fd = dataclasses.replace(frame.detections, detections=(), chosen=None)
            frame = dataclasses.replace(frame, detections=fd)
        return frame


def _geometric_loop(cfg, hide=None):
    import numpy as np

    from alight.eval.loop import make_camera

    rng_cam = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(3)[0])
    cam = make_camera(cfg, rng_cam)
    return ClosedLoop(cfg, camera=cam if hide is None else _HidingCamera(cam, *hide))


def test_a_go_around_when_the_tag_is_hidden_while_landing_and_the_second_attempt_lands(tmp_path):
    cfg = load_scenario("fast-geometric")
    clear = _geometric_loop(cfg).run()
    t_land = next(tr.t for tr in clear.transitions if tr.to_mode == "land")
    assert clear.touchdown.success and not any(tr.to_mode == "go-around" for tr in clear.transitions)
    # hide the tag from 1 s into the descent for 1.5 s: unseen 0.5 s later the mission aborts
    res = _geometric_loop(cfg, hide=(t_land + 1.0, t_land + 2.5)).run()
    modes = [(tr.from_mode, tr.to_mode) for tr in res.transitions]
    first = modes.index(("land", "go-around"))
    assert modes[first:first + 3] == [("land", "go-around"), ("go-around", "track"), ("track", "land")]
    ga = res.transitions[first]
    # unseen counts from the last detection, up to a frame (0.05 s) before the occlusion
    assert "unseen" in ga.reason and t_land + 1.5 - 0.05 <= ga.t <= t_land + 1.5 + 0.1
    # it climbed back to the go-around height before re-acquiring, then landed
    back = res.transitions[first + 1]
    assert back.t >= t_land + 2.5
    rows = [r for r in res.rows if ga.t <= r.t <= back.t]
    assert max(r.z - r.target_z for r in rows) >= cfg.mission.go_around_height_m - cfg.mission.altitude_tol_m
    assert res.status == "touchdown" and res.touchdown.success
    assert sum(tr.to_mode == "land" for tr in res.transitions) == 2


def test_a_circle_platform_landing_in_the_geometric_loop_lands():
    # 10 m/s on a 30 m circle (0.33 rad/s): the 2-D plan along the heading, the lateral
    # axis and the turn's centripetal feed-forward to the PID; the contact physics decides
    from alight.config import replace_path

    cfg = replace_path(replace_path(replace_path(load_scenario("fast-geometric"), "scenario.platform.motion.profile",
                                                 "circle"), "scenario.platform.motion.speed", 10.0),
                       "scenario.platform.motion.turn_radius", 30.0)
    res = ClosedLoop(cfg).run()
    td = res.touchdown
    assert res.status == "touchdown" and td.success and td.failure_mode is None
    assert float(np.linalg.norm(td.offset_P)) < 0.2 and td.settle_time_s is not None
    # the platform turned through a good part of the circle meanwhile
    heading = np.unwrap([r.target_theta for r in res.rows])
    assert heading[-1] - heading[0] == pytest.approx(10.0 / 30.0 * res.t_end, rel=0.01)
    # the level-off led across the turn (landing.level_across, the deck's v omega = 3.3 m/s^2
    # counted in what it loses): the contact comes 0.27 m/s across the deck (measured; 0.42
    # with the flared level-off of 2026-12-25, whose 50 geometric seeds of this cell meet the
    # deck at a median 0.17 m/s horizontally, 90th percentile 0.30, as before), led along the
    # track only 0.66 m/s outwards, most of the gear's 1 m/s limit
    def across(r):
        th = r.rows[-1].target_theta
        return float(np.asarray(r.touchdown.v_rel_W)[:2] @ [-math.sin(th), math.cos(th)])

    along_only = ClosedLoop(replace_path(cfg, "landing.level_across", False)).run()
    assert abs(across(res)) < 0.45 and across(along_only) < -0.5


def _circle_30m_10mps():
    from alight.config import replace_path

    cfg = load_scenario("fast-geometric")
    for key, value in (("scenario.platform.motion.profile", "circle"), ("scenario.platform.motion.speed", 10.0),
                       ("scenario.platform.motion.turn_radius", 30.0)):
        cfg = replace_path(cfg, key, value)
    return cfg


def test_the_search_follows_the_two_wheel_prediction_and_reacquires_on_a_circle():
    # Tag hidden 3-7 s on a 30 m circle at 10 m/s: the EKF drops the target, the mission
    # recovers and searches where the two-wheel model puts it (straight-line dead
    # reckoning would be 100 * 4^2 / 60 = 27 m off the circle by the end), re-acquires, lands.
    res = _geometric_loop(_circle_30m_10mps(), hide=(3.0, 7.0)).run()
    modes = [tr.to_mode for tr in res.transitions]
    assert "recover" in modes and modes[-3:] == ["track", "land", "touchdown"]
    assert any(tr.to_mode == "track" and tr.t > 7.0 for tr in res.transitions)
    gap = [math.hypot(r.x - r.target_x, r.y - r.target_y) for r in res.rows if 3.0 <= r.t <= 8.0]
    assert max(gap) < 3.0
    assert res.touchdown.success


def test_the_search_never_leaves_the_geofence():
    from alight.config import replace_path

    # straight road at 14 m/s, tag hidden for good from 5 s: the search would lead 140 m
    # down the road in its 10 s; with a 100 m fence its reference brakes to stop 90 m on
    cfg = replace_path(replace_path(load_scenario("fast-geometric"), "scenario.platform.motion.speed", 14.0),
                       "geofence_radius_m", 100.0)
    cfg = replace_path(cfg, "max_time_s", 25.0)
    loop = _geometric_loop(cfg, hide=(5.0, math.inf))
    res = loop.run()
    assert res.status == "timeout" and "recover" in [tr.to_mode for tr in res.transitions]
    # the search starts from the estimate at the last measurement (captured before 5 s)
    t_seed, seed = loop.last_target
    assert 4.5 < t_seed < 5.0 and seed.omega == 0.0
    far = max(math.hypot(r.x - seed.p_W[0], r.y - seed.p_W[1]) for r in res.rows if r.t >= t_seed)
    assert 80.0 < far < 100.0
    last = res.rows[-1]
    assert math.hypot(last.vx, last.vy) < 0.5            # holding, not flying on


def test_a_search_after_a_glimpse_runs_down_the_road_not_along_a_noise_turn():
    from alight.config import replace_path

    # 14 m/s, the tag seen only in the first 0.3 s: six measurements leave the filter a yaw
    # rate of -0.23 rad/s that is noise (its std is larger). The search used to follow it
    # and its predicted heading (1 s of prediction after the last measurement): 24 m off the
    # road by 4 s, never re-acquired. It now runs straight from the last measurement's
    # estimate: within the navigation's bias (~1.7 m here) of the road, re-acquires, lands.
    cfg = replace_path(load_scenario("fast-geometric"), "scenario.platform.motion.speed", 14.0)
    loop = _geometric_loop(cfg, hide=(0.3, 3.0))
    res = loop.run()
    assert res.touchdown is not None and res.touchdown.success
    assert any(tr.to_mode == "track" and tr.t > 3.0 for tr in res.transitions)
    assert max(abs(r.y - r.target_y) for r in res.rows if 0.3 <= r.t <= 4.0) < 4.0
    assert loop.last_target[1].omega == 0.0


def test_search_progress_cruises_then_brakes_to_stop_at_the_fence():
    from alight.eval.loop import _SEARCH_BRAKE_MPS2 as A
    from alight.eval.loop import _search_progress

    v, fence = 14.0, 90.0
    t_b = (fence - v * v / (2 * A)) / v
    assert _search_progress(v, 1.0, fence) == (14.0, 14.0, 0.0)
    s, speed, dec = _search_progress(v, t_b + 1.0, fence)
    assert s == pytest.approx(v * t_b + v - A / 2) and speed == pytest.approx(v - A) and dec == A
    assert _search_progress(v, t_b + v / A + 5.0, fence) == (fence, 0.0, 0.0)
    # too fast to stop inside: it starts at the speed that just stops at the fence
    s, speed, _ = _search_progress(30.0, 1e-9, 20.0)
    assert speed == pytest.approx(math.sqrt(2 * A * 20.0))
    samples = [_search_progress(v, t, fence)[0] for t in np.linspace(0, 30, 301)]
    assert max(samples) <= fence and all(b >= a for a, b in zip(samples, samples[1:]))
    # a horizon before the fence: at rest by the horizon, cruising then braking into it
    s_end, speed, _ = _search_progress(v, 10.0, 1000.0, horizon=10.0)
    assert speed == pytest.approx(0.0, abs=1e-9) and s_end == pytest.approx(v * 10.0 - v * v / (2 * A))
    assert _search_progress(v, 9.0, 1000.0, horizon=10.0)[1] == pytest.approx(A * 1.0)
    assert _search_progress(v, 2.0, 1000.0, horizon=2.0)[1] == pytest.approx(0.0, abs=1e-9)   # starts slower
    assert _search_progress(v, 0.0, 1000.0, horizon=2.0)[1] == pytest.approx(A * 2.0)


def test_the_search_path_holds_the_last_acceleration_then_cruises_within_the_fence():
    from alight.eval.loop import _search_path, _search_progress

    for t in (0.0, 1.0, 7.5, 30.0):   # no acceleration: the constant-speed search (its braking, signed)
        s, v, dec = _search_progress(14.0, t, 90.0, 10.0)
        assert _search_path(14.0, 0.0, 2.0, t, 90.0, 10.0) == pytest.approx((s, v, -dec))
    # pulling away from 2 m/s at 3 m/s^2, held 2 s: 2 t + 1.5 t^2 at 2 + 3 t, then 8 m/s on
    assert _search_path(2.0, 3.0, 2.0, 1.0, 1000.0) == pytest.approx((3.5, 5.0, 3.0))
    assert _search_path(2.0, 3.0, 2.0, 5.0, 1000.0) == pytest.approx((10.0 + 8.0 * 3.0, 8.0, 0.0))
    # braking from 6 m/s at 3 m/s^2 (held longer than it takes): stops after 2 s and 6 m, and stays
    assert _search_path(6.0, -3.0, 5.0, 1.0, 1000.0) == pytest.approx((4.5, 3.0, -3.0))
    for t in (2.0, 4.0, 20.0):
        assert _search_path(6.0, -3.0, 5.0, t, 1000.0) == pytest.approx((6.0, 0.0, 0.0))
    # within the fence and never backwards, whatever it held; at rest by the horizon
    for u, b in ((14.0, 3.0), (2.0, 4.0), (10.0, -2.0), (0.0, 3.9)):
        path = [_search_path(u, b, 2.0, t, 90.0, 10.0) for t in np.linspace(0.0, 12.0, 601)]
        s = [p[0] for p in path]
        assert max(s) <= 90.0 + 1e-9 and all(y >= x - 1e-9 for x, y in zip(s, s[1:])), (u, b)
        assert path[-1][1] == pytest.approx(0.0, abs=1e-9)
        # its speed is the path's slope (to the sampling's resolution)
        slope = np.gradient(s, 0.02)
        assert np.max(np.abs(slope[5:-5] - [p[1] for p in path][5:-5])) < 0.1, (u, b)


def test_a_lost_platform_pulling_away_is_searched_for_with_its_acceleration_held():
    # The last estimate: 2 m/s along +y at (10, 5), pulling away at 3 m/s^2, lost 1 s ago.
    # The search reference is where the held acceleration puts it (2 + 1.5 = 3.5 m on, at
    # 5 m/s, accelerating 3 m/s^2); with search_accelerates off, at the last speed (2 m on).
    from alight.config import replace_path
    from alight.control import TargetState
    from alight.eval.loop import Decision

    for on, (ds, v, a) in ((True, (3.5, 5.0, 3.0)), (False, (2.0, 2.0, 0.0))):
        cl = ClosedLoop(replace_path(load_scenario("fast-geometric"), "search_accelerates", on))
        cl.last_target = (4.0, TargetState((10.0, 5.0, 0.5), math.pi / 2, 2.0, 0.0, 0.0, 3.0))
        p_ref, v_ref, a_ff, yaw = cl._search_reference(Decision(5.0, "recover", None, None))
        assert p_ref[:2] == pytest.approx([10.0, 5.0 + ds], abs=1e-9) and yaw == pytest.approx(math.pi / 2)
        assert v_ref == pytest.approx([0.0, v, 0.0], abs=1e-9) and a_ff == pytest.approx([0.0, a, 0.0], abs=1e-9)


def test_no_re_plan_within_replan_stop_s_of_the_plans_end():
    # The geometric default landing re-plans every 0.5 s; none may start within
    # replan_stop_s of the end of the plan it replaces (each plan starts at its t[0]).
    from alight.config import replace_path

    for stop in (0.5, 1.5):
        res = ClosedLoop(replace_path(load_scenario("fast-geometric"), "replan_stop_s", stop)).run()
        assert res.touchdown is not None and res.touchdown.success
        plans = [p for p in res.plans if p.success]
        starts = [float(p.t[0]) for p in plans]
        assert len(plans) >= 2, stop
        for prev, new in zip(plans, plans[1:]):
            assert float(new.t[0]) < prev.t_end - stop + 1e-9, (stop, starts)
        if stop == 1.5:
            assert len(plans) < n_default, (len(plans), n_default)
        n_default = len(plans)


def test_a_body_fixed_camera_is_refused_by_the_loop_with_the_field_named():
    from alight.config import ConfigError

    with pytest.raises(ConfigError, match=r"scenario\.camera_mount\.mount"):
        from_dict(LandConfig, {"camera_mode": "geometric", "scenario": {"camera_mount": {"mount": "body"}}})


def test_the_gnss_loop_filter_carries_the_navigation_jitter_as_frame_motion():
    """The default geometric landing with gnss: the EKF's q_frame is the navigation preset's
    (frame_q), the jitter is not in R, and the filter is consistent: 3-D position NEES
    inside its chi-square 95% band and NIS well above the 0.5-0.75 of the jitter-in-R model."""
    from alight.estimation.measurement import OwnStateNoise
    from alight.eval.land import _consistency_metrics as consistency_metrics
    from alight.scenes.navigation import NAV_PRESETS

    cfg = dataclasses.replace(load_scenario("default"), camera_mode="geometric")
    loop = ClosedLoop(cfg)
    assert loop.ekf.config.q_frame == pytest.approx(OwnStateNoise.from_nav(NAV_PRESETS["gnss"]).frame_q())
    res = loop.run()
    assert res.status == "touchdown"
    m = consistency_metrics(res)
    lo, hi = m["nees_pos_band_95"]
    assert lo <= m["nees_pos_mean"] <= hi and m["nis_mean"] > 1.5


def test_motion_blur_in_the_loop_samples_the_flight_over_an_exposure_ending_at_the_frame():
    """camera.motion_blur_subframes in the closed loop: the renderer gets sub-frame worlds
    from the simulated flight (not the scenario's scripted approach), at times spread over
    the exposure that ends at the frame's time, the platform where it truly was then."""
    from alight.config import replace_path

    cfg = load_scenario("default")
    for key, value in (("camera", {"width_px": 160, "height_px": 120, "fov_deg": 70.0, "motion_blur_subframes": 3}),
                       ("render.spp", 1), ("max_time_s", 0.3)):
        cfg = replace_path(cfg, key, from_dict(type(cfg.camera), value) if key == "camera" else value)
    loop = ClosedLoop(cfg)
    r = loop.camera.renderer
    seen, real = [], r.render_exposure

    def spy(st, subs, seed, spp=None):
        seen.append((st.t, [(s.t, s.platform.x) for s in subs]))
        return real(st, subs, seed, spp)

    r.render_exposure = spy
    loop.run()
    assert len(seen) >= 5
    x0, v = cfg.scenario.platform.motion.start_xy[0], cfg.scenario.platform.motion.speed
    for t, subs in seen[1:]:                                # (the frame at t = 0 has no past: clamped)
        ts = np.array([s[0] for s in subs])
        te = (ts[-1] - ts[0]) * 3 / 2                        # sub-frames at (j + 0.5) / 3 of it
        assert 0.0 < te <= cfg.camera.sensor.exposure_max_s + 1e-12
        np.testing.assert_allclose(ts, t - te + (np.arange(3) + 0.5) / 3 * te, atol=1e-12)
        np.testing.assert_allclose([s[1] for s in subs], x0 + v * ts, atol=1e-9)


def test_rolling_shutter_in_the_loop_times_each_band_by_its_row_ending_at_the_frame():
    """camera.row_readout_s in the closed loop (with motion blur): each band of rows is
    rendered from the simulated flight at its own row's exposure, the bottom row's ending
    at the frame's time (rows above it earlier by a row readout each), the platform where
    it truly was; the flight still detects its tag in >= 80% of the frames."""
    from alight.config import replace_path

    readout = 1e-4
    cfg = load_scenario("default")
    for key, value in (("camera", {"width_px": 320, "height_px": 240, "fov_deg": 70.0, "motion_blur_subframes": 2,
                                   "row_readout_s": readout, "rolling_shutter_bands": 6}),
                       ("render.spp", 1), ("max_time_s", 0.4)):
        cfg = replace_path(cfg, key, from_dict(type(cfg.camera), value) if key == "camera" else value)
    loop = ClosedLoop(cfg)
    assert "rolling shutter 100 us/row" in loop.camera.label
    r = loop.camera.renderer
    seen, real = [], r.render_rolling

    def spy(st, band_states, seed, spp=None):
        seen.append((st.t, [(b.centre_row, [(s.t, s.platform.x) for s in subs]) for b, subs in band_states]))
        return real(st, band_states, seed, spp)

    r.render_rolling = spy
    res = loop.run()
    assert len(seen) >= 7 and res.n_detections >= 0.8 * res.n_frames
    x0, v = cfg.scenario.platform.motion.start_xy[0], cfg.scenario.platform.motion.speed
    for t, bands in seen[2:]:                             # (the first frames reach back before t = 0)
        assert [c for c, _ in bands] == [19.5, 59.5, 99.5, 139.5, 179.5, 219.5]
        for centre_row, subs in bands:
            ts = np.array([s[0] for s in subs])
            te = (ts[-1] - ts[0]) * 2                         # sub-frames at (j + 0.5) / 2 of it
            end = t - (239 - centre_row) * readout
            np.testing.assert_allclose(ts, end - te + (np.arange(2) + 0.5) / 2 * te, atol=1e-12)
            np.testing.assert_allclose([s[1] for s in subs], x0 + v * ts, atol=1e-9)


def test_the_spectral_camera_flies_in_the_closed_loop():
    """camera.model = 'spectral' in the loop (Nikon D5100 sensitivities, the full sunsky):
    frames are rendered spectrally, named so, and the tag is detected in them; the
    RGB-only 'sunsky-fast' is refused by name."""
    from alight.config import ConfigError, replace_path

    cfg = load_scenario("default")
    with pytest.raises(ConfigError, match=r"scenario\.sun\.model"):
        replace_path(cfg, "camera.model", "spectral")
    for key, value in (("scenario.sun.model", "sunsky"), ("camera.model", "spectral"),
                       ("max_time_s", 0.5)):
        cfg = replace_path(cfg, key, value)
    loop = ClosedLoop(cfg)
    assert loop.camera.renderer.spectral and "spectral" in loop.camera.label
    res = loop.run()
    assert res.n_frames >= 9 and res.n_detections >= 0.8 * res.n_frames


def test_a_stop_and_go_platform_is_landed_on_with_its_acceleration_fed_forward():
    """Geometric loop, stop-and-go at 6 m/s (8 s period, up to 2.4 m/s^2): the flight
    software's acceleration estimate (the kinematic filter on the tag positions) follows
    the platform's while it tracks: wherever |a| > 1.5 m/s^2, 95% of the samples within
    0.8 m/s^2, all within 2.0, RMS 0.4, mean 0.1 (the constant-jerk filter, the default:
    measured 0.52, 1.43, 0.31, -0.01; seeds 0-5 0.32-0.59, 0.50-1.43, 0.19-0.33, of which
    seeds 2 and 4 arrive 1.02 and 1.08 m/s sideways, past the gear's 1 m/s, where the
    constant-acceleration filter lands seed 2 and not 4; that filter, weighted, measured
    0.91, 1.73, 0.47 at seed 0 and 0.36-0.47 RMS over seeds 0-5; unweighted 0.67, 1.00, 0.36;
    the window slope of the EKF's speed, the default before those, max 0.63, RMS 0.28, mean
    -0.16: less noise, more lag), and the quadrotor lands on the deck. The same flight with
    the earlier model (q_v 0.1, no acceleration) loses the tag and never lands (0/20 seeds
    measured; bench/RESULTS.md)."""
    from alight.config import replace_path
    from alight.scenes import motion as _motion

    cfg = load_scenario("default")
    for k, v in (("camera_mode", "geometric"), ("max_time_s", 30.0), ("scenario.platform.motion.profile", "stop-and-go"),
                 ("scenario.platform.motion.speed", 6.0)):
        cfg = replace_path(cfg, k, v)
    loop = ClosedLoop(cfg)
    pairs = []
    while loop.tick():
        if loop.mission.mode == "track" and loop.step_index % 10 == 0:
            pairs.append((_motion.acceleration(cfg.scenario.platform.motion, loop.t), loop.platform_acceleration(loop.t)))
    res = loop.result(0.0)
    assert res.status == "touchdown" and res.touchdown.success, res.touchdown
    strong = [(a, e) for a, e in pairs if abs(a) > 1.5]
    err = np.array([e - a for a, e in strong])
    assert len(strong) > 20 and np.percentile(np.abs(err), 95) < 0.8 and np.abs(err).max() < 2.0, strong
    assert np.sqrt(np.mean(err ** 2)) < 0.4, strong
    assert abs(err.mean()) < 0.1, err.mean()
    old = replace_path(replace_path(cfg, "ekf.q_v", 0.1), "acceleration.enabled", False)
    res_old = ClosedLoop(old).run()
    assert not (res_old.status == "touchdown" and res_old.touchdown.success), res_old.status


def test_the_nested_pad_keeps_the_target_in_view_through_stop_and_go_braking():
    # Stop-and-go at 10 m/s (0-10 m/s at up to 3.9 m/s^2), the default scenario with the
    # geometric camera, seed 3. Braking, the quadrotor overshoots the tag in the final
    # descent and the frame's edge cuts the single 0.5 m tag: both landings it starts in
    # 20 s are aborted (tag unseen for 0.5 s: go-around), no touchdown. The paper's nested
    # pad (a 0.12 m tag inside the 0.6 m one) keeps the inner tag in view: it lands on the
    # first attempt. (With the window-slope acceleration, the default before, seed 2 showed
    # the same: the single tag lost in track and never landed.) The overshoot is the
    # constant-acceleration filter's lag (kinematic_order 2, flown here); with the default
    # constant-jerk filter the single tag lands seeds 0-9 of this flight (measured: 10/10,
    # one go-around at seed 2), so the nested pad's margin is shown on the lagging filter, and
    # with the planner's hover input cost (the default before 2026-12-24), whose along-track
    # surges added to the overshoot: with the thrust-vector cost the single tag stays in view
    # and lands this seed on its first attempt (measured). The level-off as it was then (led
    # along the track only, the contact predicted with the speed error held) is pinned too:
    # with the level-off across and the split prediction (2026-12-24) the single tag comes down
    # on this seed after one go-around, 0.6 m ahead of the tag and too fast sideways (measured;
    # with this test's lagging filter and hover input cost; not traced further). With the
    # detector's edge rule (detector.edge_clearance_cells, 2026-12-25: a tag within a cell of
    # the frame's edge is not chosen) the single tag is aborted once and its second landing
    # comes down too fast sideways (measured); the nested pad still lands on its first attempt.
    from alight.config import replace_path

    cfg = dataclasses.replace(load_scenario("default"), camera_mode="geometric", seed=3, max_time_s=20.0)
    for key, value in (("scenario.platform.motion.profile", "stop-and-go"), ("scenario.platform.motion.speed", 10.0),
                       ("acceleration.kinematic_order", 2), ("planner.input_cost", "hover"),
                       ("landing.level_across", False), ("landing.contact_error", "hold")):
        cfg = replace_path(cfg, key, value)
    single = ClosedLoop(cfg).run()
    nested = ClosedLoop(replace_path(cfg, "scenario.tag.pad", "tagCustom48h12-2level")).run()
    aborts = [sum(tr.to_mode == "go-around" and "tag unseen" in tr.reason for tr in r.transitions)
              for r in (single, nested)]
    assert aborts[0] >= 1 and (single.touchdown is None or not single.touchdown.success), single.transitions
    assert aborts[1] == 0 and nested.touchdown is not None and nested.touchdown.success, nested.transitions


def test_discovery_holds_its_height_so_a_platform_pulling_away_at_the_hand_over_is_tracked():
    # Stop-and-go at 10 m/s, 5.15 s into its 8 s cycle at t = 0: the platform is pulling
    # away at 3.7 m/s^2 from 1.9 m/s; the quadrotor starts 2 m behind and 5 m above it at
    # its speed (the default hand-over, 22 deg off the camera's axis, whose half field along
    # the track is 27.7 deg). Descending to the 3 m tracking height while discovering shrinks
    # the footprint: the tag leaves the view after 0.25 s, before the 1 s of discovery, and
    # the flight never tracks (seed 9). Holding the height until tracking keeps it in view.
    from alight.config import replace_path

    cfg = dataclasses.replace(load_scenario("default"), camera_mode="geometric", seed=9, max_time_s=4.0)
    for key, value in (("scenario.platform.motion.profile", "stop-and-go"), ("scenario.platform.motion.speed", 10.0),
                       ("scenario.platform.motion.cycle_offset_s", 5.15), ("scenario.tag.pad", "tagCustom48h12-2level")):
        cfg = replace_path(cfg, key, value)
    held, dropped = (ClosedLoop(replace_path(cfg, "discover_holds_height", h)).run() for h in (True, False))
    modes = [[tr.to_mode for tr in r.transitions] for r in (held, dropped)]
    assert "track" in modes[0] and "track" not in modes[1], modes
    # while discovering, the held flight stays within 0.3 m of its start height (5.5 m above
    # the ground); the other one has descended over 1 m by the time the tag leaves the view
    z = [[row.z for row in r.rows if row.mode == "discover" and row.t <= 1.0] for r in (held, dropped)]
    assert min(z[0]) > 5.5 - 0.3 and min(z[1]) < 5.5 - 1.0, (min(z[0]), min(z[1]))


def test_a_gimbal_pointed_at_the_estimate_keeps_a_platform_pulling_away_in_view():
    # The hand-over above (seed 9, 5.15 s into the cycle): with the nadir gimbal the tag
    # leaves the view after 0.25 s and the flight never tracks; leaned along the heading
    # at the estimate (gimbal.pointing = "target", the pitch joint at a Zenmuse X3's 90
    # deg) the camera sees it in 76 of 80 frames and tracks after the 1 s of discovery.
    # The look angle (the plant's, slewed at 120 deg/s) follows the true direction to the
    # tag within 2 deg once it has slewed (after 0.5 s): the estimate, not the truth, aims it.
    from alight.config import replace_path

    cfg = dataclasses.replace(load_scenario("default"), camera_mode="geometric", seed=9, max_time_s=4.0)
    for key, value in (("scenario.platform.motion.profile", "stop-and-go"), ("scenario.platform.motion.speed", 10.0),
                       ("scenario.platform.motion.cycle_offset_s", 5.15), ("scenario.tag.pad", "tagCustom48h12-2level"),
                       ("gimbal.pitch_limit_deg", 90.0)):
        cfg = replace_path(cfg, key, value)
    nadir, point = (ClosedLoop(replace_path(cfg, "gimbal.pointing", p)).run() for p in ("nadir", "target"))
    assert "track" not in [tr.to_mode for tr in nadir.transitions] and nadir.n_detections < 0.2 * nadir.n_frames
    assert [tr.to_mode for tr in point.transitions][:1] == ["track"] and point.n_detections > 0.9 * point.n_frames

    def true_look(row):   # the angle from nadir, along the heading, to the true tag
        fwd = (row.target_x - row.x) * math.cos(row.yaw) + (row.target_y - row.y) * math.sin(row.yaw)
        return math.degrees(math.atan2(fwd, row.z - row.target_z))

    err = [abs(row.gimbal_look_deg - true_look(row)) for row in point.rows if row.t > 0.5]
    assert max(err) < 2.0, max(err)
    assert max(row.gimbal_look_deg for row in point.rows) > 25.0                # it did lean
    assert all(row.gimbal_look_deg == 0.0 for row in nadir.rows)


def test_the_stop_and_go_scenario_lands_with_its_pointing_gimbal_and_not_without():
    # presets/land-stop-and-go.toml flown with the geometric camera (the rendered run is in
    # the README): the platform pulls away as the flight begins; pointing, it lands on the
    # first attempt; the same flight with the nadir gimbal sees the tag in a few frames only.
    from alight.config import replace_path

    cfg = dataclasses.replace(load_scenario("stop-and-go"), camera_mode="geometric", max_time_s=20.0)
    assert cfg.gimbal.pointing == "target" and cfg.scenario.platform.motion.cycle_offset_s == 5.15
    point = ClosedLoop(cfg).run()
    nadir = ClosedLoop(replace_path(cfg, "gimbal.pointing", "nadir")).run()
    assert point.touchdown is not None and point.touchdown.success
    assert [tr.to_mode for tr in point.transitions] == ["track", "land", "touchdown"]
    assert nadir.touchdown is None and nadir.n_detections < 0.05 * nadir.n_frames


def test_the_blur_and_rolling_shutter_worlds_carry_the_gimbals_look_angle():
    """RecentTruth (the sub-frame worlds of a rendered camera) keeps each step's look angle:
    its camera leans as the flight's did, not as a nadir gimbal would."""
    from alight.config import replace_path
    from alight.eval.loop import RecentTruth
    from alight.scenes import motion as _motion
    from alight.scenes.plant import QuadState

    cfg = replace_path(replace_path(load_scenario("default"), "gimbal.pointing", "target"), "gimbal.pitch_limit_deg", 90.0)
    rt = RecentTruth(cfg, 0.05)
    ps = _motion.trajectory(cfg.scenario.platform.motion, np.array([0.0]))[0]
    q = QuadState.hover([-2.0, 0.0, 5.5], yaw=0.0)
    rt.push(0.0, ps, q, 0.0)
    rt.push(0.005, ps, q, 0.3)
    axes = [st.T_WC[:3, 2] for st in rt.states_at([0.001, 0.006])]
    np.testing.assert_allclose(axes[0], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(axes[1], [math.sin(0.3), 0.0, -math.cos(0.3)], atol=1e-12)


def test_the_kinematic_acceleration_follows_stop_and_go_braking_closer_than_the_window_slope():
    # Stop-and-go at 10 m/s on the nested pad, the default scenario with the geometric
    # camera, seed 0, 12 s: the acceleration the controllers get (at the last accepted
    # measurement) against the platform's true one then, every 50 ms of track and land.
    # The window slope of the EKF's speed lags it (RMS 0.54-0.68 m/s^2 over seeds 0-3);
    # the kinematic filter on the tag positions lags less: the constant-jerk one, the
    # default, 0.40-0.53 of the window's RMS (0.26-0.29 m/s^2; the constant-acceleration
    # one measured 0.76-0.84 of it); the default lands seed 0 (the window's flight slides off
    # the deck's edge since the planner's thrust-vector input cost, 2026-12-24: measured).
    from alight.config import replace_path
    from alight.scenes import motion as _motion

    base = dataclasses.replace(load_scenario("default"), camera_mode="geometric", seed=0, max_time_s=12.0)
    for key, value in (("scenario.platform.motion.profile", "stop-and-go"), ("scenario.platform.motion.speed", 10.0),
                       ("scenario.tag.pad", "tagCustom48h12-2level")):
        base = replace_path(base, key, value)
    rms = {}
    for method in ("window", "kinematic"):
        cfg = replace_path(base, "acceleration.method", method)
        loop, err = ClosedLoop(cfg), []
        while loop.tick():
            if loop.mission.mode in ("track", "land") and loop.step_index % 10 == 0 and loop.t_last_update is not None:
                true = _motion.acceleration(cfg.scenario.platform.motion, loop.t_last_update)
                err.append(loop.platform_acceleration(loop.t) - true)
        res = loop.result(0.0)
        assert res.status == "touchdown" and (res.touchdown.success or method == "window"), (method, res.status)
        assert len(err) > 100
        rms[method] = float(np.sqrt(np.mean(np.square(err))))
    assert rms["kinematic"] < 0.65 * rms["window"], rms


def test_a_cooperative_platforms_reports_give_the_controllers_its_braking():
    # Stop-and-go at 10 m/s on the nested pad, geometric camera, seed 0, 12 s: with the
    # platform's own acceleration reports (10 Hz, 0.1 s latency, 0.1 m/s^2 noise, 5% loss, no
    # bias) the acceleration the controllers get at t is within 0.4 m/s^2 RMS of the
    # platform's true one at t (measured 0.30: the report's 0.1 s latency is 0.3 m/s^2 of
    # lag at the profile's 3.1 m/s^3 jerk), no worse than the camera-only kinematic
    # filter's (the default constant-jerk one: measured 0.32, 0.33 since the planner's
    # thrust-vector input cost, 0.299 against the link's 0.2995 since the rotor-speed drag:
    # the two are equal within 0.001 on this flight, a known result, README; since the
    # detector's edge rule, 2026-12-25, 0.302 against the camera-only 0.283: within 0.03; the
    # weighted constant-acceleration one, the default before: 0.68); the flight lands, and
    # metrics.json labels the cooperative link.
    from alight.config import replace_path
    from alight.eval.land import landing_metrics
    from alight.scenes import motion as _motion

    base = dataclasses.replace(load_scenario("default"), camera_mode="geometric", seed=0, max_time_s=12.0)
    for key, value in (("scenario.platform.motion.profile", "stop-and-go"), ("scenario.platform.motion.speed", 10.0),
                       ("scenario.tag.pad", "tagCustom48h12-2level"), ("platform_link.accel_bias_sigma_mps2", 0.0)):
        base = replace_path(base, key, value)
    rms, results = {}, {}
    for enabled in (False, True):
        cfg = replace_path(base, "platform_link.enabled", enabled)
        loop, err = ClosedLoop(cfg), []
        while loop.tick():
            if loop.mission.mode in ("track", "land") and loop.step_index % 10 == 0 and loop.t_last_update is not None:
                err.append(loop.platform_acceleration(loop.t) - _motion.acceleration(cfg.scenario.platform.motion,
                                                                                     loop.t))
        results[enabled] = res = loop.result(0.0)
        assert res.status == "touchdown" and res.touchdown.success, (enabled, res.status)
        assert len(err) > 100
        rms[enabled] = float(np.sqrt(np.mean(np.square(err))))
    assert rms[True] < 0.4 and rms[True] <= rms[False] + 0.03, rms
    m_on = landing_metrics(replace_path(base, "platform_link.enabled", True), results[True], "geometric")
    m_off = landing_metrics(base, results[False], "geometric")
    assert m_on["platform_link"].startswith("cooperative") and m_on["platform_reports_sent"] >= 80
    assert 0 <= m_on["platform_reports_lost"] < 0.15 * m_on["platform_reports_sent"]
    assert m_off["platform_link"].startswith("none") and "platform_reports_sent" not in m_off


def _headwind_config(estimate: bool) -> LandConfig:
    """10 m/s behind a platform in a steady 5 m/s headwind (no turbulence), geometric camera."""
    return from_dict(LandConfig, {
        "name": "headwind", "camera_mode": "geometric", "max_time_s": 7.0,
        "scenario": {"platform": {"motion": {"speed": 10.0}}},
        "wind": {"mean_W": [-5.0, 0.0, 0.0]}, "wind_estimate": {"enabled": estimate}})


def test_the_wind_estimate_holds_the_tracking_set_point_in_a_headwind():
    # the drag of 15 m/s of air against 0.22 g compensated on the ground speed: the tracker
    # trails its set-point (0.5 m behind the tag) until the integral catches up; compensated
    # on the estimated air speed it does not. Same seed, same world: only the estimate differs.
    # Measured, seeds 0-2 (2026-12-24, the walk 3.0): the true lag while tracking a median
    # -0.01-0.07 m with the estimate, 0.27-0.64 m behind without; the error over the first 2 s
    # 0.09-0.18 against 0.45-0.64 m.
    runs = {}
    for estimate in (True, False):
        res = ClosedLoop(_headwind_config(estimate)).run()
        track = [r for r in res.rows if r.mode == "track"]
        assert len(track) > 150, f"estimate={estimate}: too little tracking to compare"
        lag = float(np.median([(r.x - r.target_x) + 0.5 for r in track]))   # straight road along +x
        runs[estimate] = (res, lag, float(np.median([r.error for r in track[:100]])))
    res = runs[True][0]
    late = [r for r in res.rows if r.t > 3.0]
    # the estimate (logged beside the true wind) within 0.8 m/s of the steady 5 m/s headwind
    # (the drag models' mismatch: control.wind's tests); sideways the navigation's roll bias
    # (0.5 deg std) is explained as ~1 m/s of crosswind (0 with perfect navigation)
    assert np.median([r.wind_est_x for r in late]) == pytest.approx(-5.0, abs=0.8)
    assert np.median([abs(r.wind_est_y) for r in late]) < 1.5
    assert all(r.wind_x == -5.0 for r in res.rows)
    assert abs(runs[True][1]) < 0.12 and runs[False][1] < -0.2, (runs[True][1:], runs[False][1:])
    assert runs[True][2] < 0.25 and runs[False][2] > 0.35
    assert all(math.isnan(r.wind_est_x) for r in runs[False][0].rows)


def test_a_failed_landing_plan_is_retried_after_plan_retry_s_not_every_tick():
    # A plan bound of 5 deg cannot hold 14 m/s against the drag (20 deg): every landing
    # plan fails, the tracker keeps flying, and the next try comes plan_retry_s later.
    from alight.config import replace_path

    base = replace_path(load_scenario("fast-geometric"), "planner.theta_max_deg", 5.0)
    for retry in (0.25, 0.5):
        cfg = replace_path(replace_path(base, "plan_retry_s", retry), "max_time_s", 8.5)
        res = ClosedLoop(cfg).run()
        t_land = next(tr.t for tr in res.transitions if tr.to_mode == "land")
        tries = [e.t for e in res.events if e.event == "plan failed, tracking instead"]
        assert res.plans and not any(p.success for p in res.plans) and len(tries) == len(res.plans)
        assert tries[0] == pytest.approx(t_land, abs=1e-9)
        gaps = np.diff(tries)
        # control ticks are 0.02 s: each gap is the retry interval rounded up to a tick
        assert np.all(gaps >= retry - 1e-9) and np.all(gaps < retry + 0.02 + 1e-9), (retry, gaps)
        assert len(tries) == pytest.approx((res.t_end - t_land) / retry, abs=1.5), (retry, len(tries))


def test_trajectory_logs_the_platform_acceleration_and_the_model_probability():
    # fast-geometric, a constant 5 m/s: the true acceleration is 0; weighed by the model
    # probability the flight software's estimate stays small (the constant-jerk filter,
    # the default: measured RMS 0.04, max 0.13 m/s^2 over tracking and landing; unweighted
    # 0.20 and 0.51; the constant-acceleration one weighted 0.02 and 0.07), the probability
    # low (median 0.20, max 0.24; constant-acceleration 0.08 and 0.11). The window method
    # has no probability (NaN).
    from alight.config import replace_path

    runs = {}
    for w in (True, False):
        res = ClosedLoop(replace_path(load_scenario("fast-geometric"), "acceleration.model_weighting", w)).run()
        rows = [r for r in res.rows if r.mode in ("track", "land")]
        assert res.touchdown.success and all(r.target_a == 0.0 for r in res.rows)
        runs[w] = (np.array([r.est_a for r in rows]), np.array([r.accel_p for r in rows]))
    (ea_w, p_w), (ea_u, p_u) = runs[True], runs[False]
    assert np.sqrt(np.mean(ea_w ** 2)) < 0.08 and np.sqrt(np.mean(ea_u ** 2)) > 0.12
    assert np.median(p_w) < 0.3 and np.all(p_u == 1.0)
    cfg = replace_path(replace_path(load_scenario("fast-geometric"), "scenario.platform.motion.profile", "stop-and-go"),
                       "acceleration.method", "window")
    cfg = replace_path(cfg, "max_time_s", 4.0)
    res = ClosedLoop(cfg).run()
    assert all(math.isnan(r.accel_p) for r in res.rows) and max(abs(r.target_a) for r in res.rows) > 1.0


def test_the_level_offs_lead_lands_a_fast_platform_at_its_speed():
    # 14 m/s (the fast-geometric scenario, seeds 0-5), the plan ending at rest (the default
    # end, whose flare the old prediction missed) and the hover input cost (the default before
    # 2026-12-24), to compare with what was measured then: levelling before contact
    # drops the thrust that held the drag; predicted along the plan's flared descent and
    # gained before it (contact_prediction "plan", level_compensate), the vehicle meets the
    # deck at its speed; predicted from the descent speed and not led it levelled early and
    # arrived behind the deck's pace. Measured: the median along-track speed relative to the
    # deck at contact -0.05 against -0.32 m/s, every flight landed either way (flown with the
    # wind estimate's slow random walk of then; since the edge rule, which takes the last
    # detections of the tag filling the view, -0.17 against -0.39 m/s and one not led does
    # not land). With today's defaults (the planner's
    # thrust-vector input cost and the gust-following wind estimate since 2026-12-24) too.
    from alight.config import replace_path

    flared = (("landing.end_descending", False), ("landing.end_height", 0.1), ("landing.final_descent_speed", 0.3),
              ("planner.input_cost", "hover"), ("wind_estimate.wind_walk", 0.5))
    med = {}
    for led in (True, False, "today"):
        vx = []
        for seed in range(6):
            cfg = replace_path(load_scenario("fast-geometric"), "seed", seed)
            for key, value in (() if led == "today" else flared):
                cfg = replace_path(cfg, key, value)
            if not led:
                cfg = replace_path(replace_path(cfg, "landing.level_compensate", False),
                                   "landing.contact_prediction", "descent")
            res = ClosedLoop(cfg).run()
            assert res.touchdown is not None, (led, seed, res.status)
            # not led, seed 1 comes down too fast sideways (1.14 m/s) since the detector's edge
            # rule (2026-12-25; it landed before): only the led flights must all land
            assert res.touchdown.success or not led, (led, seed, res.touchdown.reasons)
            vx.append(float(res.touchdown.v_rel_W[0]))    # the road runs along +x
        med[led] = float(np.median(vx))
    assert abs(med[True]) < 0.2 and med[False] < -0.2, med
    assert med[True] > med[False] + 0.2, med
    assert abs(med["today"]) < 0.15, med


def _headwind(seed: int, old_end: bool = False) -> LandConfig:
    """The speed preset's headwind cell, geometric (10 m/s deck, 5 m/s headwind + Dryden, the
    nested pad, the pointing gimbal, the plan ending descending); ``old_end``: the plan ending
    at rest 0.1 m up (the default end), the planner's hover input cost and the wind estimate's
    slow random walk (0.5 m/s/sqrt(s)), the defaults before 2026-12-24."""
    from alight.config import replace_path

    cfg = load_scenario("default")
    for path, value in (("seed", seed), ("max_time_s", 30.0), ("camera_mode", "geometric"),
                        ("scenario.tag.pad", "tagCustom48h12-2level"), ("gimbal.pointing", "target"),
                        ("gimbal.pitch_limit_deg", 90.0), ("scenario.platform.motion.speed", 10.0),
                        ("wind.dryden.enabled", True), ("wind.mean_W", (-5.0, 0.0, 0.0))):
        cfg = replace_path(cfg, path, value)
    ends = ((("planner.input_cost", "hover"), ("wind_estimate.wind_walk", 0.5)) if old_end else
            (("landing.end_descending", True), ("landing.end_height", 0.3), ("landing.final_descent_speed", 0.6)))
    for path, value in ends:
        cfg = replace_path(cfg, path, value)
    return cfg


def test_the_contact_comes_at_the_final_descent_speed_in_a_headwind():
    # Seeds 18, 21 and 46 tipped over with the default end (the plan at rest 0.1 m up: the
    # gear met the deck inside the plan's flare at 0.85-1.0 m/s, 5.5-7.5 deg from level) and
    # the hover input cost, 0 and 1 landed either way. With the plan ending descending at
    # 0.6 m/s 10 cm above the contact height (the speed preset's) and the thrust-vector input
    # cost, every one lands at that descent, near level (with the wind estimate that follows
    # the gusts, 2026-12-24: 1.9-4.5 deg, seed 18 7.3 deg, a gust at the contact; the cell's
    # median 2.9 deg either way). Measured (geometric, seeds 0-149): 147/150 landed against
    # 129/150 (146/150 with the gust-following wind estimate). With the flared level-off that
    # asks for no downforce once level (2026-12-25) the contacts come a little faster than the
    # plan's 0.6 m/s (seed 0: 0.751 m/s, 0.8 deg; the gear's limit is 1 m/s).
    speeds, tilts = {}, []
    for old in (False, True):
        for seed in (0, 1, 18, 21, 46):
            res = ClosedLoop(_headwind(seed, old)).run()
            assert res.touchdown is not None, (old, seed, res.status)
            td = res.touchdown
            speeds[old, seed] = td.descent_speed
            if not old:
                assert td.success, (seed, td.failure_mode, td.reasons)
                assert 0.45 < td.descent_speed < 0.8 and math.degrees(td.tilt) < 8.0, (seed, td.descent_speed,
                                                                                        td.tilt)
                tilts.append(math.degrees(td.tilt))
    assert np.median(tilts) < 5.0, tilts
    assert max(speeds[True, s] for s in (18, 21, 46)) > 0.8, speeds   # the old end: the hard contacts


def test_the_fast_scenario_lands():
    # `alight land --scenario fast` (14 m/s, rendered, the single 0.5 m tag): the built-in
    # scenario the speed issue asks to land. Its tag leaves the view 0.2 s in and re-enters at
    # the frame's edge, small (4.5 px cells); with the edge rule for every size those first
    # detections were dropped and the vehicle never tracked (no touchdown in 40 s, measured
    # 2026-12-25: detector.edge_min_cell_px). Seed 0 lands 0.111 m from the tag.
    res = ClosedLoop(load_scenario("fast")).run()
    assert res.status == "touchdown" and res.touchdown.success, (res.status, res.transitions)
    assert float(np.linalg.norm(res.touchdown.offset_P)) < 0.25
