"""Benchmark of the target EKF (alight.estimation.ekf); prints a table.

1. Step time: one predict (dt = 5 ms) + one update of our pure-numpy functions vs
   the same filter on filterpy's stock ``ExtendedKalmanFilter`` (our model plugged
   into its predict/update), measured in the same run on the same inputs.
2. Real-time factor of the 200 Hz filter: ``TargetEKF`` ticked at 200 Hz
   (``predict_to`` + ``estimate`` every tick, an update every 10th) over a 10 m/s,
   20 m radius circle with 20 Hz, 5 cm measurements, vs the filterpy variant
   driven the same way. Measurements are generated before timing.
3. Accuracy on that run: RMSE of the 3-D position and of the speed over every
   200 Hz estimate after a 5 s burn-in, on time (the targets) and, for
   information, with a 60 ms detection delay (applied at capture time, but the
   estimate at t then only holds measurements up to t - 60 ms).
4. For scale: the real-time factor a 200 Hz filter could reach if each tick cost
   only one ``F @ P @ F.T`` on this machine.

Timings are the best of ``--repeat`` runs (the machine may be shared).
Usage: ``python bench/bench_ekf.py [--sim-s 60] [--steps 5000] [--repeat 3] [--seed 0]``
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from alight.estimation import ekf as E
from alight.estimation.ekf import EKFConfig, TargetEKF, ekf_predict, ekf_update

V, RADIUS, SIGMA, MEAS_HZ, BURN_S = 10.0, 20.0, 0.05, 20.0, 5.0


def circle(t: float) -> tuple[np.ndarray, float]:
    """Truth position (3,) [m] and speed [m/s] on the circle at time t [s]."""
    w = V / RADIUS
    return np.array([RADIUS * math.sin(w * t), RADIUS * (1.0 - math.cos(w * t)), 0.0]), V


def best_of(repeat: int, fn) -> float:
    return min(fn() for _ in range(repeat))


def bench_steps(steps: int, repeat: int, rng: np.random.Generator) -> tuple[float, float]:
    """Seconds per predict+update: (ours, filterpy)."""
    cfg = EKFConfig()
    q, R = cfg.q, cfg.R
    x0 = np.array([0.0, 0.0, 0.0, 0.3, 10.0, 0.5, 0.0])
    P0 = np.diag([0.01, 0.01, 0.01, 0.01, 0.1, 0.01, 0.01])
    zs = [x0[:3] + rng.normal(0, SIGMA, 3) for _ in range(steps)]
    dt = 1.0 / cfg.rate_hz

    def ours():
        x, P = x0, P0
        t0 = time.perf_counter()
        for z in zs:
            x, P = ekf_predict(x, P, dt, q)
            x, P, _ = ekf_update(x, P, z, R)
        return (time.perf_counter() - t0) / steps

    def theirs():
        f = E.FilterpyTargetEKF(q, R=R, x=x0, P=P0)
        t0 = time.perf_counter()
        for z in zs:
            f.predict(dt)
            f.update(z)
        return (time.perf_counter() - t0) / steps

    return best_of(repeat, ours), best_of(repeat, theirs)


def floor_matmul(steps: int) -> float:
    """Seconds for the single operation every covariance predict needs, F @ P @ F.T."""
    F, P = np.eye(7), np.eye(7)
    t0 = time.perf_counter()
    for _ in range(steps):
        F @ P @ F.T
    return (time.perf_counter() - t0) / steps


def make_measurements(sim_s: float, rng: np.random.Generator):
    h = 1.0 / 200.0
    n = int(round(sim_s / h))
    every = int(round(200.0 / MEAS_HZ))
    return n, h, {k: circle(k * h)[0] + rng.normal(0, SIGMA, 3) for k in range(every, n + 1, every)}


def run_ours(n, h, meas, delay_ticks=0, collect=False):
    """Drive TargetEKF at 200 Hz; measurement k delivered delay_ticks later. Returns (wall s, errors)."""
    f = TargetEKF()
    errs = []
    inbox = {}
    for k, z in meas.items():
        inbox[k + delay_ticks] = (k * h, z)
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        t = k * h
        f.predict_to(t)
        m = inbox.get(k)
        if m is not None:
            f.update(m[0], m[1])
        e = f.estimate()
        if collect and e is not None and t > BURN_S:
            p, v = circle(t)
            errs.append((float(np.sum((e.p_W - p) ** 2)), (e.v - v) ** 2))
    wall = time.perf_counter() - t0
    return wall, np.array(errs)


def run_filterpy(n, h, meas):
    """The filterpy variant driven the same way (initialised at the truth, no gating)."""
    cfg = EKFConfig()
    x0 = np.array([0.0, 0.0, 0.0, 0.0, V, V / RADIUS, 0.0])
    f = E.FilterpyTargetEKF(cfg.q, R=cfg.R, x=x0, P=np.eye(7) * 0.1)
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        f.predict(h)
        z = meas.get(k)
        if z is not None:
            f.update(z)
        _ = f.x.copy(), f.P.copy()   # what estimate() hands out
    return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sim-s", type=float, default=60.0, help="simulated seconds for sections 2-3")
    ap.add_argument("--steps", type=int, default=5000, help="predict+update steps for section 1")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats (best is kept)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)

    ours_s, fp_s = bench_steps(a.steps, a.repeat, rng)
    n, h, meas = make_measurements(a.sim_s, rng)
    wall_ours = best_of(a.repeat, lambda: run_ours(n, h, meas)[0])
    wall_fp = best_of(a.repeat, lambda: run_filterpy(n, h, meas))
    _, err = run_ours(n, h, meas, collect=True)
    _, err_d = run_ours(n, h, meas, delay_ticks=12, collect=True)   # 60 ms detection latency
    rtf_ours, rtf_fp = a.sim_s / wall_ours, a.sim_s / wall_fp
    rtf_floor = 1.0 / (200.0 * best_of(a.repeat, lambda: floor_matmul(2000)))
    pos, spd = math.sqrt(err[:, 0].mean()), math.sqrt(err[:, 1].mean())
    pos_d, spd_d = math.sqrt(err_d[:, 0].mean()), math.sqrt(err_d[:, 1].mean())

    print(f"alight target EKF benchmark  (python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.machine()}, seed {a.seed}, sim {a.sim_s:g} s, best of {a.repeat})")
    rows = [
        ("predict+update step [us]", f"{ours_s * 1e6:.1f}", f"{fp_s * 1e6:.1f}", f"{fp_s / ours_s:.2f}x faster", "-"),
        ("real-time factor, 200 Hz", f"{rtf_ours:,.0f}x", f"{rtf_fp:,.0f}x", f"{rtf_ours / rtf_fp:.2f}x",
         ">= 5,000x " + ("ok" if rtf_ours >= 5000 else "MISSED")),
        ("position RMSE [m]", f"{pos:.4f}", "-", "-", "< 0.05 " + ("ok" if pos < 0.05 else "MISSED")),
        ("speed RMSE [m/s]", f"{spd:.4f}", "-", "-", "< 0.2 " + ("ok" if spd < 0.2 else "MISSED")),
        ("position RMSE, 60 ms delay [m]", f"{pos_d:.4f}", "-", "-", "info"),
        ("speed RMSE, 60 ms delay [m/s]", f"{spd_d:.4f}", "-", "-", "info"),
        ("RTF bound: one F@P@F.T per tick", f"{rtf_floor:,.0f}x", "-", "-", "info"),
    ]
    head = ("metric", "ours", "filterpy EKF", "ours vs filterpy", "target")
    w = [max(len(r[i]) for r in rows + [head]) for i in range(5)]
    line = "  ".join("{:<%d}" % x for x in w)
    print(line.format(*head))
    print(line.format(*("-" * x for x in w)))
    for r in rows:
        print(line.format(*r))
    print(f"circle: {V} m/s, radius {RADIUS} m; measurements {MEAS_HZ:g} Hz, sigma {SIGMA} m per axis; "
          f"RMSE over 200 Hz estimates after {BURN_S:g} s")


if __name__ == "__main__":
    main()
