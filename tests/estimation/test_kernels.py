"""The EKF kernels (estimation.kernels) against dense numpy algebra, and the two backends against each other.

Kernels: the sparse in-place predict and the Joseph update are checked against the dense
matrix products they stand for (``F P F^T + Q`` from ``jacobian_F`` and
``process_noise_Q``, whose entries tests/estimation/test_ekf.py checks against finite
differences and Van Loan; a textbook Joseph update with ``np.linalg.inv``).

Backends: whole runs (circle, outage and lost-target reset, outliers, delayed out-of-order
measurements, bad inputs, ring growth) on "python" (interpreted) and "numba" (compiled)
give the same states and covariances and identical per-measurement results, and track
the truth. The first test that runs the numba backend compiles it (~16 s, once per
machine with numba's cache).

Tolerance: 1e-12 relative, measured against the largest entry of the array compared
(``atol = 1e-12 * max|ref|``): the sparse kernels sum in another order than numpy's
matmul, so entries near zero differ by rounding of the large ones.
"""

import copy
import math
import pickle
import subprocess
import sys
import warnings

import numpy as np
import pytest

from alight.config import ConfigError, from_dict
from alight.estimation import ekf as E
from alight.estimation import kernels as kn
from alight.estimation.ekf import (
    H,
    EKFConfig,
    TargetEKF,
    ekf_predict,
    ekf_update,
    f_unicycle,
    jacobian_F,
    process_noise_Q,
)

from .test_ekf import random_spd, random_state
from .test_ekf import circle as circle_truth

H200 = 1.0 / 200.0
RTOL = 1e-12
NUMBA = EKFConfig(backend="numba")


def circle(t):
    """Truth position (3,) on the 10 m/s, 20 m radius circle (test_ekf.circle)."""
    return circle_truth(t)[0]


def close(a, b, rtol=RTOL):
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * max(1.0, float(np.abs(b).max())))


def close_rel(a, b, rtol=RTOL):
    """Relative to the array's own scale (for covariances far below 1)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * float(np.abs(b).max()))


def dense_predict(x, P, dt, q):
    F = jacobian_F(x, dt)
    return f_unicycle(x, dt), F @ P @ F.T + process_noise_Q(x, dt, q)


def dense_update(x, P, z, R, gate):
    """Textbook EKF update: K = P H^T S^-1, Joseph form, symmetrised; (x, P, accepted, nis)."""
    y = z - H @ x
    S = H @ P @ H.T + R
    Si = np.linalg.inv(S)
    nis = float(y @ Si @ y)
    if gate is not None and nis > gate:
        return x, P, False, nis
    K = P @ H.T @ Si
    xn = x + K @ y
    xn[3] = (xn[3] + math.pi) % (2 * math.pi) - math.pi
    IKH = np.eye(7) - K @ H
    Pn = IKH @ P @ IKH.T + K @ R @ K.T
    return xn, 0.5 * (Pn + Pn.T), True, nis


# ----------------------------------------------------------------------------- kernels


@pytest.mark.parametrize("omega", [0.0, 1e-12, 1e-9, -3e-4, 0.5, -2.0, 19.0])
@pytest.mark.parametrize("dt", [0.0, 0.005, 0.05, 0.3, 0.7])
def test_sparse_predict_equals_dense(rng, omega, dt):
    for _ in range(5):
        x, P = random_state(rng, omega), random_spd(rng) * float(rng.choice([1e-4, 1.0, 100.0]))
        q = tuple(rng.uniform(0.0, 2.0, 3))
        xr, Pr = dense_predict(x, P, dt, q)
        xf, Pf = ekf_predict(x, P, dt, q)
        close(xf, xr)
        close_rel(Pf, Pr)


def test_sparse_predict_at_the_series_switch(rng):
    """omega dt just below and above 0.1, where the arc terms switch from series to closed form."""
    for eps in (-1e-12, 0.0, 1e-12, -1e-6, 1e-6):
        for dt in (0.005, 0.5):
            x = random_state(rng, omega=0.1 * (1.0 + eps) / dt)
            P = random_spd(rng)
            xr, Pr = dense_predict(x, P, dt, (0.1, 0.02, 1e-4))
            xf, Pf = ekf_predict(x, P, dt, (0.1, 0.02, 1e-4))
            close(xf, xr)
            close_rel(Pf, Pr)


@pytest.mark.parametrize("gate", [None, 16.27])
def test_update_equals_dense_joseph(rng, gate):
    n_gated = 0
    for _ in range(60):
        x, P = random_state(rng), random_spd(rng)
        R = random_spd(rng, 3) * float(rng.choice([1e-4, 1e-2, 1.0]))
        z = x[:3] + rng.normal(0, float(rng.choice([0.1, 3.0, 30.0])), 3)
        xr, Pr, accepted, nis = dense_update(x, P, z, R, gate)
        xf, Pf, info = ekf_update(x, P, z, R, gate)
        assert info.accepted == accepted
        assert info.nis == pytest.approx(nis, rel=1e-10)
        close(xf, xr)
        close_rel(Pf, Pr)
        np.testing.assert_array_equal(Pf, Pf.T)          # exactly symmetric
        np.testing.assert_allclose(info.S, H @ P @ H.T + R, rtol=1e-15)
        n_gated += not accepted
    assert (n_gated > 0) == (gate is not None)


def test_update_rejects_a_non_positive_definite_innovation_covariance():
    with pytest.raises(ValueError, match="positive definite"):
        ekf_update(np.zeros(7), -np.eye(7), np.ones(3), np.eye(3) * 1e-3)


def test_repair_spd_floors_eigenvalues_and_keeps_spd_matrices():
    s = [0.0] * kn.BLOCK
    P = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -1e-9])
    s[7:56] = P.ravel().tolist()
    assert kn.repair_spd(s, 0)
    Pn = np.array(s[7:56]).reshape(7, 7)
    assert np.linalg.eigvalsh(Pn).min() == pytest.approx(6e-12, rel=1e-6)   # floor: 1e-12 * max eigenvalue
    np.testing.assert_allclose(np.diag(Pn)[:6], [1, 2, 3, 4, 5, 6], rtol=1e-12)
    spd = random_spd(np.random.default_rng(0))
    s[7:56] = spd.ravel().tolist()
    assert not kn.repair_spd(s, 0)
    np.testing.assert_array_equal(np.array(s[7:56]).reshape(7, 7), spd)   # untouched


# ----------------------------------------------------------------------------- backends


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
            assert ra[1:4] == rb[1:4], (ra, rb)
            assert (ra[4] is None) == (rb[4] is None)
            if ra[4] is not None:
                assert ra[4] == pytest.approx(rb[4], rel=1e-12)
        else:
            assert ra == rb


def test_whole_run_backends_agree_and_track_the_truth():
    ref = _scenario(TargetEKF(EKFConfig(backend="python")), 3, [])
    f = TargetEKF(NUMBA)
    got = _scenario(f, 3, [])
    _compare(got, ref)
    kinds = [r[1] for r in ref if r[0] == "upd"]
    assert {"updated", "gated", "pending", "initialised"} <= set(kinds), set(kinds)
    assert sum(k == "gated" for k in kinds) >= 3                       # the three outliers
    assert [r[5] for r in ref if r[0] == "bad"] == ["too_old"]
    metas = [r for r in ref if r[0] == "meta"]
    assert metas[-1][3] == 2 and any("lost target" in str(m[4]) for m in metas)
    e = f.estimate()
    # the speed within 3 sigma of the filter's own (q_v = 1: sigma ~0.4 m/s, 4 s after the reset, 5 cm noise)
    sv = float(np.sqrt(e.P[4, 4]))
    assert e.t == 14.0 and np.linalg.norm(e.p_W - circle(14.0)) < 0.15 and abs(e.v - 10.0) < min(0.6, 3.0 * sv)
    np.linalg.cholesky(e.P)


def test_ring_grows_when_ticked_fast():
    """predict_to at 2 kHz keeps 1000 rows within the 0.5 s delay buffer: the ring doubles."""
    f, g = TargetEKF(NUMBA), TargetEKF(EKFConfig(backend="python"))
    rows0 = len(f._ring) // kn.ROW_LEN
    assert rows0 < 1000
    rng = np.random.default_rng(1)
    for k in range(1, 8001):
        t = k * 5e-4
        for h in (f, g):
            h.predict_to(t)
        if k % 100 == 0:
            z = circle(t - 0.2) + rng.normal(0, 0.05, 3)
            assert f.update(t - 0.2, z).status == g.update(t - 0.2, z).status
    assert len(f._ring) // kn.ROW_LEN > rows0 and len(g._ring) == len(f._ring)
    a, b = f.estimate(), g.estimate()
    close(a.x, b.x)
    close_rel(a.P, b.P)
    assert np.linalg.norm(a.p_W - circle(4.0)) < 0.15 and abs(a.v - 10.0) < 0.3
    ea, eb = f.estimate_at(3.6), g.estimate_at(3.6)    # 0.4 s back, in the grown buffer
    close(ea.x, eb.x)
    assert np.linalg.norm(ea.p_W - circle(3.6)) < 0.15


@pytest.mark.parametrize("backend", ["python", "numba"])
def test_a_non_spd_covariance_is_repaired(backend):
    """An update whose covariance fails the Cholesky test gets its eigenvalues floored (the
    repair in compiled and interpreted code), and the filter goes on."""
    f = TargetEKF(EKFConfig(backend=backend))
    f.update(0.0, [0.0, 0.0, 0.0])
    f.update(0.05, [0.5, 0.0, 0.0])
    cur = f._cur
    for j in range(7):                       # v_z decoupled, with a slightly negative variance
        cur[7 + 7 * 6 + j] = cur[7 + 7 * j + 6] = 0.0
    cur[7 + 48] = -1e-9
    assert f.update(0.05, [0.5, 0.0, 0.0]).status == "updated"
    P = f.estimate().P
    w = np.linalg.eigvalsh(P)
    assert w.min() > 0.0 and w.min() == pytest.approx(1e-12 * w.max(), rel=1e-6)
    assert f.update(0.1, [1.0, 0.0, 0.0]).status == "updated"


def test_backend_choice_and_fallback(monkeypatch):
    assert TargetEKF().backend == "python" and EKFConfig().backend == "python"
    assert TargetEKF(NUMBA).backend == "numba"
    assert from_dict(EKFConfig, {"backend": "numba"}).backend == "numba"
    with pytest.raises(ConfigError, match="backend"):
        from_dict(EKFConfig, {"backend": "cuda"})
    # numba unavailable: python, with one warning
    monkeypatch.setitem(sys.modules, "alight.estimation.compiled", None)
    E._kernel_set.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="numba is unavailable"):
            f = TargetEKF(NUMBA)
        assert f.backend == "python"
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert TargetEKF(NUMBA).backend == "python"                 # warned once
    finally:
        E._kernel_set.cache_clear()


def test_default_backend_imports_no_numba():
    code = ("import sys\n"
            "from alight.estimation.ekf import EKFConfig, TargetEKF\n"
            "f = TargetEKF(EKFConfig())\n"
            "for k in range(1, 30):\n"
            "    f.predict_to(k / 200)\n"
            "    f.update(k / 200, [0.05 * k, 0.0, 0.0])\n"
            "assert f.initialised and f.estimate() is not None and f.estimate_at(0.1) is not None\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_compiled_kernels_load_from_numba_cache_in_a_fresh_process():
    """After this process has compiled (or loaded) them, a new process loads all four entry
    points from numba's on-disk cache (hits, no misses) and gets the same numbers."""
    from numba.core.caching import NullCache

    from alight.estimation.compiled import numba_kernels

    ks = numba_kernels()
    if any(isinstance(getattr(ks, n)._cache, NullCache) for n in kn.ENTRY_POINTS):
        pytest.skip("no writable numba cache folder: compiled without a cache")
    code = ("from alight.estimation.ekf import EKFConfig, TargetEKF\n"
            "from alight.estimation.compiled import numba_kernels\n"
            "f = TargetEKF(EKFConfig(backend='{b}'))\n"
            "for k in range(1, 40):\n"
            "    f.predict_to(k / 200)\n"
            "    if k % 10 == 0:\n"
            "        f.update(k / 200 - 0.01, [0.05 * k, 0.0, 0.0])\n"
            "f.estimate()\n"
            "print(repr(f.estimate_at(0.18).x.tolist()))\n"
            "ks = numba_kernels()\n"
            "for n in {entries!r}:\n"
            "    d = getattr(ks, n)\n"
            "    print(n, sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))\n")
    runs = []
    for b in ("numba", "numba", "python"):      # the first may compile (a signature not yet cached)
        out = subprocess.run([sys.executable, "-c", code.format(b=b, entries=kn.ENTRY_POINTS)],
                             capture_output=True, text=True, check=True)
        runs.append(out.stdout.splitlines())
    stats = {line.split()[0]: tuple(map(int, line.split()[1:])) for line in runs[1][1:]}
    assert stats == {n: (1, 0) for n in kn.ENTRY_POINTS}, stats
    close(eval(runs[1][0]), eval(runs[2][0]))


def test_jit_cached_falls_back_to_no_cache(monkeypatch):
    """When numba finds no writable cache location it raises at decoration; we compile uncached."""
    import numba
    from numba.core import caching

    from alight.estimation.compiled import jit_cached

    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [])

    def twice(a):
        return 2.0 * a

    with pytest.raises(RuntimeError, match="no locator"):
        numba.njit(cache=True)(twice)
    assert jit_cached(twice)(1.5) == 3.0


def test_stale_compiled_cache_is_dropped(tmp_path):
    """numba keys its cache on kernels.py alone; files written for other sources of
    compiled.py or frames.wrap_angle (another digest) are deleted, once."""
    from alight.estimation.compiled import dependency_digest, drop_stale_cache

    files = [tmp_path / "kernels.measure-1.py311.nbi", tmp_path / "kernels.measure-1.py311.1.nbc"]
    other = tmp_path / "chain.something-3.py311.nbi"
    for f in (*files, other):
        f.write_text("x")
    digest = dependency_digest()
    assert len(digest) == 64 and digest == dependency_digest()
    assert drop_stale_cache(str(tmp_path), digest)              # no record yet: dropped
    assert not any(f.exists() for f in files) and other.exists()
    for f in files:
        f.write_text("x")
    assert not drop_stale_cache(str(tmp_path), digest)          # recorded: kept
    assert all(f.exists() for f in files)
    assert drop_stale_cache(str(tmp_path), "0" * 64)            # sources changed: dropped
    assert not any(f.exists() for f in files)
    assert not drop_stale_cache(None, digest)                   # no cache folder


@pytest.mark.parametrize("backend", ["python", "numba"])
def test_predict_to_checks_its_argument(backend):
    cfg = EKFConfig(backend=backend)
    f = TargetEKF(cfg)
    f.predict_to(1.0)
    with pytest.raises(ValueError, match="before the filter time"):
        f.predict_to(0.5)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="non-finite"):
            f.predict_to(bad)
    assert f.t == 1.0 and TargetEKF(cfg).t is None


@pytest.mark.parametrize("backend", ["python", "numba"])
def test_copies_keep_their_backend_and_state(backend):
    f = TargetEKF(EKFConfig(backend=backend))
    for k in range(1, 60):
        f.predict_to(k * H200)
        if k % 10 == 0:
            f.update(k * H200, circle(k * H200))
    copies = [copy.deepcopy(f), pickle.loads(pickle.dumps(f))]
    for h in [f, *copies]:
        assert h.backend == backend
        h.predict_to(0.35)
        assert h.update(0.33, circle(0.33)).status == "updated"
    for g in copies:
        np.testing.assert_array_equal(g.estimate().x, f.estimate().x)
        np.testing.assert_array_equal(g.estimate().P, f.estimate().P)


@pytest.mark.parametrize("backend", ["python", "numba"])
def test_history_survives_wrapping_and_growing(backend):
    """After seconds at 200 Hz the ring has wrapped; ticking at 2 kHz then grows it while
    wrapped (rows unwrapped to the front). The history stays intact: estimate_at(t) at
    earlier ticks equals the estimate read at that tick, and a measurement delivered
    0.3 s late, re-run across the grown buffer, gives what it gives applied on time."""
    f, on_time = TargetEKF(EKFConfig(backend=backend)), TargetEKF(EKFConfig(backend="python"))
    rng = np.random.default_rng(4)
    for k in range(1, 601):                                  # 3 s at 200 Hz, 20 Hz measurements
        t = k * H200
        for g in (f, on_time):
            g.predict_to(t)
        if k % 10 == 0:
            z = circle(t) + rng.normal(0, 0.05, 3)
            assert f.update(t, z).status == on_time.update(t, z).status != "gated"
    rows0 = len(f._ring) // kn.ROW_LEN
    assert f._meta[kn.HEAD] > 0                              # wrapped
    tc = 3.0 + 200 * 5e-4
    z = circle(tc) + rng.normal(0, 0.05, 3)
    seen = {}
    for k in range(1, 801):                                  # 0.4 s at 2 kHz
        t = 3.0 + k * 5e-4
        f.predict_to(t)
        on_time.predict_to(t)
        if t == tc:
            assert on_time.update(tc, z).status == "updated"
        if k % 40 == 0 and k > 200:
            seen[t] = f.estimate()
    assert len(f._ring) // kn.ROW_LEN > rows0                # grew
    for t, e in seen.items():
        ea = f.estimate_at(t)
        np.testing.assert_array_equal(ea.x, e.x)
        np.testing.assert_array_equal(ea.P, e.P)
    assert f.update(tc, z).status == "updated"               # 0.3 s late
    a, b = f.estimate(), on_time.estimate()
    assert a.t == b.t == 3.4
    close(a.x, b.x)
    close_rel(a.P, b.P)
    assert np.linalg.norm(a.p_W - circle(3.4)) < 0.15 and abs(a.v - 10.0) < 0.3
    close(f.estimate_at(tc).x, on_time.estimate_at(tc).x)
