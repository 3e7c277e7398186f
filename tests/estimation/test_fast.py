"""Compiled EKF (estimation.fast) against the pure-numpy reference (estimation.ekf).

Tolerance: 1e-12 relative, measured against the largest entry of the array compared
(``atol = 1e-12 * max|ref|``): the compiled kernels sum in another order than numpy's
matmul, so entries near zero differ by rounding of the large ones.
"""

import math
import warnings

import numpy as np
import pytest

from alight.config import ConfigError, from_dict
from alight.estimation import ekf as E
from alight.estimation import fast
from alight.estimation.ekf import EKFConfig, TargetEKF, ekf_predict, ekf_update, process_noise_Q

H200 = 1.0 / 200.0
RTOL = 1e-12


def close(a, b, rtol=RTOL):
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * max(1.0, float(np.abs(b).max())) * 1.0)


def close_rel(a, b, rtol=RTOL):
    """Relative to the array's own scale (for covariances far below 1)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * float(np.abs(b).max()))


def random_state(rng, omega=None):
    x = np.array([*rng.uniform(-50, 50, 3), rng.uniform(-math.pi, math.pi), rng.uniform(-15, 15),
                  rng.uniform(-1.5, 1.5), rng.uniform(-1, 1)])
    if omega is not None:
        x[5] = omega
    return x


def random_spd(rng, n=7, scale=1.0):
    A = rng.normal(size=(n, n))
    return (A @ A.T + n * np.eye(n) * 0.1) * scale


def circle(t, v=10.0, r=20.0):
    w = v / r
    return np.array([r * math.sin(w * t), r * (1.0 - math.cos(w * t)), 0.0])


# ----------------------------------------------------------------------------- kernels


@pytest.mark.parametrize("omega", [0.0, 1e-12, 1e-9, -3e-4, 0.5, -2.0, 19.0])
@pytest.mark.parametrize("dt", [0.0, 0.005, 0.05, 0.3, 0.7])
def test_predict_equals_numpy(rng, omega, dt):
    for _ in range(5):
        x, P = random_state(rng, omega), random_spd(rng, scale=float(rng.choice([1e-4, 1.0, 100.0])))
        q = tuple(rng.uniform(0.0, 2.0, 3))
        xr, Pr = ekf_predict(x, P, dt, q)
        xf, Pf = fast.predict(x, P, dt, q)
        close(xf, xr)
        close_rel(Pf, Pr)
    with pytest.raises(ValueError, match="dt"):
        fast.predict(x, P, -0.1, q)


def test_predict_at_the_series_switch(rng):
    """omega dt just below and above 0.1, where the arc terms switch from series to closed form."""
    for eps in (-1e-12, 0.0, 1e-12, -1e-6, 1e-6):
        for dt in (0.005, 0.5):
            x = random_state(rng, omega=0.1 * (1.0 + eps) / dt)
            P = random_spd(rng)
            xr, Pr = ekf_predict(x, P, dt, (0.1, 0.02, 1e-4))
            xf, Pf = fast.predict(x, P, dt, (0.1, 0.02, 1e-4))
            close(xf, xr)
            close_rel(Pf, Pr)


def test_predict_Q_matches_process_noise(rng):
    """With P = 0 the compiled predict returns exactly the closed-form Van Loan Q (to rounding)."""
    for _ in range(10):
        x, dt, q = random_state(rng), float(rng.choice([0.005, 0.05, 0.4])), tuple(rng.uniform(0.01, 2.0, 3))
        _, Pf = fast.predict(x, np.zeros((7, 7)), dt, q)
        close_rel(Pf, process_noise_Q(x, dt, q))


@pytest.mark.parametrize("gate", [None, 16.27])
def test_update_equals_numpy(rng, gate):
    n_gated = 0
    for _ in range(60):
        x, P = random_state(rng), random_spd(rng)
        R = random_spd(rng, 3) * float(rng.choice([1e-4, 1e-2, 1.0]))
        z = x[:3] + rng.normal(0, float(rng.choice([0.1, 3.0, 30.0])), 3)
        xr, Pr, info = ekf_update(x, P, z, R, gate)
        xf, Pf, accepted, nis = fast.update(x, P, z, R, gate)
        assert accepted == info.accepted
        assert nis == pytest.approx(info.nis, rel=RTOL)
        close(xf, xr)
        close_rel(Pf, Pr)
        np.testing.assert_array_equal(Pf, Pf.T)          # symmetrised exactly
        n_gated += not accepted
    assert (n_gated > 0) == (gate is not None)


def test_update_repairs_and_rejects():
    x = np.zeros(7)
    with pytest.raises(ValueError, match="positive definite"):
        fast.update(x, -np.eye(7), np.ones(3), np.eye(3) * 1e-3)
    # the engine's Cholesky check flags a non-positive-definite P and floors its eigenvalues
    s = np.zeros(56)
    P = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1e-9])
    s[7:] = P.ravel()
    assert fast._ensure_spd(s, 0)
    np.linalg.cholesky(s[7:].reshape(7, 7))
    s[7:] = np.eye(7).ravel()
    assert not fast._ensure_spd(s, 0)


# ----------------------------------------------------------------------------- whole filter


def _scenario(f, rng_seed, collect):
    """Drive f at 200 Hz over 14 s of a 10 m/s circle: 20 Hz measurements delivered 0-120 ms
    late (out of order at times), 3 gross outliers, an outage of 1.3 s (lost-target reset),
    an explicit reset, bad inputs, a too-old measurement; records everything observable."""
    rng = np.random.default_rng(rng_seed)
    n = int(round(14.0 / H200))
    delay = {k: (0.0 if k in (10, 20) else float(rng.uniform(0.0, 0.12))) for k in range(10, n + 1, 10)}
    zs = {k: circle(k * H200) + rng.normal(0, 0.05, 3) for k in delay}
    for k in (400, 410, 1500):
        zs[k] = zs[k] + np.array([2.0, -1.0, 0.5])
    outage = set(range(1000, 1261))            # 1.3 s without measurements
    inbox = []
    for k in range(1, n + 1):
        t = k * H200
        if k in zs and k not in outage:
            inbox.append((t + delay[k], t, zs[k]))
        f.predict_to(t)
        if k % 3 == 0 or k in (1500, 1501):
            e = f.estimate()
            collect.append(("est", None if e is None else (e.t, e.x, e.P)))
        for item in sorted((i for i in inbox if i[0] <= t + 1e-12), key=lambda i: i[0]):
            inbox.remove(item)
            r = f.update(item[1], item[2])
            collect.append(("upd", r.status, r.reason, r.t_capture, r.nis))
            ea = f.estimate_at(item[1])
            collect.append(("at", None if ea is None else (ea.t, ea.x, ea.P)))
        if k == 2000:
            f.reset("test reset")
        if k == 2100:
            collect.append(("bad", f.update(t, [np.nan, 0.0, 0.0]).reason, f.update(math.inf, [0.0, 0.0, 0.0]).reason,
                            f.update(t, [0.0, 0.0]).reason, f.update(t, zs[2100], R=-np.eye(3)).reason,
                            f.update(t - 0.9, zs[2100]).status))
        if k == 2400:
            r = f.update(t, zs[2400], R=np.diag([0.04, 0.05, 0.06]) ** 2)   # a non-default R
            collect.append(("upd", r.status, r.reason, r.t_capture, r.nis))
        if k % 500 == 0:
            collect.append(("meta", f.t, f.initialised, f.n_resets, f.last_reset_reason))
    return collect


def _compare(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra[0] == rb[0]
        if ra[0] in ("est", "at"):
            assert (ra[1] is None) == (rb[1] is None), (ra, rb)
            if ra[1] is not None:
                assert ra[1][0] == rb[1][0]
                close(ra[1][1], rb[1][1])
                close_rel(ra[1][2], rb[1][2])
        elif ra[0] == "upd":
            assert ra[1:4] == rb[1:4] or (ra[1] == rb[1] == "gated" and ra[3] == rb[3]), (ra, rb)
            assert (ra[4] is None) == (rb[4] is None)
            if ra[4] is not None:
                assert ra[4] == pytest.approx(rb[4], rel=1e-9)
        else:
            assert ra == rb


def test_whole_run_equals_numpy_backend():
    ref = _scenario(TargetEKF(EKFConfig(backend="numpy")), 3, [])
    got = _scenario(TargetEKF(), 3, [])
    kinds = [r[1] for r in ref if r[0] == "upd"]
    assert {"updated", "gated", "pending", "initialised"} <= set(kinds), set(kinds)
    assert [r[5] for r in ref if r[0] == "bad"] == ["too_old"]
    metas = [r for r in ref if r[0] == "meta"]
    assert metas[-1][3] == 2 and any("lost target" in str(m[4]) for m in metas)
    _compare(got, ref)


def test_ring_grows_when_ticked_fast():
    """predict_to at 2 kHz keeps 1000 rows within the 0.5 s delay buffer: the ring doubles."""
    cfg = EKFConfig()
    f, g = TargetEKF(cfg), TargetEKF(EKFConfig(backend="numpy"))
    rows0 = f._ring.shape[0]
    rng = np.random.default_rng(1)
    for k in range(1, 8001):
        t = k * 5e-4
        for h in (f, g):
            h.predict_to(t)
        if k % 100 == 0:
            z = circle(t - 0.2) + rng.normal(0, 0.05, 3)
            assert f.update(t - 0.2, z).status == g.update(t - 0.2, z).status
    assert f._ring.shape[0] > rows0
    a, b = f.estimate(), g.estimate()
    close(a.x, b.x)
    close_rel(a.P, b.P)


def test_backend_choice_and_fallback(monkeypatch):
    assert type(TargetEKF()) is fast.NumbaTargetEKF
    assert isinstance(TargetEKF(), TargetEKF)
    assert type(TargetEKF(EKFConfig(backend="numpy"))) is TargetEKF
    with pytest.raises(ConfigError, match="backend"):
        from_dict(EKFConfig, {"backend": "cuda"})
    # numba unavailable: numpy, with one warning
    import sys

    monkeypatch.setattr(E, "_NUMBA_CLASS", [])
    monkeypatch.setitem(sys.modules, "alight.estimation.fast", None)
    with pytest.warns(RuntimeWarning, match="numba is unavailable"):
        f = TargetEKF()
    assert type(f) is TargetEKF
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert type(TargetEKF()) is TargetEKF              # warned once


def test_jit_cached_falls_back_to_no_cache(monkeypatch):
    """When numba finds no writable cache location it raises at decoration; we compile uncached."""
    from numba.core import caching

    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [])

    def twice(a):
        return 2.0 * a

    with pytest.raises(RuntimeError, match="no locator"):
        import numba

        numba.njit(cache=True)(twice)
    assert fast.jit_cached(twice)(1.5) == 3.0


def test_numba_predict_to_checks_its_argument():
    f = TargetEKF()
    f.predict_to(1.0)
    with pytest.raises(ValueError, match="before the filter time"):
        f.predict_to(0.5)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="non-finite"):
            f.predict_to(bad)
    assert f.t == 1.0 and TargetEKF().t is None


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_copies_keep_their_backend_and_state(backend):
    import copy
    import pickle

    f = TargetEKF(EKFConfig(backend=backend))
    for k in range(1, 60):
        f.predict_to(k * H200)
        if k % 10 == 0:
            f.update(k * H200, circle(k * H200))
    copies = [copy.deepcopy(f), pickle.loads(pickle.dumps(f))]
    for h in [f, *copies]:
        assert type(h) is type(f)
        h.predict_to(0.35)
        assert h.update(0.33, circle(0.33)).status == "updated"
    for g in copies:
        np.testing.assert_array_equal(g.estimate().x, f.estimate().x)
        np.testing.assert_array_equal(g.estimate().P, f.estimate().P)
