"""The target EKF's arithmetic and bookkeeping, written once, as kernels over flat float buffers.

Every formula of the filter lives here: the arc terms, the mean step and its Jacobian
entries, the closed-form Van Loan process noise, the sparse ``F P F^T``, the gated
Joseph update, the SPD repair, and the history of steps with its delayed-measurement
replay. :mod:`alight.estimation.ekf` runs them two ways (``EKFConfig.backend``):

* interpreted: these plain functions on Python lists of floats (no numba import, no
  compile; lists because CPython reads and writes their items ~3x faster than numpy
  scalars); the pure functions ``ekf_predict``, ``ekf_update``, ``transition`` and
  ``process_noise_Q`` of :mod:`~alight.estimation.ekf` always run this way;
* compiled: the same source compiled by numba (:mod:`alight.estimation.compiled`) on
  float64 / int64 numpy arrays.

So a kernel only indexes its buffers, moves ranges with :func:`copy_range`, copies a slice
(``a[i:j].copy()``: a list slice and an array view both support it) and takes every
temporary from a scratch region of its buffer: nothing here may depend on which of the
two container types it was given. This module must not import numba.

Buffers (offsets are module constants)

* a *block* ``s[o:o + BLOCK]``: ``[x (7), P (49, row-major), z (3), R (9, row-major),
  scratch (63)]``; predict touches ``x, P`` only, the update reads ``z, R`` and uses the
  scratch;
* ``cur`` (CUR_LEN,): the filter's block at offset 0, then ``[t, t_acc, initialised,
  t and t_acc of the last lost-target reset, h, q_v, q_omega, q_vz, gate,
  lost_timeout_s, delay_buffer_s, q_frame (horizontal, vertical)]``; ``t``/``t_acc`` are NaN for None, ``gate`` +inf
  when gating is off;
* ``ring`` (rows * ROW_LEN,): the history, a circular buffer of rows ``[t, t_acc, kind,
  x, P, z, R]`` (the state right after each step, and the measurement of an update
  row); the ``count`` rows in use start at row ``head``, oldest first (:func:`row_at`).
  When ``count + MARGIN`` rows do not fit, the entry points return FULL and the caller
  grows ``ring`` (rows unwrapped to the front) and calls again;
* ``meta`` (3,) ints ``[head, count, resets]``; ``ticks``: queued ``predict_to`` times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..frames import wrap_angle

# block layout
N_XP = 56                     # x (7) + P (49)
Z_AT, R_AT, W_AT = 56, 59, 68  # z (3), R (9), scratch (63): K (21), M (21), rows 0-2 of P (21)
BLOCK = 131
# cur layout after the block
T, TACC, INIT, LOST_T, LOST_TACC, H, QV, QW, QZ, GATE, LOST, DELAY, QFH, QFZ = range(BLOCK, BLOCK + 14)
CUR_LEN = BLOCK + 14
# ring rows: [t, t_acc, kind] then cur[0:68] (x, P, z, R)
ROW_LEN = 71
PREDICT, MEAS, INIT_ROW = 0.0, 1.0, 2.0
# meta layout
HEAD, COUNT, RESETS = 0, 1, 2
# return codes
OK, GATED, BAD_S, NOT_INIT, TOO_OLD, FULL, OUT_OF_BUFFER, INVALID_Z = 0, 1, 2, 3, 4, 5, 6, 7
RESET_FLAG = 16
MARGIN = 8           # free rows a call may use beyond its queued ticks (a replay adds at most 2)
FLUSH_AT = 64        # queued predict_to calls before they are run


def ring_rows(delay_buffer_s: float, rate_hz: float) -> int:
    """Initial history rows: the delay buffer's steps, two full tick queues and margins (it
    grows when a call could overflow it). Small on purpose: the ring is walked at every
    step, and a larger one measurably slows the compiled loop (cache)."""
    return int(math.ceil(delay_buffer_s * rate_hz)) + 2 * FLUSH_AT + 4 * MARGIN


# --------------------------------------------------------------------------- copies


def copy_range(dst, d, src, s, n):
    """``dst[d:d+n] = src[s:s+n]`` for ranges that do not overlap.

    The one kernel with a second form: numba's slice assignment costs ~20 ns more per
    history row than a loop, a Python loop ~3 us more than the slice, so the compiled
    backend replaces this with :func:`alight.estimation.compiled.copy_forward`.
    """
    dst[d:d + n] = src[s:s + n]


# --------------------------------------------------------------------------- model


def arc_terms(a):
    """``s1 = sin(a)/a``, ``c1 = (1 - cos a)/a`` and their derivatives in ``a``.

    Below |a| = 0.1 the closed forms lose digits to cancellation (``a cos a - sin a``
    is O(a^3)), so Taylor series are used; truncation error < 1e-17 there.
    """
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


def mean_step(s, o, dt):
    """x = ``s[o:o+7]`` <- f(x, dt) in place (the exact arc; ``ekf.transition``'s doc).

    Returns ``(c, sn, v)`` (cos, sin of theta and v at the prior state, for the process
    noise) and the non-trivial Jacobian entries ``(f03, f04, f05, f13, f14, f15)``;
    the others are the identity, ``F[2, 6] = F[3, 5] = dt``.
    """
    th, v = s[o + 3], s[o + 4]
    c, sn = math.cos(th), math.sin(th)
    a = s[o + 5] * dt
    s1, c1, ds1, dc1 = arc_terms(a)
    A = dt * (c * s1 - sn * c1)
    B = dt * (sn * s1 + c * c1)
    vdt2 = v * dt * dt
    s[o] += v * A
    s[o + 1] += v * B
    s[o + 2] += s[o + 6] * dt
    s[o + 3] = wrap_angle(th + a)
    return c, sn, v, -v * B, A, vdt2 * (c * ds1 - sn * dc1), v * A, B, vdt2 * (sn * ds1 + c * dc1)


#: Flat offsets, in a row-major 7 x 7, of Q's diagonal and of its non-zero off-diagonal
#: pairs (i, j), (j, i): (0, 1), (0, 3), (0, 4), (0, 5), (1, 3), (1, 4), (1, 5), (2, 6), (3, 5).
_Q_DIAG = (0, 8, 16, 24, 32, 40, 48)
_Q_PAIRS = ((1, 7), (3, 21), (4, 28), (5, 35), (10, 22), (11, 29), (12, 36), (20, 44), (26, 38))


def add_process_noise(s, p, c, sn, v, dt, qv, qw, qz, qfh, qfz):
    """Add the discrete process noise Q over ``dt`` to the row-major 7 x 7 ``s[p:p+49]``.

    c, sn: cos, sin of theta and v at the start of the step; qv, qw, qz the
    intensities; qfh, qfz the frame-motion intensities (white velocity on x, y and on z).
    Derivation (Wiener-process moments) in ``ekf.process_noise_Q``.
    """
    d2 = dt * dt
    d3 = d2 * dt
    a11 = qv * d3 / 3.0                # along-track variance (n_v)
    n22 = qw * v * v * d3 * d2 / 20.0  # cross-track variance (n_omega)
    pv = qv * d2 / 2.0
    pth = qw * v * d2 * d2 / 8.0
    pw = qw * v * d3 / 6.0
    diag = (c * c * a11 + sn * sn * n22 + qfh * dt, sn * sn * a11 + c * c * n22 + qfh * dt,
            qz * d3 / 3.0 + qfz * dt, qw * d3 / 3.0,
            qv * dt, qw * dt, qz * dt)
    off = (c * sn * (a11 - n22), -sn * pth, c * pv, -sn * pw, c * pth, sn * pv, c * pw,
           qz * d2 / 2.0, qw * d2 / 2.0)
    for k in range(7):
        s[p + _Q_DIAG[k]] += diag[k]
    for k in range(9):
        i, j = _Q_PAIRS[k]
        s[p + i] += off[k]
        s[p + j] += off[k]


def predict_block(s, o, dt, qv, qw, qz, qfh, qfz):
    """In place on ``s[o:o+56] = [x, P]``: ``x <- f(x, dt)``, ``P <- F P F^T + Q(x_prior, dt)``.

    ``F`` is the identity plus entries (0, 3..5), (1, 3..5), (2, 6), (3, 5), so ``F P``
    changes rows 0-3 only and ``(F P) F^T`` columns 0-3 only; row/column 3 is updated
    after rows/columns 0 and 1, which read its old value. Not symmetrised: it is
    symmetric to rounding and every update symmetrises.
    """
    c, sn, v, f03, f04, f05, f13, f14, f15 = mean_step(s, o, dt)
    p = o + 7
    for q in range(p, p + 7):          # F P: rows 0..3; q is (row 0, column j)
        p3, p4, p5, p6 = s[q + 21], s[q + 28], s[q + 35], s[q + 42]
        s[q] += f03 * p3 + f04 * p4 + f05 * p5
        s[q + 7] += f13 * p3 + f14 * p4 + f15 * p5
        s[q + 14] += dt * p6
        s[q + 21] = p3 + dt * p5
    for r in range(p, p + 49, 7):      # (F P) F^T: columns 0..3; r is (row i, column 0)
        m3, m4, m5, m6 = s[r + 3], s[r + 4], s[r + 5], s[r + 6]
        s[r] += f03 * m3 + f04 * m4 + f05 * m5
        s[r + 1] += f13 * m3 + f14 * m4 + f15 * m5
        s[r + 2] += dt * m6
        s[r + 3] = m3 + dt * m5
    add_process_noise(s, p, c, sn, v, dt, qv, qw, qz, qfh, qfz)


# --------------------------------------------------------------------------- update


def update_block(s, o, gate):
    """Gated Joseph update with ``H = [I3 0]``, in place on the block at ``o``; (code, nis).

    code OK (applied), GATED (``nis > gate``; untouched) or BAD_S (innovation
    covariance not positive definite, by its leading minors; untouched). ``S^-1`` by
    cofactors of the upper triangle of ``S = P[:3, :3] + R``, ``K = P[:, :3] S^-1``.
    """
    p, z, r = o + 7, o + Z_AT, o + R_AT
    y0, y1, y2 = s[z] - s[o], s[z + 1] - s[o + 1], s[z + 2] - s[o + 2]
    a = s[p] + s[r]
    b = s[p + 1] + s[r + 1]
    c = s[p + 2] + s[r + 2]
    e = s[p + 8] + s[r + 4]
    f = s[p + 9] + s[r + 5]
    i = s[p + 16] + s[r + 8]
    A_ = e * i - f * f
    Bc = c * f - b * i
    C = b * f - c * e
    det = a * A_ + b * Bc + c * C
    if not (a > 0.0 and a * e - b * b > 0.0 and det > 0.0):
        return BAD_S, math.nan
    ri = 1.0 / det
    S00, S01, S02 = A_ * ri, Bc * ri, C * ri
    S11, S12, S22 = (a * i - c * c) * ri, (b * c - a * f) * ri, (a * e - b * b) * ri
    u0 = y0 * S00 + y1 * S01 + y2 * S02
    u1 = y0 * S01 + y1 * S11 + y2 * S12
    u2 = y0 * S02 + y1 * S12 + y2 * S22
    nis = u0 * y0 + u1 * y1 + u2 * y2
    if nis > gate:
        return GATED, nis
    _gain(s, o, (S00, S01, S02, S11, S12, S22), (a, b, c, e, f, i), (u0, u1, u2))
    _joseph(s, o)
    return OK, nis


def _gain(s, o, Si, S, u):
    """K = P[:, :3] S^-1 and M = K S - P[:, :3] into the scratch; x <- x + K y = x + P[:, :3] u.

    Si, S: upper triangles (00, 01, 02, 11, 12, 22) of S^-1 and S; u = S^-1 y. M is
    zero for the optimal gain, up to rounding: the Joseph form (:func:`_joseph`) uses
    it to stay correct for the gain as computed.
    """
    S00, S01, S02, S11, S12, S22 = Si
    a, b, c, e, f, i = S
    u0, u1, u2 = u
    w = o + W_AT
    for q in range(7):
        g = o + 7 + 7 * q
        r0, r1, r2 = s[g], s[g + 1], s[g + 2]            # P[q, :3]
        k0 = r0 * S00 + r1 * S01 + r2 * S02
        k1 = r0 * S01 + r1 * S11 + r2 * S12
        k2 = r0 * S02 + r1 * S12 + r2 * S22
        s[o + q] += r0 * u0 + r1 * u1 + r2 * u2
        h = w + 3 * q
        s[h], s[h + 1], s[h + 2] = k0, k1, k2
        s[h + 21] = k0 * a + k1 * b + k2 * c - r0
        s[h + 22] = k0 * b + k1 * e + k2 * f - r1
        s[h + 23] = k0 * c + k1 * f + k2 * i - r2
    s[o + 3] = wrap_angle(s[o + 3])


def _joseph(s, o):
    """P <- (I-KH) P (I-KH)^T + K R K^T, exactly symmetric, from K and M in the scratch.

    With T = (I - K H) P = P - K P[:3, :]: ``(I-KH) P (I-KH)^T = T - T[:, :3] K^T`` and
    ``T[:, :3] = P[:, :3] - K (S - R)``, so the Joseph form is ``T + M K^T`` with
    M = K S - P[:, :3]. The upper triangle is computed and mirrored (the
    symmetrisation); rows 0-2 of the prior P are copied first because the loop
    overwrites them while later rows still read them.
    """
    p, w = o + 7, o + W_AT
    p3 = w + 42
    copy_range(s, p3, s, p, 21)
    for q in range(7):
        h, rq = w + 3 * q, p + 7 * q
        k0, k1, k2 = s[h], s[h + 1], s[h + 2]
        m0, m1, m2 = s[h + 21], s[h + 22], s[h + 23]
        for j in range(q, 7):
            kj, pj = w + 3 * j, p3 + j
            val = (s[rq + j] - (k0 * s[pj] + k1 * s[pj + 7] + k2 * s[pj + 14])
                   + (m0 * s[kj] + m1 * s[kj + 1] + m2 * s[kj + 2]))
            s[rq + j] = val
            s[p + 7 * j + q] = val


def repair_spd(s, o):
    """P = ``s[o+7:o+56]`` kept if a Cholesky factorisation (of its lower triangle, in the
    scratch) succeeds, else its eigenvalues are floored (a rare rounding repair).
    Returns True if repaired."""
    p, L = o + 7, o + W_AT
    for j in range(7):
        lj = L + 7 * j                    # row j of the factor
        d = s[p + 8 * j]
        for k in range(lj, lj + j):
            d -= s[k] * s[k]
        if not d > 0.0:       # also catches NaN, as LAPACK's potrf does
            _floor_eigenvalues(s, p)
            return True
        ljj = math.sqrt(d)
        s[lj + j] = ljj
        for i in range(j + 1, 7):
            li = L + 7 * i
            sm = s[p + 7 * i + j]
            for k in range(j):
                sm -= s[li + k] * s[lj + k]
            s[li + j] = sm / ljj
    return False


def _floor_eigenvalues(s, p):
    """The row-major 7 x 7 ``s[p:p+49]`` <- V max(w, 1e-12 max(w)) V^T of its symmetric part."""
    P = np.asarray(s[p:p + 49]).copy().reshape((7, 7))
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    floor = 1e-12 * max(np.max(w), 1e-12)
    for k in range(7):
        w[k] = max(w[k], floor)
    Pn = (V * w) @ V.T
    for i in range(7):
        for j in range(7):
            s[p + 7 * i + j] = float(Pn[i, j])


# --------------------------------------------------------------------------- history


def propagate(s, o, t0, t1, cur):
    """Predict ``s[o:o+56] = [x, P]`` from t0 to t1 in n equal steps of at most h (from cur)."""
    h = cur[H]
    span = t1 - t0
    if span <= h * (1.0 + 1e-9):      # the usual 200 Hz tick: one step
        predict_block(s, o, span, cur[QV], cur[QW], cur[QZ], cur[QFH], cur[QFZ])
        return
    n = math.ceil(span / h - 1e-9)
    dt = span / n
    for _ in range(n):
        predict_block(s, o, dt, cur[QV], cur[QW], cur[QZ], cur[QFH], cur[QFZ])


def row_at(meta, i, n):
    """Offset in the ring (n rows) of the i-th row in use, 0 the oldest; i < n."""
    r = meta[HEAD] + i
    if r >= n:
        r -= n
    return r * ROW_LEN


def push(cur, ring, meta, kind):
    """Append the current state (and measurement slot) as a history row of ``kind``."""
    b = row_at(meta, meta[COUNT], len(ring) // ROW_LEN)
    ring[b] = cur[T]
    ring[b + 1] = cur[TACC]
    ring[b + 2] = kind
    copy_range(ring, b + 3, cur, 0, ROW_LEN - 3)
    meta[COUNT] += 1


def prune(cur, ring, meta):
    """Drop history older than ``delay_buffer_s``, keeping the last row at or before it."""
    n = len(ring) // ROW_LEN
    t_keep = cur[T] - cur[DELAY]
    while meta[COUNT] > 1 and ring[row_at(meta, 1, n)] <= t_keep:
        h = meta[HEAD] + 1
        meta[HEAD] = h if h < n else 0
        meta[COUNT] -= 1


def advance(cur, ring, meta, t):
    """Predict to t and record it, without the lost-target check."""
    if t > cur[T]:
        propagate(cur, 0, cur[T], t, cur)
        cur[T] = t
        push(cur, ring, meta, PREDICT)


def apply(cur, ring, meta, t):
    """Update with the measurement slot at the filter time (== t) and record it; (code, nis)."""
    code, nis = update_block(cur, 0, cur[GATE])
    if code == BAD_S:
        return code, nis
    if code == OK:
        repair_spd(cur, 0)
        cur[TACC] = t
    push(cur, ring, meta, MEAS)
    return code, nis


def lose(cur, meta, t):
    """Lost-target reset at t: forget the state and history; keep t and t_acc for the message."""
    cur[LOST_T] = t
    cur[LOST_TACC] = cur[TACC]
    cur[INIT] = 0.0
    cur[TACC] = math.nan
    cur[T] = t
    meta[HEAD] = 0
    meta[COUNT] = 0
    meta[RESETS] += 1


def run_ticks(cur, ring, meta, ticks, k0):
    """Run the queued ``predict_to`` times ``ticks[k0:]``; returns (code, next k).

    Per tick, exactly ``predict_to`` after its argument checks (done when queued):
    first time, not initialised or same time -> set the time; lost target
    (``t - t_acc > lost_timeout_s``) -> reset; otherwise predict, record, prune.
    Returns FULL before a tick that would overflow the ring (the caller grows it and
    calls again from ``k``).
    """
    cap = len(ring) // ROW_LEN
    n = len(ticks)
    for k in range(k0, n):
        t = ticks[k]
        if math.isnan(cur[T]) or cur[INIT] == 0.0 or t == cur[T]:
            cur[T] = t
            continue
        if t - cur[TACC] > cur[LOST]:
            lose(cur, meta, t)
            continue
        if meta[COUNT] + MARGIN > cap:
            return FULL, k
        propagate(cur, 0, cur[T], t, cur)
        cur[T] = t
        push(cur, ring, meta, PREDICT)
        if ring[row_at(meta, 1, cap)] <= t - cur[DELAY]:   # the prune test, inlined
            prune(cur, ring, meta)
    return OK, n


def replay(cur, ring, meta, tc):
    """Rewind to the last row at or before tc, apply the measurement slot there, then
    re-run every later step and measurement (re-gating them); (code, nis)."""
    n, count = len(ring) // ROW_LEN, meta[COUNT]
    j = count - 1
    while ring[row_at(meta, j, n)] > tc:
        j -= 1
    n_later = count - 1 - j
    later = ring[0:n_later * ROW_LEN].copy()      # a buffer of the ring's kind, filled here
    for m in range(n_later):
        copy_range(later, m * ROW_LEN, ring, row_at(meta, j + 1 + m, n), ROW_LEN)
    meta[COUNT] = j + 1
    b = row_at(meta, j, n)
    t_now = cur[T]
    cur[T] = ring[b]
    cur[TACC] = ring[b + 1]
    copy_range(cur, 0, ring, b + 3, N_XP)
    advance(cur, ring, meta, tc)
    code, nis = apply(cur, ring, meta, tc)
    if code == BAD_S:
        return code, nis
    for e in range(0, len(later), ROW_LEN):
        advance(cur, ring, meta, later[e])
        if later[e + 2] == MEAS:
            copy_range(cur, Z_AT, later, e + 3 + Z_AT, W_AT - Z_AT)
            if apply(cur, ring, meta, later[e])[0] == BAD_S:
                return BAD_S, math.nan
    advance(cur, ring, meta, t_now)
    prune(cur, ring, meta)
    return code, nis


def measure(cur, ring, meta, ticks, tc, z, R):
    """Run the queued ticks, then use the measurement z (3,) [m], R (9,) [m^2] captured at tc.

    Returns (code, nis, next tick): FULL (nothing done past ``next tick``; grow and
    call again), NOT_INIT (the caller initialises), TOO_OLD, BAD_S, GATED or OK;
    INVALID_Z (nothing done; ``next tick`` is the index of the non-finite entry);
    ``NOT_INIT + RESET_FLAG`` when the ticks ended in a lost-target reset. R is
    checked by the caller. A capture time before the filter time is applied by
    re-running the history (:func:`replay`).
    """
    for i in range(3):
        if not math.isfinite(z[i]):
            return INVALID_Z, math.nan, i
    resets = meta[RESETS]
    code, k = run_ticks(cur, ring, meta, ticks, 0)
    if code == FULL:
        return FULL, math.nan, k
    if meta[RESETS] != resets:     # a lost-target reset while running the ticks
        return NOT_INIT + RESET_FLAG, math.nan, k
    if cur[INIT] == 0.0:
        return NOT_INIT, math.nan, k
    if meta[COUNT] + MARGIN > len(ring) // ROW_LEN:
        return FULL, math.nan, k
    if tc < ring[meta[HEAD] * ROW_LEN]:
        return TOO_OLD, math.nan, k
    copy_range(cur, Z_AT, z, 0, 3)
    copy_range(cur, R_AT, R, 0, 9)
    if tc == cur[T]:
        code, nis = apply(cur, ring, meta, tc)
    else:
        code, nis = replay(cur, ring, meta, tc)
    return code, nis, k


def start(cur, ring, meta, xP, tb):
    """Initialise from ``xP`` (56,) = [x0, P0] at time tb <= filter time: the history
    restarts there and is replayed to the filter time. The ring must hold 2 rows."""
    t_now = cur[T]
    copy_range(cur, 0, xP, 0, N_XP)
    cur[TACC] = tb
    cur[INIT] = 1.0
    cur[T] = tb
    meta[HEAD] = 0
    meta[COUNT] = 0
    push(cur, ring, meta, INIT_ROW)
    advance(cur, ring, meta, t_now)
    prune(cur, ring, meta)


def state_at(cur, ring, meta, t, out):
    """out (56,) <- [x, P] at a past time t from the last row at or before it, predicted
    to t (not recorded). Returns OK, or OUT_OF_BUFFER when t is outside the history."""
    n, count = len(ring) // ROW_LEN, meta[COUNT]
    if cur[INIT] == 0.0 or count == 0 or not ring[meta[HEAD] * ROW_LEN] <= t <= cur[T]:
        return OUT_OF_BUFFER
    j = count - 1
    while ring[row_at(meta, j, n)] > t:
        j -= 1
    b = row_at(meta, j, n)
    copy_range(out, 0, ring, b + 3, N_XP)
    if t > ring[b]:
        propagate(out, 0, ring[b], t, cur)
    return OK


#: Every kernel, for numba to register (callees before callers is not required).
KERNELS = (copy_range, arc_terms, mean_step, add_process_noise, predict_block, update_block, _gain, _joseph,
           repair_spd, _floor_eigenvalues, propagate, row_at, push, prune, advance, apply, lose, run_ticks, replay,
           measure, start, state_at)
#: The kernels the filter calls from Python: what the compiled backend compiles.
ENTRY_POINTS = ("run_ticks", "measure", "start", "state_at")


# --------------------------------------------------------------------------- kernel sets


@dataclass(frozen=True)
class KernelSet:
    """One way to run the kernels: the entry points and the containers they run on.

    ``vector(n)``: n zero floats; ``index(n)``: n zero ints; ``vec(a)``: a float64
    numpy array (1-D, C order, writable) as the kernels' float container.
    """

    name: str
    run_ticks: Callable
    measure: Callable
    start: Callable
    state_at: Callable
    vector: Callable
    index: Callable
    vec: Callable


def _floats(n: int) -> list:
    return [0.0] * n


def _ints(n: int) -> list:
    return [0] * n


#: The interpreted kernels: these functions, on Python lists.
PYTHON = KernelSet("python", run_ticks, measure, start, state_at, _floats, _ints, np.ndarray.tolist)
