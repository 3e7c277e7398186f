"""Compiled (numba) hot path of the target EKF: the same filter as :mod:`alight.estimation.ekf`, faster.

What is compiled
    :func:`predict` and :func:`update` are the arc-exact predict (``F`` and the
    closed-form Van Loan ``Q`` of :func:`alight.estimation.ekf.process_noise_Q`) and
    the gated Joseph-form update, written as scalar loops over float64 arrays that
    exploit the sparsity of ``F`` and ``H`` (``F P F^T`` touches rows/columns 0-3
    only; ``(I - K H) P = P - K P[:3, :]``). They equal the pure-numpy reference
    :func:`~alight.estimation.ekf.ekf_predict` / :func:`~alight.estimation.ekf.ekf_update`
    to rounding (tested to 1e-12 relative, including omega = 0 and the
    series/closed-form switch at ``|omega dt| = 0.1``).

:class:`NumbaTargetEKF`
    What ``TargetEKF(EKFConfig(backend="numba"))`` (the default) returns: the same
    state machine as the numpy :class:`~alight.estimation.ekf.TargetEKF` (2-point
    initialisation, lost-target reset, gating, delayed measurements re-run from
    their capture time), with its history in preallocated arrays instead of a deque
    of Python objects, and every step of the bookkeeping compiled:

    * ``cur`` (72,) float64: ``[t, t_acc, initialised, x (7), P (49, row-major),
      t and t_acc of the last lost-target reset, params (h, q_v, q_omega, q_vz,
      gate, lost_timeout_s, delay_buffer_s)]``; ``t``/``t_acc`` are NaN for None
      and ``gate`` is +inf when gating is off;
    * ``ring`` (N, 71) float64: a ring buffer of history rows ``[t, t_acc, kind,
      x (7), P (49), z (3), R (9)]``, the states right after each step, as the numpy
      filter's ``_Event`` objects; ``meta`` (3,) int64: ``[head, count, resets]``.
      N starts at a few hundred rows and doubles when a call could overflow it.

    :meth:`NumbaTargetEKF.predict_to` does not call compiled code at all: it checks
    the time and queues it (an ``array.array``). The queued 5 ms steps are run, in
    one compiled call and exactly as if each had been run at once (same step grid,
    same history rows, same lost-target reset), by the next :meth:`update`,
    :meth:`estimate` or query, or when 64 are queued. A Python-to-numba call costs
    1-2 us with array arguments, several times the compiled step (~0.2 us), so
    calling it at every 200 Hz tick would cap the filter at a few thousand times
    real time. Measured (bench/bench_ekf.py, 2-core shared VM): 0.9 us per 200 Hz tick
    for predict_to every tick + update at 20 Hz (~5,400x real time; numpy backend
    ~37 us, ~130x); reading :meth:`estimate` at every tick as well costs ~6 us per
    read (new read-only arrays and a frozen dataclass per call), ~730x.

Equivalence with the numpy backend is tested on whole runs (circle, outage and
reset, outliers, delayed out-of-order measurements): states and covariances agree
to 1e-12 and the per-measurement results are identical.

Caching: kernels are compiled with ``cache=True``. numba writes its cache next to
this file, or, when that folder is read-only, under the user's cache folder
(numba's own fallback; ``NUMBA_CACHE_DIR`` overrides both); when neither is
writable the kernels are compiled without a cache rather than failing. Compiling
them takes ~16 s on the 2-core VM (once per machine with a cache, else per process);
loading them from the cache ~0.5 s. Arrays of another layout or a read-only ``z``
or ``R`` compile one more specialisation on first use.
"""

from __future__ import annotations

import array
import math

import numba
import numpy as np

from .ekf import N_X, EKFConfig, TargetEKF, TargetEstimate, UpdateResult, _estimate, _Meas, _result, chi2_3dof_ppf

__all__ = ["predict", "update", "NumbaTargetEKF", "jit_cached"]


def jit_cached(fn):
    """``numba.njit(cache=True)(fn)``, or without a cache when no cache folder is writable.

    numba raises RuntimeError ("no locator available") at decoration time when
    neither the source folder, ``NUMBA_CACHE_DIR`` nor the user cache folder can be
    written; compiling without a cache is then the only way to run at all.
    """
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError:
        return numba.njit(cache=False)(fn)


_TWO_PI = 2.0 * math.pi

# cur layout
_T, _TACC, _INIT = 0, 1, 2
_X0, _P0, _PEND = 3, 10, 59
_LOST_T, _LOST_TACC = 59, 60
_H, _QV, _QW, _QZ, _GATE, _LOST, _DELAY = 64, 65, 66, 67, 68, 69, 70
CUR_LEN = 72
# ring row layout
_RT, _RTACC, _RKIND, _RX0, _RP0, _RZ0, _RR0 = 0, 1, 2, 3, 10, 59, 62
ROW_LEN = 71
_PREDICT, _MEAS, _INIT_K = 0.0, 1.0, 2.0
# meta layout
_HEAD, _COUNT, _RESETS = 0, 1, 2
# return codes
OK, GATED, BAD_S, NOT_INIT, TOO_OLD, FULL, OUT_OF_BUFFER, INVALID_Z = 0, 1, 2, 3, 4, 5, 6, 7
RESET_FLAG = 16
_MARGIN = 8          # free rows a call may use beyond its queued ticks (replay adds at most 2)
_FLUSH_AT = 64       # queued predict_to calls before they are run


# --------------------------------------------------------------------------- kernels


@jit_cached
def _arc_terms(a):
    """Same as :func:`alight.estimation.ekf._arc_terms` (series below |a| = 0.1)."""
    if abs(a) < 0.1:
        a2 = a * a
        s1 = 1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0 * (1.0 - a2 / 72.0)))
        c1 = a / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0 * (1.0 - a2 / 56.0 * (1.0 - a2 / 90.0))))
        ds1 = -a / 3.0 + a * a2 / 30.0 - a * a2 * a2 / 840.0 + a * a2 ** 3 / 45360.0 - a * a2 ** 4 / 3991680.0
        dc1 = 0.5 - a2 / 8.0 + a2 * a2 / 144.0 - a2 ** 3 / 5760.0 + a2 ** 4 / 403200.0
    else:
        sa, ca = math.sin(a), math.cos(a)
        s1 = sa / a
        c1 = (1.0 - ca) / a
        ds1 = (a * ca - sa) / (a * a)
        dc1 = (a * sa - (1.0 - ca)) / (a * a)
    return s1, c1, ds1, dc1


@jit_cached
def _predict_s(s, o, dt, qv, qw, qz):
    """In place on a flat state ``s[o:o+56] = [x (7), P (49, row-major)]``:
    ``x <- f(x, dt)``, ``P <- F P F^T + Q(x_prior, dt)``.

    Same formulas as ``ekf.transition`` and ``ekf.process_noise_Q``. ``F`` is the
    identity plus entries (0, 3..5), (1, 3..5), (2, 6), (3, 5), so ``F P`` changes
    rows 0-3 only and ``(F P) F^T`` columns 0-3 only; row/column 3 is updated after
    rows/columns 0 and 1, which read its old value. Flat indexing (``P[i, j]`` is
    ``s[o + 7 + 7 i + j]``) rather than (7, 7) views: views cost reference counting
    on every call, as much again as the arithmetic.
    """
    px, py, pz, th, v, w, vz = s[o], s[o + 1], s[o + 2], s[o + 3], s[o + 4], s[o + 5], s[o + 6]
    c, sn = math.cos(th), math.sin(th)
    a = w * dt
    s1, c1, ds1, dc1 = _arc_terms(a)
    A = dt * (c * s1 - sn * c1)
    B = dt * (sn * s1 + c * c1)
    vdt2 = v * dt * dt
    f03, f04, f05 = -v * B, A, vdt2 * (c * ds1 - sn * dc1)
    f13, f14, f15 = v * A, B, vdt2 * (sn * ds1 + c * dc1)
    s[o] = px + v * A
    s[o + 1] = py + v * B
    s[o + 2] = pz + vz * dt
    s[o + 3] = (th + a + math.pi) % _TWO_PI - math.pi
    p = o + 7
    for j in range(7):            # F P: rows 0..3
        p3, p4, p5, p6 = s[p + 21 + j], s[p + 28 + j], s[p + 35 + j], s[p + 42 + j]
        s[p + j] += f03 * p3 + f04 * p4 + f05 * p5
        s[p + 7 + j] += f13 * p3 + f14 * p4 + f15 * p5
        s[p + 14 + j] += dt * p6
        s[p + 21 + j] = p3 + dt * p5
    for i in range(7):            # (F P) F^T: columns 0..3
        r = p + 7 * i
        m3, m4, m5, m6 = s[r + 3], s[r + 4], s[r + 5], s[r + 6]
        s[r] += f03 * m3 + f04 * m4 + f05 * m5
        s[r + 1] += f13 * m3 + f14 * m4 + f15 * m5
        s[r + 2] += dt * m6
        s[r + 3] = m3 + dt * m5
    # + Q at the prior state (ekf.process_noise_Q, same expressions)
    d2 = dt * dt
    d3 = d2 * dt
    a11 = qv * d3 / 3.0
    n22 = qw * v * v * d3 * d2 / 20.0
    pv = qv * d2 / 2.0
    pth = qw * v * d2 * d2 / 8.0
    pw = qw * v * d3 / 6.0
    s[p + 0] += c * c * a11 + sn * sn * n22             # (0, 0)
    s[p + 8] += sn * sn * a11 + c * c * n22             # (1, 1)
    q01 = c * sn * (a11 - n22)
    s[p + 1] += q01                                     # (0, 1)
    s[p + 7] += q01                                     # (1, 0)
    s[p + 4] += c * pv                                  # (0, 4)
    s[p + 28] += c * pv                                 # (4, 0)
    s[p + 11] += sn * pv                                # (1, 4)
    s[p + 29] += sn * pv                                # (4, 1)
    s[p + 3] += -sn * pth                               # (0, 3)
    s[p + 21] += -sn * pth                              # (3, 0)
    s[p + 10] += c * pth                                # (1, 3)
    s[p + 22] += c * pth                                # (3, 1)
    s[p + 5] += -sn * pw                                # (0, 5)
    s[p + 35] += -sn * pw                               # (5, 0)
    s[p + 12] += c * pw                                 # (1, 5)
    s[p + 36] += c * pw                                 # (5, 1)
    s[p + 16] += qz * d3 / 3.0                          # (2, 2)
    s[p + 20] += qz * d2 / 2.0                          # (2, 6)
    s[p + 44] += qz * d2 / 2.0                          # (6, 2)
    s[p + 24] += qw * d3 / 3.0                          # (3, 3)
    s[p + 26] += qw * d2 / 2.0                          # (3, 5)
    s[p + 38] += qw * d2 / 2.0                          # (5, 3)
    s[p + 32] += qv * dt                                # (4, 4)
    s[p + 40] += qw * dt                                # (5, 5)
    s[p + 48] += qz * dt                                # (6, 6)


@jit_cached
def _update_s(s, o, z, R, gate):
    """In place gated Joseph update with ``H = [I3 0]`` on ``s[o:o+56] = [x, P]``;
    z (3,) [m], R (3, 3) [m^2]; returns (code, nis).

    code OK (applied), GATED (``nis > gate``; untouched) or BAD_S (innovation
    covariance not positive definite; untouched). Same algebra as ``ekf.ekf_update``:
    ``S^-1`` by cofactors of the upper triangle, ``K = P[:, :3] S^-1``,
    ``P+ = (I-KH) P (I-KH)^T + K R K^T`` computed as ``T = P - K P[:3, :]``,
    ``T - T[:, :3] K^T + K R K^T``, then symmetrised.
    """
    p = o + 7
    y0, y1, y2 = z[0] - s[o], z[1] - s[o + 1], z[2] - s[o + 2]
    a = s[p + 0] + R[0, 0]
    b = s[p + 1] + R[0, 1]
    c = s[p + 2] + R[0, 2]
    e = s[p + 8] + R[1, 1]
    f = s[p + 9] + R[1, 2]
    i = s[p + 16] + R[2, 2]
    A_ = e * i - f * f
    Bc = c * f - b * i
    C = b * f - c * e
    det = a * A_ + b * Bc + c * C
    if not (a > 0.0 and a * e - b * b > 0.0 and det > 0.0):
        return BAD_S, math.nan
    r = 1.0 / det
    S00, S01, S02 = A_ * r, Bc * r, C * r
    S11, S12, S22 = (a * i - c * c) * r, (b * c - a * f) * r, (a * e - b * b) * r
    u0 = y0 * S00 + y1 * S01 + y2 * S02
    u1 = y0 * S01 + y1 * S11 + y2 * S12
    u2 = y0 * S02 + y1 * S12 + y2 * S22
    nis = u0 * y0 + u1 * y1 + u2 * y2
    if nis > gate:
        return GATED, nis
    K = np.empty((7, 3))
    for q in range(7):
        r0, r1, r2 = s[p + 7 * q], s[p + 7 * q + 1], s[p + 7 * q + 2]     # P[q, :3]
        K[q, 0] = r0 * S00 + r1 * S01 + r2 * S02
        K[q, 1] = r0 * S01 + r1 * S11 + r2 * S12
        K[q, 2] = r0 * S02 + r1 * S12 + r2 * S22
    for q in range(7):
        s[o + q] += K[q, 0] * y0 + K[q, 1] * y1 + K[q, 2] * y2
    s[o + 3] = (s[o + 3] + math.pi) % _TWO_PI - math.pi
    T = np.empty((7, 7))
    for q in range(7):            # T = (I - K H) P
        for j in range(7):
            T[q, j] = s[p + 7 * q + j] - (K[q, 0] * s[p + j] + K[q, 1] * s[p + 7 + j] + K[q, 2] * s[p + 14 + j])
    KR = np.empty((7, 3))
    for q in range(7):
        for k in range(3):
            KR[q, k] = K[q, 0] * R[0, k] + K[q, 1] * R[1, k] + K[q, 2] * R[2, k]
    for q in range(7):            # T (I - K H)^T + K R K^T
        for j in range(7):
            s[p + 7 * q + j] = (T[q, j] - (T[q, 0] * K[j, 0] + T[q, 1] * K[j, 1] + T[q, 2] * K[j, 2])
                                + (KR[q, 0] * K[j, 0] + KR[q, 1] * K[j, 1] + KR[q, 2] * K[j, 2]))
    for q in range(7):
        for j in range(q + 1, 7):
            m = 0.5 * (s[p + 7 * q + j] + s[p + 7 * j + q])
            s[p + 7 * q + j] = m
            s[p + 7 * j + q] = m
    return OK, nis


@jit_cached
def _ensure_spd(s, o):
    """In place on P = ``s[o+7:o+56]``: kept if a Cholesky factorisation succeeds, else its
    eigenvalues are floored (``ekf._ensure_spd``: a rare rounding repair). True if repaired."""
    p = o + 7
    L = np.zeros((7, 7))
    ok = True
    for j in range(7):
        d = s[p + 8 * j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:       # also catches NaN, as LAPACK's potrf does
            ok = False
            break
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, 7):
            sm = s[p + 7 * i + j]
            for k in range(j):
                sm -= L[i, k] * L[j, k]
            L[i, j] = sm / L[j, j]
    if ok:
        return False
    P = s[p:p + 49].copy().reshape((7, 7))
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    floor = 1e-12 * max(np.max(w), 1e-12)
    for k in range(7):
        w[k] = max(w[k], floor)
    Pn = (V * w) @ V.T
    for i in range(7):
        for j in range(7):
            s[p + 7 * i + j] = Pn[i, j]
    return True


# --------------------------------------------------------------------------- engine


@jit_cached
def _propagate(s, o, t0, t1, cur):
    """Predict ``s[o:o+56] = [x, P]`` from t0 to t1 in equal steps of at most h
    (``TargetEKF._propagate``); h and q from ``cur``."""
    h = cur[_H]
    span = t1 - t0
    if span <= h * (1.0 + 1e-9):
        _predict_s(s, o, span, cur[_QV], cur[_QW], cur[_QZ])
        return
    n = math.ceil(span / h - 1e-9)
    dt = span / n
    for _ in range(n):
        _predict_s(s, o, dt, cur[_QV], cur[_QW], cur[_QZ])


@jit_cached
def _push(cur, ring, meta, kind):
    """Append the current state as a history row of ``kind``; returns the row index."""
    N = ring.shape[0]
    r = meta[_HEAD] + meta[_COUNT]
    if r >= N:
        r -= N
    ring[r, _RT] = cur[_T]
    ring[r, _RTACC] = cur[_TACC]
    ring[r, _RKIND] = kind
    for k in range(56):
        ring[r, _RX0 + k] = cur[_X0 + k]
    meta[_COUNT] += 1
    return r


@jit_cached
def _push_meas(cur, ring, meta, z, R):
    """Append the current state as a measurement row holding z (3,) and R (3, 3)."""
    r = _push(cur, ring, meta, _MEAS)
    for k in range(3):
        ring[r, _RZ0 + k] = z[k]
    for k in range(3):
        for j in range(3):
            ring[r, _RR0 + 3 * k + j] = R[k, j]


@jit_cached
def _prune(cur, ring, meta):
    """Drop history older than ``delay_buffer_s``, keeping the last row at or before it."""
    N = ring.shape[0]
    t_keep = cur[_T] - cur[_DELAY]
    while meta[_COUNT] > 1 and ring[(meta[_HEAD] + 1) % N, _RT] <= t_keep:
        meta[_HEAD] = (meta[_HEAD] + 1) % N
        meta[_COUNT] -= 1


@jit_cached
def _advance(cur, ring, meta, t):
    """Predict to t and record it, without the lost-target check (``TargetEKF._advance``)."""
    if t > cur[_T]:
        _propagate(cur, _X0, cur[_T], t, cur)
        cur[_T] = t
        _push(cur, ring, meta, _PREDICT)


@jit_cached
def _apply(cur, ring, meta, t, z, R):
    """Update at the filter time (== t) and record it (``TargetEKF._apply``); (code, nis)."""
    code, nis = _update_s(cur, _X0, z, R, cur[_GATE])
    if code == BAD_S:
        return code, nis
    if code == OK:
        _ensure_spd(cur, _X0)
        cur[_TACC] = t
    _push_meas(cur, ring, meta, z, R)
    return code, nis


@jit_cached
def _flush(cur, ring, meta, ticks, k0):
    """Run queued ``predict_to`` times ``ticks[k0:]``; returns (code, next k).

    Per tick, exactly ``TargetEKF.predict_to`` after its argument checks (done when
    queued): first time, not initialised or same time -> set the time; lost target
    (``t - t_acc > lost_timeout_s``) -> reset (counted in ``meta``, its time kept for
    the message); otherwise predict, record, prune. Returns FULL before a tick that
    would overflow the ring (the caller grows it and calls again from ``k``).
    """
    N = ring.shape[0]
    n = len(ticks)
    for k in range(k0, n):
        t = ticks[k]
        if math.isnan(cur[_T]) or cur[_INIT] == 0.0 or t == cur[_T]:
            cur[_T] = t
            continue
        if t - cur[_TACC] > cur[_LOST]:
            cur[_LOST_T] = t
            cur[_LOST_TACC] = cur[_TACC]
            cur[_INIT] = 0.0
            cur[_TACC] = math.nan
            meta[_HEAD] = 0
            meta[_COUNT] = 0
            meta[_RESETS] += 1
            cur[_T] = t
            continue
        if meta[_COUNT] + _MARGIN > N:
            return FULL, k
        _propagate(cur, _X0, cur[_T], t, cur)
        cur[_T] = t
        _push(cur, ring, meta, _PREDICT)
        h1 = meta[_HEAD] + 1
        if ring[h1 if h1 < N else h1 - N, _RT] <= t - cur[_DELAY]:
            _prune(cur, ring, meta)
    return OK, n


@jit_cached
def _update(cur, ring, meta, ticks, tc, z, R):
    """Run the queued ticks, then use measurement z (3,) [m], R (3, 3) captured at tc.

    Returns (code, nis, next tick): FULL (nothing done past ``next tick``; grow and
    call again), NOT_INIT (the Python side initialises), TOO_OLD, BAD_S, GATED or OK;
    INVALID_Z (nothing done; ``next tick`` is the index of the non-finite entry);
    ``NOT_INIT + RESET_FLAG`` when the ticks ended in a lost-target reset.
    R is checked by the caller. A capture time before the
    filter time is applied by re-running the history (``TargetEKF._replay``).
    """
    for i in range(3):
        if not math.isfinite(z[i]):
            return INVALID_Z, math.nan, i
    resets = meta[_RESETS]
    code, k = _flush(cur, ring, meta, ticks, 0)
    if code == FULL:
        return FULL, math.nan, k
    if meta[_RESETS] != resets:     # a lost-target reset while running the ticks
        return NOT_INIT + RESET_FLAG, math.nan, k
    if cur[_INIT] == 0.0:
        return NOT_INIT, math.nan, k
    N = ring.shape[0]
    if meta[_COUNT] + _MARGIN > N:
        return FULL, math.nan, k
    head = meta[_HEAD]
    if tc < ring[head, _RT]:
        return TOO_OLD, math.nan, k
    if tc == cur[_T]:
        code, nis = _apply(cur, ring, meta, tc, z, R)
        return code, nis, k
    # replay: rewind to the last row at or before tc
    j = meta[_COUNT] - 1
    while ring[(head + j) % N, _RT] > tc:
        j -= 1
    n_later = meta[_COUNT] - 1 - j
    later = np.empty((n_later, ROW_LEN))
    for m in range(n_later):
        later[m] = ring[(head + j + 1 + m) % N]
    meta[_COUNT] = j + 1
    start = ring[(head + j) % N]
    t_now = cur[_T]
    cur[_T] = start[_RT]
    cur[_TACC] = start[_RTACC]
    for m in range(56):
        cur[_X0 + m] = start[_RX0 + m]
    _advance(cur, ring, meta, tc)
    code, nis = _apply(cur, ring, meta, tc, z, R)
    if code == BAD_S:
        return code, nis, k
    for m in range(n_later):
        e = later[m]
        _advance(cur, ring, meta, e[_RT])
        if e[_RKIND] == _MEAS:
            ze = e[_RZ0:_RZ0 + 3].copy()
            Re = e[_RR0:_RR0 + 9].copy().reshape((3, 3))
            c2, _ = _apply(cur, ring, meta, e[_RT], ze, Re)
            if c2 == BAD_S:
                return c2, math.nan, k
    _advance(cur, ring, meta, t_now)
    _prune(cur, ring, meta)
    return code, nis, k


@jit_cached
def _start(cur, ring, meta, x0, P0, tb):
    """Initialise from (x0, P0) at time tb <= filter time (``TargetEKF._init_step``'s end)."""
    t_now = cur[_T]
    for k in range(7):
        cur[_X0 + k] = x0[k]
    for i in range(7):
        for j in range(7):
            cur[_P0 + 7 * i + j] = P0[i, j]
    cur[_TACC] = tb
    cur[_INIT] = 1.0
    cur[_T] = tb
    meta[_HEAD] = 0
    meta[_COUNT] = 0
    _push(cur, ring, meta, _INIT_K)
    _advance(cur, ring, meta, t_now)
    _prune(cur, ring, meta)


@jit_cached
def _flush_copy(cur, ring, meta, ticks, out):
    """Run the queued ticks, then out (8, 7) <- [x; P] (row 0 x, rows 1-7 P) if
    initialised. Returns (code, next tick) as :func:`_flush`, NOT_INIT when there is no
    state, plus RESET_FLAG when the ticks ended in a lost-target reset."""
    resets = meta[_RESETS]
    code, k = _flush(cur, ring, meta, ticks, 0)
    if code == FULL:
        return code, k
    flag = RESET_FLAG if meta[_RESETS] != resets else 0
    if cur[_INIT] == 0.0:
        return NOT_INIT + flag, k
    for m in range(7):
        out[0, m] = cur[_X0 + m]
    for i in range(7):
        for j in range(7):
            out[1 + i, j] = cur[_P0 + 7 * i + j]
    return OK + flag, k


@jit_cached
def _state_at(cur, ring, meta, t, out):
    """out (56,) <- [x, P] at a past time t from the last row at or before it, predicted
    to t (not recorded). Returns OK, or OUT_OF_BUFFER when t is outside the history."""
    N = ring.shape[0]
    head = meta[_HEAD]
    if cur[_INIT] == 0.0 or meta[_COUNT] == 0 or t < ring[head, _RT] or t > cur[_T]:
        return OUT_OF_BUFFER
    j = meta[_COUNT] - 1
    while ring[(head + j) % N, _RT] > t:
        j -= 1
    row = ring[(head + j) % N]
    for m in range(56):
        out[m] = row[_RX0 + m]
    if t > row[_RT]:
        _propagate(out, 0, row[_RT], t, cur)
    return OK


# --------------------------------------------------------------------------- pure-function API


def predict(x: np.ndarray, P: np.ndarray, dt: float, q) -> tuple[np.ndarray, np.ndarray]:
    """Compiled :func:`~alight.estimation.ekf.ekf_predict`: x (7,), P (7, 7), dt [s], q (3,).

    Returns new arrays (x, P); the inputs are not modified.
    """
    if not (dt >= 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt: must be finite and >= 0, got {dt!r}")
    st = _flat(x, P)
    qv, qw, qz = (float(e) for e in q)
    _predict_s(st, 0, float(dt), qv, qw, qz)
    return st[:N_X].copy(), st[N_X:].reshape(N_X, N_X).copy()


def update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray,
           gate: float | None = None) -> tuple[np.ndarray, np.ndarray, bool, float]:
    """Compiled :func:`~alight.estimation.ekf.ekf_update`: returns (x, P, accepted, nis).

    x (7,), P (7, 7), z (3,) [m] in W, R (3, 3) [m^2]; ``gate`` NIS threshold (None:
    none). Gated: x, P returned unchanged (as copies). Raises ValueError when the
    innovation covariance is not positive definite.
    """
    st = _flat(x, P)
    z = np.array(z, dtype=np.float64).reshape(3)
    R = np.array(R, dtype=np.float64).reshape(3, 3)
    code, nis = _update_s(st, 0, z, R, math.inf if gate is None else float(gate))
    if code == BAD_S:
        raise ValueError("S: innovation covariance is not positive definite")
    return st[:N_X].copy(), st[N_X:].reshape(N_X, N_X).copy(), code == OK, float(nis)


def _flat(x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """[x (7), P (49, row-major)] as one new float64 array (56,)."""
    st = np.empty(56)
    st[:N_X] = np.asarray(x, dtype=np.float64).reshape(N_X)
    st[N_X:] = np.asarray(P, dtype=np.float64).reshape(N_X * N_X)
    return st


# --------------------------------------------------------------------------- filter

_INF = math.inf
_LOWEST = -1.7976931348623157e308   # the earliest time predict_to accepts (rejects -inf)
_F8 = np.dtype(np.float64)
_SHAPE3 = (3,)


class NumbaTargetEKF(TargetEKF):
    """:class:`~alight.estimation.ekf.TargetEKF` with its steps compiled (module doc).

    Same public interface and results; construct it through
    ``TargetEKF(EKFConfig(backend="numba"))`` (the default) or directly.
    """

    def __new__(cls, config: EKFConfig = EKFConfig()):
        return object.__new__(cls)

    def __init__(self, config: EKFConfig = EKFConfig()):
        self.config = config
        self._h = 1.0 / config.rate_hz
        self._q = config.q
        # writable on purpose: numba compiles a separate version for read-only arrays
        self._R = np.ascontiguousarray(config.R, dtype=np.float64)
        self._gate = chi2_3dof_ppf(config.gate_probability) if config.gate_enabled else None
        cur = np.zeros(CUR_LEN)
        cur[_T] = cur[_TACC] = math.nan
        cur[_H] = self._h
        cur[_QV], cur[_QW], cur[_QZ] = self._q
        cur[_GATE] = _INF if self._gate is None else self._gate
        cur[_LOST] = config.lost_timeout_s
        cur[_DELAY] = config.delay_buffer_s
        self._cur = cur
        rows = int(math.ceil(config.delay_buffer_s * config.rate_hz)) + 2 * _FLUSH_AT + 4 * _MARGIN
        self._ring = np.zeros((max(rows, 64), ROW_LEN))
        self._meta = np.zeros(3, dtype=np.int64)
        self._ticks = array.array("d")   # queued predict_to times, not yet run
        self._tq = _LOWEST                # newest queued time: the filter time once they have run
        self._pending: _Meas | None = None
        self._resets_seen = 0
        self._last_reason: str | None = None

    # ---------------------------------------------------------------- queries
    @property
    def t(self) -> float | None:
        """Filter time [s] (None before the first call)."""
        return self._tq if (self._ticks or not math.isnan(self._cur[_T])) else None

    @property
    def initialised(self) -> bool:
        self._flush()
        return self._cur[_INIT] != 0.0

    @property
    def n_resets(self) -> int:
        """Resets so far (lost target and :meth:`reset`)."""
        self._flush()
        return int(self._meta[_RESETS])

    @property
    def last_reset_reason(self) -> str | None:
        self._flush()
        return self._last_reason

    def estimate(self) -> TargetEstimate | None:
        """The current estimate (copies, read-only), or None while not initialised."""
        out = np.empty((8, 7))
        code, k = _flush_copy(self._cur, self._ring, self._meta, self._ticks, out)
        if k:
            del self._ticks[:k]
        if code != OK:
            while code == FULL:
                self._grow()
                code, k = _flush_copy(self._cur, self._ring, self._meta, self._ticks, out)
                if k:
                    del self._ticks[:k]
            self._note_resets()
            if code & ~RESET_FLAG != OK:
                return None
        out.setflags(write=False)
        x = out[0]
        t3, v, w, vz = x[3:].tolist()
        return _estimate(self._tq, x[:3], t3, v, w, vz, out[1:])

    def estimate_at(self, t: float) -> TargetEstimate | None:
        """As :meth:`alight.estimation.ekf.TargetEKF.estimate_at`."""
        self._flush()
        t = float(t)
        out = np.empty(56)
        if _state_at(self._cur, self._ring, self._meta, t, out) != OK:
            return None
        out.setflags(write=False)
        t3, v, w, vz = out[3:7].tolist()
        return _estimate(t, out[:3], t3, v, w, vz, out[N_X:].reshape(N_X, N_X))

    # ---------------------------------------------------------------- control
    def reset(self, reason: str = "reset requested") -> None:
        """Forget the state; the next two measurements initialise again."""
        self._flush()
        self._cur[_INIT] = 0.0
        self._cur[_TACC] = math.nan
        self._meta[_HEAD] = self._meta[_COUNT] = 0
        self._meta[_RESETS] += 1
        self._resets_seen = int(self._meta[_RESETS])
        self._pending = None
        self._last_reason = reason

    def predict_to(self, t: float) -> None:
        """Advance the filter to time ``t`` [s] in steps of at most ``1 / rate_hz``.

        Raises ValueError for a non-finite ``t`` or one before the filter time.
        Resets (lost target) when ``t`` is more than ``lost_timeout_s`` after the
        last accepted measurement. The steps run at the next read or update (module doc).
        """
        t = float(t)
        if not (self._tq <= t < _INF):
            self._bad_time(t)
        self._tq = t
        ticks = self._ticks
        ticks.append(t)
        if len(ticks) >= _FLUSH_AT:
            self._flush()

    def update(self, t_capture: float, z_W: np.ndarray, R: np.ndarray | None = None) -> UpdateResult:
        """Use the tag position ``z_W`` (3,) [m] in W captured at ``t_capture`` [s].

        ``R`` (3, 3) [m^2]: its covariance (default from the config). As
        :meth:`alight.estimation.ekf.TargetEKF.update`.
        """
        try:
            tc = float(t_capture)
        except (TypeError, ValueError):
            return _result("invalid", f"t_capture: not a number ({t_capture!r})", math.nan)
        if not -_INF < tc < _INF:
            return _result("invalid", f"t_capture: non-finite time {tc!r}", tc)
        z = z_W
        if not (type(z) is np.ndarray and z.shape == _SHAPE3 and z.dtype is _F8):
            try:
                z = np.array(z_W, dtype=np.float64)
            except (TypeError, ValueError):
                return _result("invalid", "z_W: not a numeric array", tc)
            if z.shape != (3,):
                return _result("invalid", f"z_W: expected shape (3,), got {z.shape}", tc)
        if R is None:
            R = self._R
        else:
            R = np.ascontiguousarray(R, dtype=np.float64)
            bad = self._bad_R(R)
            if bad:
                return _result("invalid", f"R: {bad}", tc)
        if tc > self._tq:
            self._tq = tc
            self._ticks.append(tc)
        code, nis, k = _update(self._cur, self._ring, self._meta, self._ticks, tc, z, R)
        if code == OK:                 # the 20 Hz path: every tick ran, no reset, applied
            del self._ticks[:]
            return _result("updated", "applied", tc, nis)
        return self._update_slow(code, nis, k, tc, z, R)

    # ---------------------------------------------------------------- internals
    def _update_slow(self, code, nis, k, tc, z, R) -> UpdateResult:
        if code == INVALID_Z:
            return _result("invalid", f"non-finite measurement: z_W[{k}] = {z[k]!r}", tc)
        while True:
            if k:
                del self._ticks[:k]
            if code != FULL:
                break
            self._grow()
            code, nis, k = _update(self._cur, self._ring, self._meta, self._ticks, tc, z, R)
        self._note_resets()
        code &= ~RESET_FLAG
        if code == OK:
            return _result("updated", "applied", tc, nis)
        if code == NOT_INIT:
            return self._init_step(_Meas(tc, z.copy(), R))
        if code == GATED:
            return _result("gated", f"gated: NIS {nis:.4g} > {self._gate:.4g} (chi-square, 3 dof)", tc, nis)
        if code == TOO_OLD:
            t0 = float(self._ring[self._meta[_HEAD], _RT])
            return _result("too_old", f"captured at t={tc!r} s, before the oldest buffered state "
                           f"(t={t0!r} s; delay_buffer_s = {self.config.delay_buffer_s} s, "
                           "or before initialisation)", tc)
        raise ValueError("S: innovation covariance is not positive definite")

    def _bad_time(self, t: float) -> None:
        if not math.isfinite(t):
            raise ValueError(f"t: non-finite time {t!r}")
        raise ValueError(f"t={t!r} s is before the filter time {self._tq!r} s; the filter does not "
                         "go back (pass delayed measurements to update(t_capture, ...))")

    def _flush(self) -> None:
        """Run the queued predict_to times (one compiled call unless the ring must grow)."""
        ticks = self._ticks
        if not ticks:
            return
        k = 0
        while True:
            code, k = _flush(self._cur, self._ring, self._meta, ticks, k)
            if code != FULL:
                break
            self._grow()
        del ticks[:]
        self._note_resets()

    def _note_resets(self) -> None:
        """Word the reason of a lost-target reset done in compiled code."""
        n = int(self._meta[_RESETS])
        if n != self._resets_seen:
            self._resets_seen = n
            t, t_acc = float(self._cur[_LOST_T]), float(self._cur[_LOST_TACC])
            self._last_reason = (f"lost target: no accepted measurement for {t - t_acc:.3f} s "
                                 f"(> lost_timeout_s = {self.config.lost_timeout_s} s) at t={t!r} s")

    def _grow(self) -> None:
        """Double the ring, unwrapping it so that the oldest row is first."""
        N = self._ring.shape[0]
        head, count = int(self._meta[_HEAD]), int(self._meta[_COUNT])
        new = np.zeros((2 * N, ROW_LEN))
        new[:count] = self._ring[(head + np.arange(count)) % N]
        self._ring = new
        self._meta[_HEAD] = 0

    def _start(self, x0: np.ndarray, P0: np.ndarray, t_b: float) -> None:
        if self._meta[_COUNT] + _MARGIN > self._ring.shape[0]:
            self._grow()
        _start(self._cur, self._ring, self._meta, np.ascontiguousarray(x0, dtype=np.float64),
               np.ascontiguousarray(P0, dtype=np.float64), float(t_b))
