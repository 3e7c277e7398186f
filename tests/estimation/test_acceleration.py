"""The platform's forward acceleration from the EKF's speed (estimation/acceleration.py)."""

import numpy as np
import pytest

from alight.estimation.acceleration import AccelerationConfig, AlongTrackAcceleration, KinematicAcceleration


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


def _ar1(rng, rho: float, sigma: float, n: int) -> np.ndarray:
    e, out = 0.0, []
    for _ in range(n):
        e = rho * e + np.sqrt(1.0 - rho ** 2) * rng.normal(0.0, sigma)
        out.append(e)
    return np.array(out)


def test_correlated_speeds_give_fewer_phantom_slopes_and_ramps_are_still_found(rng):
    """Successive filter speeds are correlated: constant 5 m/s with AR(1) noise (r = 0.8,
    0.05 m/s) at 20 Hz. The independent-sample error passes 23-38 % of the windows as a
    slope, the effective-sample-size error 0.55-0.72 times as many (measured over 40
    seeds; asserted <= 0.8). A 2.4 m/s^2 ramp under the same noise is found in every
    window, within 0.6 m/s^2 (worst over the 40 seeds 0.49)."""
    t = 0.05 * np.arange(1000)
    noise = _ar1(rng, 0.8, 0.05, t.size)
    rates = {}
    for corr in (False, True):
        est = AlongTrackAcceleration(AccelerationConfig(correlated=corr))
        rates[corr] = np.mean(np.array([est.update(tk, 5.0 + ek) for tk, ek in zip(t, noise)])[10:] != 0.0)
    assert rates[True] <= 0.8 * rates[False] and rates[False] > 0.1, rates
    est = AlongTrackAcceleration()
    a = np.array([est.update(tk, 2.0 + 2.4 * tk + ek) for tk, ek in zip(t[:60], noise[:60])])[12:]
    assert np.all(np.abs(a - 2.4) < 0.6), a


# --------------------------------------------------------------------------- kinematic


def _kin(**kw):
    """The constant-acceleration filter itself (order 2, unweighted, as the measured numbers
    below are) unless another order or ``model_weighting`` is asked for; the weighting and
    the constant-jerk filter (the default order since 2026-12-22) have their own tests."""
    from alight.estimation.acceleration import KinematicAcceleration
    kw.setdefault("model_weighting", False)
    kw.setdefault("kinematic_order", 2)
    return KinematicAcceleration(AccelerationConfig(method="kinematic", **kw))


def test_kinematic_filter_follows_a_braking_platform_from_its_positions_without_bias(rng):
    """Positions along a 30 deg heading at 20 Hz, 1 cm noise, braking at 2.0 m/s^2 from
    20 m/s (the default jerk intensity): over t = 2-10 s the acceleration's mean error is
    within 0.1 m/s^2 and its RMS under 0.7, the speed's within 0.03 and 0.13 m/s (the
    constant-acceleration filter has no steady-state bias; measured over 5 seeds: means
    within 0.01 and 0.001, RMS 0.47-0.57 and 0.08-0.10)."""
    est, th = _kin(), np.radians(30.0)
    da, dv = [], []
    for k in range(200):
        t = 0.05 * k
        s = 20.0 * t - 1.0 * t * t
        z = np.array([s * np.cos(th), s * np.sin(th), 0.5]) + rng.normal(0.0, 0.01, 3)
        a = est.add(t, z, th, 0.01 ** 2)
        if t >= 2.0:
            da.append(a + 2.0)
            dv.append(est.speed - (20.0 - 2.0 * t))
    assert abs(np.mean(da)) < 0.1 and np.sqrt(np.mean(np.square(da))) < 0.7
    assert abs(np.mean(dv)) < 0.03 and np.sqrt(np.mean(np.square(dv))) < 0.13


def test_kinematic_filter_reads_no_acceleration_at_constant_speed_on_a_turn(rng):
    """A 30 m circle at 10 m/s, heading from the truth, 1 cm noise: the track coordinate
    follows the arc (summed displacements along the heading), so no phantom acceleration
    from the turning: its mean within 0.05 m/s^2 of 0 (measured within 0.006 over 5
    seeds), the speed's RMS error under 0.13 m/s (measured 0.08-0.10). With a significance
    test of 2 posterior standard deviations it reads exactly 0 in >= 95% of the
    measurements (measured 100%)."""
    for k_sig in (0.0, 2.0):
        est = _kin(kinematic_significance=k_sig)
        acc, speeds = [], []
        for k in range(400):
            t = 0.05 * k
            th = 10.0 / 30.0 * t
            z = np.array([30.0 * np.sin(th), 30.0 * (1.0 - np.cos(th)), 0.5]) + rng.normal(0.0, 0.01, 3)
            a = est.add(t, z, th, 0.01 ** 2)
            if t >= 2.0:
                acc.append(a)
                speeds.append(est.speed - 10.0)
        if k_sig == 0.0:
            assert abs(np.mean(acc)) < 0.05
            assert np.sqrt(np.mean(np.square(speeds))) < 0.13
        else:
            assert np.mean(np.array(acc) == 0.0) >= 0.95


def test_kinematic_filter_ignores_old_and_invalid_input_and_resets():
    est = _kin()
    assert est.speed is None and est.add(0.0, (0.0, 0.0, 0.0), 0.0, 1e-4) == 0.0
    for k in range(1, 40):
        t = 0.05 * k
        est.add(t, (4.0 * t * t, 0.0, 0.0), 0.0, 1e-4)      # a = 8 m/s^2: clamped to 6
    a = est.value
    assert a == pytest.approx(6.0, abs=1e-9)
    assert est.add(1.0, (100.0, 0.0, 0.0), 0.0, 1e-4) == a          # older than the last: ignored
    assert est.add(2.5, (float("nan"), 0.0, 0.0), 0.0, 1e-4) == a   # not finite: ignored
    est.reset()
    assert est.value == 0.0 and est.speed is None
    off = _kin(enabled=False)
    assert [off.add(0.05 * k, (3.0 * (0.05 * k) ** 2, 0.0, 0.0), 0.0, 1e-4) for k in range(40)][-1] == 0.0


def test_the_constant_jerk_filter_follows_a_braking_onset_without_the_constant_acceleration_lag():
    """A braking onset (10 m/s, then a jerk of -3 m/s^3 from t = 5 s; 20 Hz, 1 cm noise),
    20 seeds: 0.8 s into it (true -2.4 m/s^2) the constant-acceleration filter (order 2,
    jerk_psd 10) lags, its mean -1.77 (bench_acceleration.py); the constant-jerk one (order
    3, snap_psd 10) has none, mean -2.40: asserted within 0.2 against a lag of more than
    0.4; on the constant-speed stretch before it (2-5 s) the order-3 filter is also the
    quieter one (RMS 0.3 against 0.55 m/s^2 in the bench's 40 s runs)."""
    a2s, a3s, quiet2, quiet3 = [], [], [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        two = _kin()
        three = KinematicAcceleration(AccelerationConfig(method="kinematic", kinematic_order=3, snap_psd=10.0))
        for i in range(117):
            t = 0.05 * i
            s = 10.0 * t - 0.5 * max(0.0, t - 5.0) ** 3
            z = np.array([s, 0.0, 0.5]) + rng.normal(0.0, 0.01, 3)
            a2, a3 = two.add(t, z, 0.0, 0.01 ** 2), three.add(t, z, 0.0, 0.01 ** 2)
            if 2.0 <= t < 5.0:
                quiet2.append(a2)
                quiet3.append(a3)
        a2s.append(a2)
        a3s.append(a3)
    assert abs(np.mean(a3s) + 2.4) < 0.2, np.mean(a3s)
    assert np.mean(a2s) > -2.4 + 0.4, np.mean(a2s)
    assert np.sqrt(np.mean(np.square(quiet3))) < np.sqrt(np.mean(np.square(quiet2)))


def _track(weighting: bool, a_val: float, t_brake: float, seed: int, noise: float = 0.01, order: int = 2,
           jerk: float | None = None):
    """(t, true a, read a, model probability) at 20 Hz along a 30 deg heading from 10 m/s,
    braking at ``a_val`` from ``t_brake`` on (or, with ``jerk``, at a steady jerk [m/s^3]
    from then: an onset), 1 cm position noise; the filter of ``order``."""
    rng, th = np.random.default_rng(seed), np.radians(30.0)
    est = _kin(model_weighting=weighting, kinematic_order=order)
    out = []
    for k in range(200):
        t = 0.05 * k
        tb = max(0.0, t - t_brake)
        s = 10.0 * t + (0.5 * a_val * tb * tb if jerk is None else jerk * tb ** 3 / 6.0)
        z = np.array([s * np.cos(th), s * np.sin(th), 0.5]) + rng.normal(0.0, 0.01, 3)
        a = est.add(t, z, th, noise ** 2)
        a_true = (a_val if t > t_brake else 0.0) if jerk is None else jerk * tb
        out.append((t, a_true, a, est.model_probability))
    return np.array(out)


def test_model_weighting_quiets_the_phantom_acceleration_at_constant_speed_and_keeps_a_braking():
    """The constant-acceleration filter reads its posterior noise (~0.5 m/s^2 RMS at a
    constant 10 m/s, 1 cm noise, 20 Hz) as an acceleration, and a blind final descent holds
    it for up to 2 s. Weighed by the probability that the platform accelerates at all
    (against a constant-speed model on the same measurements): RMS under 0.15 m/s^2
    (measured 0.05-0.07 over seeds 0-4, against 0.47-0.57 unweighted, asserted > 0.35), the
    probability under 0.5 throughout (measured at most 0.27). A braking at 2 m/s^2 from
    t = 4 s: from 1.5 s into it the read acceleration's mean error within 0.1 m/s^2 of the
    unweighted filter's (measured +0.01..+0.03 against -0.01..+0.01), the probability over
    0.6 (measured at least 0.73)."""
    for seed in range(5):
        flat = {w: _track(w, 0.0, 1e9, seed) for w in (False, True)}
        rms = {w: float(np.sqrt(np.mean(o[o[:, 0] >= 2.0, 2] ** 2))) for w, o in flat.items()}
        assert rms[True] < 0.15 and rms[False] > 0.35, (seed, rms)
        assert flat[True][flat[True][:, 0] >= 2.0, 3].max() < 0.5
        assert np.all(flat[False][:, 3] == 1.0)
        late = {w: o[o[:, 0] >= 5.5] for w, o in ((w, _track(w, -2.0, 4.0, seed)) for w in (False, True))}
        err = {w: float(np.mean(o[:, 2] - o[:, 1])) for w, o in late.items()}
        assert abs(err[True] - err[False]) < 0.1 and abs(err[True]) < 0.1, (seed, err)
        assert late[True][:, 3].min() > 0.6


def test_model_probability_drifts_to_even_odds_without_evidence_and_resets():
    """Equal likelihoods: the two-state Markov chain alone relaxes the probability towards
    0.5 at twice the switch rate (exact: 0.5 + (mu0 - 0.5) exp(-2 rate t))."""
    est = _kin(model_weighting=True, model_switch_rate_hz=0.4)
    est.model_probability = 0.9
    est._weigh(1.0, -3.0, -3.0)
    assert est.model_probability == pytest.approx(0.5 + 0.4 * np.exp(-0.8), rel=1e-12)
    est._weigh(0.05, 0.0, -50.0)                 # overwhelming evidence for accelerating
    assert est.model_probability == pytest.approx(1.0, abs=1e-12)
    est.reset()
    assert est.model_probability == 0.5 and _kin().model_probability == 1.0


def test_the_default_filter_is_the_weighted_constant_jerk_one_quiet_at_constant_speed_and_early_on_an_onset():
    """The loop's default (order 3, snap_psd 10, weighted): at a constant 10 m/s its
    acceleration's RMS under 0.15 m/s^2 (measured 0.054-0.064 over seeds 0-4; unweighted
    0.25-0.33) and the probability under 0.5 (measured at most 0.29); on a steady 2 m/s^2
    braking from t = 4 s, from 1.5 s in, the mean error within 0.1 (measured +0.006..+0.053);
    0.8 s into a braking onset (jerk -3 m/s^3, truth -2.4 m/s^2) its mean over the seeds within
    0.6 of the truth (measured -1.96) and 0.3 ahead of the unweighted order-2 filter's
    (measured -1.29 here: these 5 seeds along a 30 deg heading; the 20 seeds of the bench and
    the test above, along x, give -1.77; weighted order 2, the default before, -1.73 there)."""
    assert AccelerationConfig().kinematic_order == 3 and AccelerationConfig().model_weighting
    onset3, onset2 = [], []
    for seed in range(5):
        flat = _track(True, 0.0, 1e9, seed, order=3)
        assert float(np.sqrt(np.mean(flat[flat[:, 0] >= 2.0, 2] ** 2))) < 0.15
        assert flat[flat[:, 0] >= 2.0, 3].max() < 0.5
        late = _track(True, -2.0, 4.0, seed, order=3)
        late = late[late[:, 0] >= 5.5]
        assert abs(float(np.mean(late[:, 2] - late[:, 1]))) < 0.1, seed
        for order, weighted, into in ((3, True, onset3), (2, False, onset2)):
            o = _track(weighted, 0.0, 5.0, seed, order=order, jerk=-3.0)
            into.append(float(o[np.argmin(np.abs(o[:, 0] - 5.8)), 2]))
    assert abs(np.mean(onset3) + 2.4) < 0.6 and np.mean(onset3) < np.mean(onset2) - 0.3, (onset3, onset2)
