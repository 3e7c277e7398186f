"""Dryden turbulence (scenes/turbulence.py) against the handbook's numbers and Dryden's
autocorrelations; the wind without it is unchanged."""

import math

import numpy as np
import pytest

from alight.config import ConfigError
from alight.scenes.plant import Wind, WindConfig
from alight.scenes.turbulence import DrydenConfig, DrydenTurbulence, dryden_parameters


def test_low_altitude_scales_and_intensities_by_hand():
    # h = 50 ft (15.24 m), light: W20 = 15 kt = 7.7167 m/s; sigma_w = 0.77167 m/s;
    # k = 0.177 + 0.000823 * 50 = 0.21815; k^0.4 = 0.54381, k^1.2 = 0.16082
    p = dryden_parameters(DrydenConfig(altitude_m=15.24))
    assert p["sigma_w"] == pytest.approx(0.77167, rel=1e-4)
    assert p["sigma_u"] == p["sigma_v"] == pytest.approx(0.77167 / 0.54381, rel=1e-3)
    assert p["L_w"] == pytest.approx(15.24, rel=1e-9)
    assert p["L_u"] == p["L_v"] == pytest.approx(50 / 0.16082 * 0.3048, rel=1e-3)
    # below 10 ft the formulas are taken at 10 ft; severe triples light's intensity
    assert dryden_parameters(DrydenConfig(altitude_m=1.0))["L_w"] == pytest.approx(3.048)
    sev = dryden_parameters(DrydenConfig(altitude_m=15.24, intensity="severe"))
    assert sev["sigma_w"] == pytest.approx(3 * p["sigma_w"])


def _ensemble(n: int, steps: int, dt: float, V: float, cfg: DrydenConfig, mean_W=(0.0, 0.0, 0.0)):
    """Turbulence of ``n`` independent seeds at steps 0..steps: array (steps + 1, n, 3)."""
    out = np.empty((steps + 1, n, 3))
    for j in range(n):
        d = DrydenTurbulence(cfg, mean_W, np.random.default_rng(1000 + j))
        for k in range(steps + 1):
            out[k, j] = d.advance(dt, V)
    return out


def test_variance_and_dryden_autocorrelations():
    """Ensemble over 3000 seeds, airspeed 5 m/s, light turbulence at 5 m: the stationary
    std and the autocorrelation at lags 0.5 and 2 s against Dryden's longitudinal
    e^{-xi/L} and transverse (1 - xi / 2L) e^{-xi/L}, xi = V tau. Statistical tolerance:
    3000 samples give a correlation's standard error of about 0.02, a std's 1.3%."""
    cfg = DrydenConfig(altitude_m=5.0)
    p = dryden_parameters(cfg)
    V, dt = 5.0, 0.05
    x = _ensemble(3000, 40, dt, V, cfg)
    for i, a in enumerate("uvw"):
        assert x[0, :, i].std() == pytest.approx(p[f"sigma_{a}"], rel=0.05)
        assert x[-1, :, i].std() == pytest.approx(p[f"sigma_{a}"], rel=0.05)
        L = p[f"L_{a}"]
        for k in (10, 40):
            xi = V * k * dt
            expected = math.exp(-xi / L) if a == "u" else (1 - xi / (2 * L)) * math.exp(-xi / L)
            r = np.corrcoef(x[0, :, i], x[k, :, i])[0, 1]
            assert r == pytest.approx(expected, abs=0.06), (a, k, r, expected)


def test_axes_follow_the_mean_wind_and_the_draws_are_seeded():
    cfg = DrydenConfig(altitude_m=5.0, intensity="moderate")
    # wind towards the north: u (the larger horizontal intensity... here equal) lies on W's y axis,
    # w stays vertical; the same seed gives the same series
    a = DrydenTurbulence(cfg, (0.0, 4.0, 0.0), np.random.default_rng(7))
    assert np.allclose(a.R_WT[:, 0], [0.0, 1.0, 0.0]) and np.allclose(a.R_WT[:, 2], [0.0, 0.0, 1.0])
    b = DrydenTurbulence(cfg, (0.0, 4.0, 0.0), np.random.default_rng(7))
    sa = [a.advance(0.005, 3.0) for _ in range(50)]
    sb = [b.advance(0.005, 3.0) for _ in range(50)]
    assert np.array_equal(sa, sb)


def test_the_wind_without_dryden_is_unchanged_and_with_it_has_its_own_stream():
    base = WindConfig(mean_W=(2.0, 0.0, 0.0), gust_sigma=(0.5, 0.5, 0.2))
    w0 = Wind(base, np.random.default_rng(3))
    w1 = Wind(WindConfig(mean_W=(2.0, 0.0, 0.0), gust_sigma=(0.5, 0.5, 0.2), dryden=DrydenConfig(enabled=True)),
              np.random.default_rng(3))
    v = np.array([5.0, 0.0, 0.0])
    for _ in range(100):
        a, b = w0.advance(0.005, v), w1.advance(0.005, v)
    assert np.allclose(w0.gust_W, w1.gust_W)   # the gusts drew the same numbers
    assert np.allclose(b - a, w1.turbulence_W) and np.linalg.norm(w1.turbulence_W) > 0
    assert w0.dryden is None and np.array_equal(w0.turbulence_W, np.zeros(3))


def test_bad_values_name_the_key():
    with pytest.raises(ConfigError, match="intensity"):
        DrydenConfig(intensity="gale")
    with pytest.raises(ConfigError, match="altitude_m"):
        DrydenConfig(altitude_m=0.0)
