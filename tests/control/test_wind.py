"""The autopilot's wind estimate (control.wind) against the plant's true wind."""

import math

import numpy as np
import pytest

from alight.control.command import AttitudeCommand
from alight.control.pid import PositionControllerConfig
from alight.control.wind import WindEstimateConfig, WindEstimator
from alight.scenes import plant as P
from alight.scenes.turbulence import DrydenConfig, DrydenTurbulence

PC = PositionControllerConfig()
DT = 0.01


def _fly(wind, seconds, v_W=(10.0, 0.0, 0.0), seed=0, later=None, walk=None, dryden=False, drag=None):
    """The M100 plant trimmed at ``v_W`` in ``wind`` (3,), its trim command held; the filter
    (its random walk ``walk``; None: the default) fed the velocity with the navigation's 0.1
    m/s white noise. ``later``: (t, wind) a change of the true wind at t; ``dryden``: light
    Dryden turbulence on top (seeded from ``seed``); ``drag``: the filter's (linear, quadratic)
    drag model (None: the controller's identified one). Returns the estimates and the true winds
    (n, 3) each, one per 10 ms step (the wind that acts over the step the estimate precedes)."""
    rng = np.random.default_rng(seed)
    cfg = P.PlantConfig()
    q = P.trim([0.0, 0.0, 10.0], v_W, 0.0, cfg, wind)
    cmd = AttitudeCommand(float(q.rpy[0]), float(q.rpy[1]), q.thrust, yaw=0.0)
    est = WindEstimator(WindEstimateConfig() if walk is None else WindEstimateConfig(wind_walk=walk),
                        *((PC.drag_xy, PC.drag_quad_xy) if drag is None else drag))
    turb = DrydenTurbulence(DrydenConfig(enabled=True), wind, np.random.default_rng(seed + 100)) if dryden else None
    out, true, w = [], [], np.asarray(wind, dtype=float)
    for k in range(int(round(seconds / DT))):
        base = np.asarray(wind if later is None or k * DT < later[0] else later[1], dtype=float)
        w = base if turb is None else base + turb.advance(DT, float(np.linalg.norm(q.v_W - w)))
        out.append(est.update(DT, q.v_W + rng.normal(0.0, 0.1, 3), q.R_WB, cmd.thrust))
        true.append(w)
        q = P.step(q, cmd, DT, cfg, w)
    return np.array(out), np.array(true)


@pytest.mark.parametrize("wind", [(0.0, 0.0, 0.0), (-5.0, 0.0, 0.0), (5.0, 0.0, 0.0), (0.0, 5.0, 0.0),
                                  (-8.0, 0.0, 0.0)])
def test_steady_flight_gives_the_wind_within_the_drag_models_mismatch(wind):
    # the filter's model is the controller's world-frame drag fit, the plant's drag is
    # body-frame: they differ by up to 0.6 deg of tilt, ~0.4 m/s of wind at 10 m/s (measured
    # 0.36 m/s in a 5 m/s headwind, 0.66 in 8 m/s); the noise averages to a few cm/s over
    # 2 s; the random walk that follows gusts (the default 3.0) lets it in at 0.33-0.44 m/s
    # std (the walk 0.5: < 0.15)
    est, _ = _fly(wind, 5.0)
    last = est[-200:, :2]
    np.testing.assert_allclose(last.mean(axis=0), wind[:2], atol=0.4 + 0.05 * math.hypot(*wind[:2]))
    assert np.all(last.std(axis=0) < 0.5)
    assert np.all(est[:, 2] == 0.0)   # no vertical wind estimated


def test_a_wind_that_sets_in_is_followed_within_seconds():
    # a 5 m/s headwind from t = 2 s under a held command (the vehicle slows from 10 to 5.6 m/s)
    # (measured: -4.6 m/s 0.5 s after it, the last 2 s -5.03 +- 0.37)
    est, _ = _fly((0.0, 0.0, 0.0), 8.0, later=(2.0, (-5.0, 0.0, 0.0)))
    assert np.all(np.abs(est[100:200, 0]) < 1.2)  # before it: still air, within the noise
    assert -5.8 < est[250, 0] < -3.5              # 0.5 s after: most of it
    assert est[600:, 0].mean() == pytest.approx(-5.0, abs=0.5)


def _turbulent_rmse(walk, mean_W, seed, seconds=15.0):
    """[m/s] RMS error of the filter (random walk ``walk``) against the TRUE wind: the mean
    ``mean_W`` plus light Dryden turbulence, the plant trimmed at 10 m/s with its command
    held, after a 5 s settle."""
    est, true = _fly(mean_W, seconds, seed=seed, walk=walk, dryden=True)
    err = (est - true)[int(round(5.0 / DT)) + 1:, :2]
    return float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))


@pytest.mark.parametrize("mean_W", [(-5.0, 0.0, 0.0), (0.0, 5.0, 0.0)])
def test_the_default_random_walk_follows_dryden_gusts_better_than_a_slow_or_a_fast_one(mean_W):
    # walks 0.5 (the mean only; the default before 2026-12-24) / 3.0 (the default) / 8 (the
    # velocity noise let in), seeds 0-1, 15 s: RMS 1.62 / 1.09 / 1.45 m/s in the headwind, 1.41
    # / 0.96 / 1.38 in the crosswind (seeds 0-5, 20 s, bench/RESULTS.md: 1.51 / 1.08 / 1.47 and
    # 1.33 / 0.93 / 1.41; 2 and 4 within 0.05 of 3.0)
    default = WindEstimateConfig().wind_walk
    rmse = {walk: np.mean([_turbulent_rmse(walk, mean_W, s) for s in (0, 1)]) for walk in (0.5, default, 8.0)}
    assert rmse[default] < 1.2
    assert rmse[default] < 0.8 * rmse[0.5]
    assert rmse[default] < 0.85 * rmse[8.0]


def test_bad_steps_are_refused_and_the_estimate_is_bounded():
    est = WindEstimator(WindEstimateConfig(enabled=True, max_wind_mps=3.0), PC.drag_xy, PC.drag_quad_xy)
    assert np.all(est.wind_W == 0.0) and est.wind_sigma == math.inf
    R = np.eye(3)
    est.update(DT, [10.0, 0.0, 0.0], R, 9.81)
    with pytest.raises(ValueError, match="dt must be > 0"):
        est.update(0.0, [10.0, 0.0, 0.0], R, 9.81)
    for _ in range(300):   # level, 10 m/s held without the thrust that holds it: "a strong tailwind"
        w = est.update(DT, [10.0, 0.0, 0.0], R, 9.81)
    assert math.hypot(w[0], w[1]) == pytest.approx(3.0, rel=1e-9)   # clipped to max_wind_mps


def test_in_still_air_at_speed_the_estimate_reads_no_wind_and_the_tilt_only_fit_a_headwind():
    # 20 m/s level in still air on the trim's thrust (1.27 g: the plant's body-z drag at 31
    # deg pushes down): the controller's drag, fitted to the thrust vector, predicts the
    # horizontal force the thrust gives, so the filter reads no wind (mean over the last 5 s
    # within 0.3 m/s); the fit of the tilt alone (0.117 + 0.009 |v|, before 2026-12-24)
    # misses 0.5 m/s^2 of it and reads a headwind of ~1.1 m/s (the planner then budgeted
    # 21 m/s of air and most landing plans at 20 m/s were infeasible)
    est, true = _fly(np.zeros(3), 10.0, v_W=(20.0, 0.0, 0.0))
    assert np.all(true == 0.0)
    assert np.linalg.norm(est[-500:, :2].mean(axis=0)) < 0.3
    old, _ = _fly(np.zeros(3), 10.0, v_W=(20.0, 0.0, 0.0), drag=(0.117, 0.009))
    assert -1.5 < old[-500:, 0].mean() < -0.8
