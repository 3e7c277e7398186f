"""The cooperative platform's acceleration reports (scenes/platform_link.py): timing, loss,
noise and bias against their configured values."""

import math

import numpy as np
import pytest

from alight.config import ConfigError, from_dict
from alight.scenes.platform_link import PlatformLink, PlatformLinkConfig

DT = 0.002   # the loop's physics step


def _run(cfg, rng, seconds, accel=lambda t: 0.0):
    """Step the link every DT; (reports as received, in arrival order, link)."""
    link, got, last = PlatformLink(cfg, rng), [], None
    for k in range(int(round(seconds / DT)) + 1):
        t = k * DT
        if link.due(t):
            link.step(t, accel(t))
        r = link.latest(t)
        if r is not None and r is not last:
            got.append((t, r))
            last = r
    return got, link


def test_reports_arrive_at_their_rate_after_their_latency():
    cfg = PlatformLinkConfig(enabled=True, rate_hz=10.0, latency_s=0.1, loss=0.0, accel_sigma_mps2=0.0,
                             accel_bias_sigma_mps2=0.0)
    got, link = _run(cfg, np.random.default_rng(0), 3.0, accel=lambda t: math.sin(t))
    assert link.sent == 31 and link.lost == 0
    assert [round(r.t_measured, 9) for _, r in got] == [round(0.1 * k, 9) for k in range(len(got))]
    for t_seen, r in got:
        assert r.t_arrival == pytest.approx(r.t_measured + 0.1)
        assert r.t_arrival - 1e-9 <= t_seen < r.t_arrival + DT          # seen on the first step after it arrived
        assert r.accel_mps2 == pytest.approx(math.sin(r.t_measured), abs=1e-12)


def test_noise_bias_and_loss_have_their_configured_statistics():
    """10000 s at 10 Hz: the white noise's std within 3% of 0.2 m/s^2 (its lag-1
    autocorrelation under 0.05), the loss 5% +- 0.5%; the bias (correlation time 60 s) has a
    std within 20% of 0.1 m/s^2 over 100 000 reports (~170 correlation times) and changes
    by far less than the noise between reports."""
    cfg = PlatformLinkConfig(enabled=True, rate_hz=10.0, latency_s=0.0, loss=0.05, accel_sigma_mps2=0.2,
                             accel_bias_sigma_mps2=0.1, accel_bias_tau_s=60.0)
    link = PlatformLink(cfg, np.random.default_rng(1))
    vals, biases = [], []
    for k in range(100_000):
        t = 0.1 * k
        link.step(t, 0.0)
        r = link.latest(t)
        biases.append(link.bias)
        vals.append(r.accel_mps2 if r is not None and r.t_measured == t else math.nan)
    vals, biases = np.array(vals), np.array(biases)
    ok = ~np.isnan(vals)
    assert abs(link.lost / link.sent - 0.05) < 0.005 and link.sent == 100_000
    white = vals[ok] - biases[ok]
    assert abs(np.std(white) / 0.2 - 1.0) < 0.03
    assert abs(np.corrcoef(white[:-1], white[1:])[0, 1]) < 0.05
    assert abs(np.std(biases) / 0.1 - 1.0) < 0.2
    assert np.std(np.diff(biases)) < 0.01


def test_a_stale_report_is_not_used_and_the_config_is_validated():
    cfg = PlatformLinkConfig(enabled=True, rate_hz=1.0, latency_s=0.2, loss=0.0, max_age_s=0.5,
                             accel_sigma_mps2=0.0, accel_bias_sigma_mps2=0.0)
    link = PlatformLink(cfg, np.random.default_rng(2))
    link.step(0.0, 1.5)
    assert link.acceleration(0.1) is None                   # not arrived yet
    assert link.acceleration(0.3) == pytest.approx(1.5)     # arrived, 0.3 s old
    assert link.acceleration(0.6) is None                   # 0.6 s old: stale
    with pytest.raises(ConfigError, match="rate_hz"):
        from_dict(PlatformLinkConfig, {"rate_hz": 0.0})
    with pytest.raises(ConfigError, match="loss"):
        from_dict(PlatformLinkConfig, {"loss": 1.5})
