"""Faults in the closed loop: the seeded generators (scenes/faults.py), the camera-side
injector (eval/faults.py) and short flights of the fast-geometric scenario with faults.

Every statistical check states its expected value (closed form) and a tolerance of about
3-4 standard errors for the sample size used."""

import dataclasses
import math

import numpy as np
import pytest

from alight.config import from_dict, replace_path
from alight.eval.cameras import CameraFrame
from alight.eval.faults import FaultInjector
from alight.eval.land import landing_metrics, load_scenario
from alight.eval.loop import ClosedLoop, LandConfig
from alight.scenes.faults import (CameraFaults, DiscreteGusts, FaultConfig, GnssOutageConfig, GustConfig,
                                  OutageDrift, one_minus_cosine)
from alight.scenes.scenario import pad_design


def _faults(**tables) -> FaultConfig:
    return from_dict(FaultConfig, {k: {"enabled": True, **v} for k, v in tables.items()})


def _events(cfg: FaultConfig, n: int, seed: int = 1, base_latency_s: float = 0.03):
    rngs = {k: np.random.default_rng([seed, i]) for i, k in enumerate(("drop", "latency", "spike", "false_detection",
                                                                         "freeze"))}
    gen = CameraFaults(cfg, base_latency_s, rngs)
    return [gen.next() for _ in range(n)]


def _runs(flags):
    """Lengths of the runs of True in ``flags``."""
    out, n = [], 0
    for f in flags:
        if f:
            n += 1
        elif n:
            out.append(n)
            n = 0
    return out + ([n] if n else [])


# ------------------------------------------------------------------ generators


def test_independent_drops_occur_at_their_probability():
    ev = _events(_faults(drop={"probability": 0.05, "burst_start_probability": 0.0}), 100_000)
    rate = np.mean([e.dropped for e in ev])
    assert rate == pytest.approx(0.05, abs=0.0028)          # 4 standard errors of 100k Bernoulli(0.05)
    assert not any(e.in_burst for e in ev)


def test_burst_lengths_are_geometric_with_the_configured_mean():
    # Gilbert model: start 0.02 per frame outside a burst, mean length 4 (ends w.p. 1/4).
    ev = _events(_faults(drop={"probability": 0.0, "burst_start_probability": 0.02, "burst_mean_frames": 4.0}),
                 100_000)
    runs = np.array(_runs([e.in_burst for e in ev]))
    assert len(runs) > 1500
    assert runs.mean() == pytest.approx(4.0, abs=0.35)     # geometric: std 3.46, ~1700 runs: se 0.085
    assert np.mean(runs == 1) == pytest.approx(0.25, abs=0.04)
    pi_bad = 0.02 / (0.02 + 0.25)                           # stationary share of frames in a burst
    assert np.mean([e.dropped for e in ev]) == pytest.approx(pi_bad, abs=0.01)
    assert all(e.dropped for e in ev if e.in_burst)


def test_latency_jitter_has_the_configured_mean_and_std():
    lat = np.array([e.latency_s for e in _events(_faults(latency={"mean_s": 0.2, "jitter_s": 0.05}), 40_000)])
    assert lat.mean() == pytest.approx(0.2, abs=0.001)      # se 0.05 / 200 = 0.00025
    assert lat.std() == pytest.approx(0.05, abs=0.001)
    # truncated at 0: the truncated normal's moments (scipy.stats.truncnorm(-0.4, inf, 0.02, 0.05))
    lat = np.array([e.latency_s for e in _events(_faults(latency={"mean_s": 0.02, "jitter_s": 0.05}), 40_000)])
    assert lat.min() >= 0.0
    assert lat.mean() == pytest.approx(0.048094, abs=0.001)
    assert lat.std() == pytest.approx(0.033894, abs=0.001)
    lat = np.array([e.latency_s for e in _events(_faults(latency={"mean_s": 0.2, "jitter_s": 0.05,
                                                                  "distribution": "uniform"}), 40_000)])
    assert lat.std() == pytest.approx(0.05, abs=0.001)
    assert lat.min() >= 0.2 - math.sqrt(3) * 0.05 and lat.max() <= 0.2 + math.sqrt(3) * 0.05


def test_latency_spikes_add_their_delay_at_their_probability():
    ev = _events(_faults(spike={"probability": 0.02, "extra_s": 0.5}), 50_000)
    spiked = [e for e in ev if e.spiked]
    assert len(spiked) / len(ev) == pytest.approx(0.02, abs=0.0025)
    assert all(e.latency_s == pytest.approx(0.53) for e in spiked)          # the fixed 30 ms + 0.5 s
    assert all(e.latency_s == pytest.approx(0.03) for e in ev if not e.spiked)


def test_false_detections_occur_at_their_rate_with_their_kinds_and_displacements():
    ev = [e.false for e in _events(_faults(false_detection={"probability": 0.01, "wrong_id_fraction": 0.3,
                                                            "displacement_m": [1.0, 5.0]}), 100_000)]
    ev = [f for f in ev if f is not None]
    assert len(ev) == pytest.approx(1000, abs=130)          # Binomial(100k, 0.01): std 31
    assert np.mean([f.kind == "wrong-id" for f in ev]) == pytest.approx(0.3, abs=0.06)
    r = np.array([np.linalg.norm(f.displacement_W) for f in ev])
    assert r.min() >= 1.0 and r.max() <= 5.0 and r.mean() == pytest.approx(3.0, abs=0.15)
    assert all(f.displacement_W[2] == 0.0 for f in ev)


def test_a_discrete_gust_has_the_one_minus_cosine_shape():
    g = DiscreteGusts(GustConfig(enabled=True, start_s=(2.0,), amplitude_mps=5.0, duration_s=2.0,
                                 azimuth_deg=90.0), np.random.default_rng(0))
    assert len(g.gusts) == 1
    for tau in np.linspace(0.0, 2.0, 21):
        want = 2.5 * (1.0 - math.cos(math.pi * tau))        # A/2 (1 - cos(2 pi tau / T)), T = 2 s
        np.testing.assert_allclose(g.velocity_W(2.0 + tau), [0.0, want, 0.0], atol=1e-12)
    assert np.linalg.norm(g.velocity_W(3.0)) == pytest.approx(5.0)          # the peak at T/2
    assert np.all(g.velocity_W(1.999) == 0.0) and np.all(g.velocity_W(4.001) == 0.0)
    assert one_minus_cosine(0.5, 2.0, 5.0) == pytest.approx(2.5)
    # random times in the window, random directions, always horizontal by default
    g = DiscreteGusts(GustConfig(enabled=True, count=50, window_s=(3.0, 10.0)), np.random.default_rng(0))
    assert all(3.0 <= x.t0 <= 10.0 for x in g.gusts) and all(abs(x.direction_W[2]) < 1e-15 for x in g.gusts)


def _drift_run(cfg: GnssOutageConfig, seed: int, t_end: float, dt: float = 0.005):
    o = OutageDrift(cfg, np.random.default_rng(seed))
    out = []
    for k in range(int(round(t_end / dt)) + 1):
        o.advance(k * dt)
        out.append((k * dt, o.e_p.copy(), o.sigma.copy(), o.in_outage))
    return out


def test_a_gnss_outage_drift_grows_as_its_reported_sigma_and_recovers():
    cfg = GnssOutageConfig(enabled=True, start_s=(1.0,), duration_s=5.0, accel_sigma_mps2=(0.05, 0.05, 0.02),
                           vel_random_walk=0.002, recover_tau_s=1.0)
    # the reported sigma at the outage's end: sqrt(sigma_b^2 s^4 / 4 + q^2 s^3 / 3), s = 5 s
    want = np.sqrt(np.array([0.05, 0.05, 0.02]) ** 2 * 5.0 ** 4 / 4 + 0.002 ** 2 * 5.0 ** 3 / 3)
    errs = []
    for seed in range(300):
        run = _drift_run(cfg, seed, 14.0, dt=0.01)
        at_end = next(r for r in run if r[0] >= 6.0 - 1e-9)   # first tick with fixes back
        before = [r for r in run if r[0] < 1.0]
        assert all(np.all(r[1] == 0.0) and np.all(r[2] == 0.0) for r in before)
        np.testing.assert_allclose(at_end[2], want, rtol=1e-3)
        errs.append(at_end[1] / want)
        last = run[-1]      # 8 s = 8 tau after: (1 + 8) e^-8 = 0.003 of the error, 8 e^-8 of its rate
        assert np.all(np.abs(last[1]) <= 0.02 * want)
        assert np.all(last[2] <= 0.004 * want)
    z = np.array(errs)
    assert np.std(z, axis=0) == pytest.approx([1.0, 1.0, 1.0], abs=0.15)   # 300 draws: se of a std 0.04
    assert np.abs(np.mean(z, axis=0)).max() < 0.25


# ------------------------------------------------------------------ the injector


def _frame(t, fd):
    return CameraFrame(t, fd, None, None)


def test_a_frozen_frame_repeats_the_previous_detections_under_the_new_stamp():
    cfg = from_dict(LandConfig, {"camera_mode": "geometric", "navigation": {"preset": "perfect"},
                                 "geometric": {"dropout": 0.0},
                                 "faults": {"freeze": {"enabled": True, "probability": 1.0}}})
    loop = ClosedLoop(cfg)
    inj = FaultInjector(cfg.faults, 0.03, pad_design(cfg.scenario.tag), cfg.camera,
                        {"freeze": np.random.default_rng(0)})
    frames = []
    for k in range(4):
        frames.append(loop.sense(loop.t))
        for _ in range(10):
            loop.tick()
    first, *_ = (inj.deliver(f, loop.world) for f in frames[:1])
    assert first[0] is frames[0] and not first[2].frozen     # nothing to repeat yet
    for f in frames[1:]:
        out, t_arr, tag = inj.deliver(f, loop.world)
        assert tag.frozen and out.t == f.t and t_arr == pytest.approx(f.t + 0.03)
        assert out.detections is frames[0].detections          # the first image's detections, stale
        assert out.detections.chosen is not None and f.detections.chosen is not None
        assert out.detections.chosen is not f.detections.chosen
        assert not np.array_equal(out.detections.chosen.corners_px, f.detections.chosen.corners_px)
    assert inj.counts()["frames_frozen"] == 3


# ------------------------------------------------------------------ flights


def _flight(faults: dict, seed: int = 0, max_time_s: float = 40.0, speed: float = 5.0, **over) -> tuple:
    cfg = load_scenario("fast-geometric")
    cfg = dataclasses.replace(cfg, seed=seed, max_time_s=max_time_s,
                              faults=from_dict(FaultConfig, faults))
    cfg = replace_path(cfg, "scenario.platform.motion.speed", speed)
    for k, v in over.items():
        cfg = replace_path(cfg, k.replace("__", "."), v)
    loop = ClosedLoop(cfg)
    res = loop.run()
    return cfg, res, landing_metrics(cfg, res, loop.camera.label)


_ALL = {"drop": {"enabled": True}, "latency": {"enabled": True}, "spike": {"enabled": True},
        "false_detection": {"enabled": True}, "gnss_outage": {"enabled": True}, "gust": {"enabled": True},
        "freeze": {"enabled": True}}


def _key(res):
    """The rows (repr: NaN equals NaN) and the frame logs but for the detector's wall time."""
    return ([repr(tuple(r.as_dict().values())) for r in res.rows],
            [{k: v for k, v in f.to_json().items() if k != "detect_ms"} for f in res.frames])


def test_faults_off_fly_the_same_flight_bit_for_bit():
    # every table present with other numbers but disabled: not one bit changes
    off = {k: {"enabled": False} for k in _ALL} | {"drop": {"enabled": False, "probability": 0.5}}
    _, a, ma = _flight({}, max_time_s=4.0)
    _, b, mb = _flight(off, max_time_s=4.0)
    ra, fa = _key(a)
    rb, fb = _key(b)
    assert len(ra) == 200 and ra == rb and fa == fb
    assert ma["faults"] == [] and ma["frames_dropped"] == 0 and ma["latency_mean_s"] == pytest.approx(0.03, abs=1e-9)


def test_the_same_seed_with_every_fault_on_flies_the_same_flight_twice():
    _, a, ma = _flight(_ALL, seed=3, max_time_s=8.0, ekf__delay_buffer_s=1.0)
    _, b, mb = _flight(_ALL, seed=3, max_time_s=8.0, ekf__delay_buffer_s=1.0)
    assert _key(a) == _key(b)
    assert ma["faults"] == ["drop", "latency", "spike", "false_detection", "gnss_outage", "gust", "freeze"]
    assert {k: v for k, v in ma.items() if "wall" not in k and "real_time" not in k and "_ms_" not in k} == \
        {k: v for k, v in mb.items() if "wall" not in k and "real_time" not in k and "_ms_" not in k}
    _, c, _ = _flight(_ALL, seed=4, max_time_s=8.0, ekf__delay_buffer_s=1.0)
    assert _key(c) != _key(a)
    assert ma["frames_dropped"] > 0 and len(a.faults["gnss_outages"]) == 1 and len(a.faults["gusts"]) == 1


def test_a_gust_changes_nothing_before_it_starts():
    _, a, _ = _flight({}, max_time_s=5.0)
    _, b, m = _flight({"gust": {"enabled": True, "start_s": [3.0], "amplitude_mps": 5.0, "azimuth_deg": 90.0}},
                      max_time_s=5.0)
    ra, rb = _key(a)[0], _key(b)[0]
    n = sum(1 for r in a.rows if r.t <= 3.0)
    assert ra[:n] == rb[:n] and ra[n + 2:] != rb[n + 2:]
    # a 5 m/s gust towards +y pushes the quadrotor to +y relative to the gust-free flight
    i = next(k for k, r in enumerate(a.rows) if r.t >= 4.0)
    assert b.rows[i].y - a.rows[i].y > 0.05
    assert m["gusts"] == 1 and m["gust_peak_mps"] == 5.0


def test_jittered_and_spiked_measurements_are_applied_at_their_capture_time():
    faults = {"latency": {"enabled": True, "mean_s": 0.2, "jitter_s": 0.05},
              "spike": {"enabled": True, "probability": 0.1, "extra_s": 0.5}}
    _, res, m = _flight(faults, max_time_s=8.0, ekf__delay_buffer_s=1.0)
    arrived = [f for f in res.frames if f.arrived and f.detected]
    spiked = [f for f in arrived if f.latency_spike]
    assert len(spiked) >= 5 and all(0.5 <= f.latency_s <= 0.9 for f in spiked)
    assert m["arrivals_out_of_order"] > 0                     # spikes overtaken by later frames
    # every spiked one (0.5-0.9 s late) is applied, none is too old for the 1 s buffer (a
    # measurement can still be too old when it predates the EKF's (re)initialisation)
    assert sum(f.ekf_status == "updated" for f in spiked) >= 5
    assert not any(f.ekf_status == "too_old" for f in spiked)
    assert m["latency_mean_s"] == pytest.approx(0.2 + 0.1 * 0.5, abs=0.04)
    # the default 0.5 s buffer is too short for 0.7 s: those are counted, not applied
    _, res, m = _flight(faults, max_time_s=8.0)
    assert sum(f.ekf_status == "too_old" for f in res.frames if f.latency_spike) >= 5
    assert m["measurements_too_old"] == sum(1 for f in res.frames if f.ekf_status == "too_old")
    # fifo keeps the arrivals in capture order
    _, res, m = _flight({**faults, "latency": {**faults["latency"], "fifo": True}}, max_time_s=4.0,
                        ekf__delay_buffer_s=2.0)
    assert m["arrivals_out_of_order"] == 0


def test_a_latency_without_jitter_flies_as_the_fixed_latency():
    _, a, _ = _flight({}, max_time_s=4.0, latency_s=0.2)
    _, b, m = _flight({"latency": {"enabled": True, "mean_s": 0.2, "jitter_s": 0.0}}, max_time_s=4.0)
    assert _key(a) == _key(b) and m["latency_std_s"] < 1e-9


def test_dropped_frames_are_logged_and_counted():
    _, res, m = _flight({"drop": {"enabled": True, "probability": 0.2, "burst_start_probability": 0.0}},
                        max_time_s=8.0)
    dropped = [f for f in res.frames if f.dropped]
    assert m["frames_dropped"] == len(dropped) and not any(f.arrived or f.detected for f in dropped)
    assert len(dropped) / m["camera_frames"] == pytest.approx(0.2, abs=0.08)   # 160 frames: se 0.03
    assert all(f.to_json()["dropped"] for f in dropped)


def test_gross_false_detections_are_injected_at_their_rate_and_gated_by_the_ekf():
    faults = {"false_detection": {"enabled": True, "probability": 0.1, "wrong_id_fraction": 0.0,
                                  "displacement_m": [2.0, 5.0]}}
    _, res, m = _flight(faults, max_time_s=12.0, navigation__preset="perfect")
    false = [f for f in res.frames if f.false_detection == "displaced"]
    n = m["camera_frames"]
    assert m["false_detections_injected"] == len(false)
    assert len(false) / n == pytest.approx(0.1, abs=0.05)      # ~200 frames: se 0.02
    for f in false:                                             # the measured tag is 2-5 m from the true one
        d = math.dist(f.z_W, f.true_W)
        assert 1.9 <= d <= 5.1
    assert m["false_detections_accepted"] == 0                  # every one after the start is gated
    assert m["false_detections_gated"] + m["false_detections_unused"] == len(false)
    assert m["false_detections_gated"] >= len(false) - 2        # (one before the EKF starts is kept pending)
    assert m["landed"], m["reason"]


def test_false_ids_off_the_pad_are_ignored():
    faults = {"false_detection": {"enabled": True, "probability": 0.2, "wrong_id_fraction": 1.0}}
    _, res, m = _flight(faults, max_time_s=5.0)
    false = [f for f in res.frames if f.false_detection == "wrong-id"]
    assert len(false) >= 5 and not any(f.detected for f in false)    # the pad has one tag: id 0 only
    assert m["false_detections_unused"] == len(false) and m["false_detections_accepted"] == 0


def test_a_gnss_outage_grows_the_navigation_error_and_sigma_and_they_recover():
    out = {"gnss_outage": {"enabled": True, "start_s": [1.0], "duration_s": 4.0, "accel_sigma_mps2": [0.3, 0.3, 0.1],
                           "recover_tau_s": 0.5}}
    _, res, m = _flight(out, seed=1, max_time_s=9.0, navigation__preset="perfect")
    rows = res.rows
    err = np.array([math.dist((r.nav_x, r.nav_y, r.nav_z), (r.x, r.y, r.z)) for r in rows])
    sig = np.array([r.nav_sigma_x for r in rows])
    t = np.array([r.t for r in rows])
    ok = np.array([r.gnss_ok for r in rows])
    assert np.all(ok[(t >= 1.0 + 0.01) & (t < 5.0 - 0.01)] == 0)
    assert np.all(ok[(t < 1.0 - 0.01) | (t >= 5.0 + 0.01)] == 1)
    assert np.all(err[t < 1.0 - 0.01] == 0.0) and np.all(sig[t < 1.0 - 0.01] == 0.0)   # perfect navigation
    peak = err[(t > 4.5) & (t < 5.0)].max()
    assert peak > 0.3                                            # ~0.3 m/s^2 for 4 s: ~2.4 m 1-sigma
    # the reported sigma at the end of the outage: sqrt(0.3^2 4^4 / 4 + 0.002^2 4^3 / 3) = 2.4 m
    assert sig[(t < 5.0)].max() == pytest.approx(2.4, rel=0.01)
    late = t > 5.0 + 6 * 0.5                                     # (1 + 6) e^-6 = 0.017
    assert err[late].max() < 0.03 * peak and sig[late].max() < 0.03 * 2.4
    assert m["gnss_outages"] == 1 and m["gnss_outage_s"] == pytest.approx(4.0)
    assert m["own_position_error_max_in_outage_m"] == pytest.approx(err[ok == 0].max())


def test_the_faults_scenario_and_campaign_presets_load():
    from alight.eval.campaign import expand, load_campaign

    cfg = load_scenario("faults")
    assert cfg.faults.enabled_names == ("drop", "latency", "spike", "false_detection", "gnss_outage", "gust",
                                        "freeze")
    assert cfg.camera_mode == "rendered" and cfg.scenario.platform.motion.speed == 10.0
    camp, path = load_campaign("faults")
    trials = expand(camp, path)
    assert len(trials) == 2 * 9 * 50
    cells = {t.values: t.config.faults.enabled_names for t in trials}
    assert cells[(("scenario.platform.motion.speed", 6.0), ("fault", "none"))] == ()
    assert cells[(("scenario.platform.motion.speed", 10.0), ("fault", "gust"))] == ("gust",)
    assert len(cells[(("scenario.platform.motion.speed", 6.0), ("fault", "all"))]) == 7
