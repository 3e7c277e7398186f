"""The platform's forward acceleration from the EKF's speed (estimation/acceleration.py)."""

import numpy as np
import pytest

from alight.estimation.acceleration import AccelerationConfig, AlongTrackAcceleration


def test_a_ramp_in_speed_gives_its_slope_and_noise_alone_gives_zero(rng):
    """Speed samples at 20 Hz: a 2.4 m/s^2 ramp with 0.05 m/s noise reads within 0.4 m/s^2
    (the slope's standard error over 0.5 s, 11 samples, is 0.1; measured worst 0.17-0.29
    over 5 seeds); a constant speed with the same noise reads exactly 0 in >= 97% of the
    windows (3 standard errors of a t with 9 degrees of freedom: 98.5%; measured 98.1-99.0)."""
    est = AlongTrackAcceleration()
    t = np.arange(0.0, 3.0, 0.05)
    a = [est.update(tk, 2.0 + 2.4 * tk + rng.normal(0.0, 0.05)) for tk in t]
    assert np.all(np.abs(np.array(a[12:]) - 2.4) < 0.4), a[12:]
    assert est.value == a[-1]
    flat = AlongTrackAcceleration()
    z = [flat.update(tk, 5.0 + rng.normal(0.0, 0.05)) for tk in np.arange(0.0, 50.0, 0.05)]
    assert np.mean(np.array(z[10:]) == 0.0) >= 0.97


def test_window_clamp_reset_and_disabled():
    est = AlongTrackAcceleration(AccelerationConfig(window_s=0.5, min_samples=5, max_abs_mps2=6.0))
    assert [est.update(0.05 * k, 0.0) for k in range(4)] == [0.0] * 4          # too few samples
    a = [est.update(0.05 * k, -20.0 * 0.05 * k) for k in range(4, 30)]        # -20 m/s^2: clamped
    assert a[-1] == pytest.approx(-6.0)
    est.update(10.0, 1.0)                                   # after a gap: too few samples, no stale slope
    assert est.value == 0.0
    est.reset()
    assert est.value == 0.0 and est.update(20.0, 1.0) == 0.0
    off = AlongTrackAcceleration(AccelerationConfig(enabled=False))
    assert [off.update(0.05 * k, 3.0 * 0.05 * k) for k in range(30)][-1] == 0.0
    # Only the last window counts: a ramp that ended 1 s ago no longer shows.
    est2 = AlongTrackAcceleration(AccelerationConfig(significance=0.0))
    for k in range(40):
        est2.update(0.05 * k, 2.0 * 0.05 * k if k < 20 else 2.0)
    assert est2.value == pytest.approx(0.0, abs=1e-9)
