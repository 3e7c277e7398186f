"""The platform's forward acceleration: the window slope of the EKF's speed against the
kinematic filters (order 2, constant acceleration; order 3, constant jerk) on the tag
positions, on synthetic tracks.

A platform drives stop-and-go (raised-cosine speed, 10 m/s peak, 8 s period: up to
3.9 m/s^2 and 3.1 m/s^3) or straight at constant speed; tag positions are measured at
20 Hz with white noise (``--sigma``, per axis) and go through the paper's 7-state EKF
(200 Hz predict) and both acceleration estimators, fed exactly as the closed loop feeds
them (once per accepted measurement). Printed per estimator, after a 2 s start:

* ``a rmse``: RMS error of the acceleration at the measurement times [m/s^2];
* ``hold 0.5 s``: RMS position error [m] of the closed loop's blind prediction 0.5 s
  after a measurement (the EKF's position and speed, the acceleration held:
  ``TargetState.accelerated``) against the truth: what a final descent that loses the
  tag for its last 0.5 s aims at; ``speed`` the same for the speed [m/s];
* ``nonzero``: on the constant-speed track, the fraction of measurements at which a
  (phantom) acceleration was reported.
``k``: the kinematic filter's ``kinematic_significance`` (2: an estimate within 2 posterior
standard deviations of 0 reads 0; 0, the default: none).
The baselines in the same run: no acceleration (the constant-speed hold) and the truth's
acceleration at the measurement time (an oracle). Last, a braking ONSET: 10 m/s, then a
jerk of -3 m/s^3 from t = 5 s; the kinematic filter's mean estimate 0.4, 0.8, 1.0 and 2.0 s
into it (true -1.2, -2.4, -3.0, -6.0 m/s^2) over 20 seeds, per jerk intensity.

    .venv/bin/python bench/bench_acceleration.py [--sigma 0.03] [--seconds 60] [--jerk 1,3,10,30] [--snap 10,30,100]

``--snap``: the constant-jerk filter (``kinematic_order = 3``) at these snap intensities beside them.
``--models``: the kinematic filters (order 2, q_j 10; order 3, q_s 10: the loop's default
since 2026-12-22) weighed by the probability that the platform accelerates at all
(``model_weighting``, the loop's default) beside the others, in both tables; every other
kinematic row is unweighted, and each row names its order. ``--hold``:
the blind prediction's length [s] (0.5).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from alight.control.pid import TargetState
from alight.estimation.acceleration import AccelerationConfig, AlongTrackAcceleration, KinematicAcceleration
from alight.estimation.ekf import EKFConfig, TargetEKF
from alight.scenes import motion as _motion


def _track(profile: str, seconds: float):
    cfg = _motion.MotionConfig(profile=profile, speed=10.0)
    t = np.round(np.arange(0.0, seconds, 0.05), 9)
    return cfg, t, _motion.trajectory(cfg, t)


def _run(profile: str, seconds: float, sigma: float, estimators: dict, seed: int, hold: float = 0.5):
    """Per estimator: a errors, hold position errors, hold speed errors, nonzero flags."""
    cfg, t, states = _track(profile, seconds)
    rng = np.random.default_rng(seed)
    ekf = TargetEKF(EKFConfig())
    later = {round(s.t, 9): s for s in states}
    out = {k: ([], [], [], []) for k in estimators}
    R = np.eye(3) * sigma ** 2
    for k, (tk, s) in enumerate(zip(t, states)):
        z = np.array([s.x, s.y, 0.5]) + rng.normal(0.0, sigma, 3)
        if k and ekf.initialised:
            for j in range(1, 11):   # 200 Hz prediction between the 20 Hz measurements
                ekf.predict_to(tk - 0.05 + 0.005 * j)
        res = ekf.update(float(tk), z, R)
        est = ekf.estimate()
        if not res.accepted or est is None:
            continue
        a_true = _motion.acceleration(cfg, float(tk))
        for name, e in estimators.items():
            a, _ = e(float(tk), est, z, var=sigma ** 2, a_true=a_true)
            if tk < 2.0:
                continue
            errs = out[name]
            errs[0].append(a - a_true)
            errs[3].append(a != 0.0)
            fut = later.get(round(float(tk) + hold, 9))
            if fut is not None:
                pred = TargetState.from_estimate(est, a).predict(hold, accelerate=True, hold_s=2.0)
                errs[1].append(float(np.hypot(pred.p_W[0] - fut.x, pred.p_W[1] - fut.y)))
                errs[2].append(float(pred.v - fut.v))
    return out


def _estimators(jerks, snaps=(), models=False):
    def window():
        w = AlongTrackAcceleration(AccelerationConfig())
        return lambda t, est, z, var, a_true: (w.update(t, est.v), None)

    def kinematic(q, sig):
        k = KinematicAcceleration(AccelerationConfig(method="kinematic", jerk_psd=q, kinematic_significance=sig,
                                                     kinematic_order=2, model_weighting=False))
        return lambda t, est, z, var, a_true: (k.add(t, z, est.theta, var), None)

    make = {"constant speed (a = 0)": lambda: (lambda *a, **kw: (0.0, None)),
            "oracle (true a)": lambda: (lambda t, est, z, var, a_true: (a_true, None)),
            "window (slope of the EKF speed)": window}
    for q in jerks:
        for sig in (2.0, 0.0):
            make[f"kinematic q_j={q:g}, k={sig:g}"] = (lambda q=q, sig=sig: kinematic(q, sig))

    def constant_jerk(q):
        k = KinematicAcceleration(AccelerationConfig(method="kinematic", kinematic_order=3, snap_psd=q,
                                                     model_weighting=False))
        return lambda t, est, z, var, a_true: (k.add(t, z, est.theta, var), None)

    for q in snaps:
        make[f"kinematic order 3 q_s={q:g}"] = (lambda q=q: constant_jerk(q))

    def weighted(order):
        k = KinematicAcceleration(AccelerationConfig(method="kinematic", kinematic_order=order, jerk_psd=10.0,
                                                     snap_psd=10.0, model_weighting=True))
        return lambda t, est, z, var, a_true: (k.add(t, z, est.theta, var), None)

    if models:
        make["kinematic q_j=10, weighted"] = lambda: weighted(2)
        make["order 3 q_s=10, weighted"] = lambda: weighted(3)
    return make


def _onset(jerks, sigma: float, seeds: int = 20, snaps=(), models=False) -> None:
    print(f"braking onset (jerk -3 m/s^3 from 10 m/s), sigma {sigma} m, {seeds} seeds: mean estimate [m/s^2]")
    print(f"{'jerk_psd':>8s} {'+0.4 s (-1.2)':>14s} {'+0.8 s (-2.4)':>14s} {'+1.0 s (-3.0)':>14s} {'+2.0 s (-6.0)':>14s}")
    rows = ([(f"{q:g}", 2, q, False) for q in jerks] + [(f"snap {q:g}", 3, q, False) for q in snaps]
            + ([("10 wtd", 2, 10.0, True), ("s10 wtd", 3, 10.0, True)] if models else []))
    for name, order, q, weighted in rows:
        got = []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            k = KinematicAcceleration(AccelerationConfig(method="kinematic", jerk_psd=q, max_abs_mps2=50.0,
                                                         kinematic_order=order, snap_psd=q,
                                                         model_weighting=weighted))
            at = {}
            for i in range(141):
                t = 0.05 * i
                s = 10.0 * t - 0.5 * max(0.0, t - 5.0) ** 3
                at[i] = k.add(t, np.array([s, 0.0, 0.5]) + rng.normal(0.0, sigma, 3), 0.0, sigma ** 2)
            got.append([at[108], at[116], at[120], at[140]])
        m = np.mean(got, axis=0)
        print(f"{name:>8s} {m[0]:14.2f} {m[1]:14.2f} {m[2]:14.2f} {m[3]:14.2f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sigma", type=float, default=0.03, help="[m] measurement noise per axis")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jerk", default="1,3,10,30", help="kinematic jerk intensities [m^2/s^5] to try")
    ap.add_argument("--snap", default="", help="order-3 (constant-jerk) snap intensities [m^2/s^7] to try")
    ap.add_argument("--models", action="store_true", help="also the model-weighted kinematic filter (q_j 10)")
    ap.add_argument("--hold", type=float, default=0.5, help="[s] the blind prediction's length")
    args = ap.parse_args()
    jerks = [float(x) for x in args.jerk.split(",")]
    snaps = [float(x) for x in args.snap.split(",") if x]
    make = _estimators(jerks, snaps, args.models)
    rows = {}
    for profile in ("stop-and-go", "straight"):
        agg = {k: ([], [], [], []) for k in make}
        for seed in range(args.seeds):
            out = _run(profile, args.seconds, args.sigma, {k: f() for k, f in make.items()}, seed, args.hold)
            for k in make:
                for i in range(4):
                    agg[k][i].extend(out[k][i])
        rows[profile] = agg
    rms = lambda x: math.sqrt(float(np.mean(np.square(x)))) if len(x) else float("nan")   # noqa: E731
    print(f"measurements at 20 Hz, sigma {args.sigma} m, {args.seeds} x {args.seconds:g} s; stop-and-go 10 m/s, 8 s")
    print(f"{'estimator':26s} {'a rmse':>7s} {f'hold {args.hold:g} s m':>12s} {'speed m/s':>9s} | straight: {'a rmse':>7s} "
          f"{'hold m':>7s} {'nonzero':>7s}")
    for k in make:
        sg, st = rows["stop-and-go"][k], rows["straight"][k]
        print(f"{k:26s} {rms(sg[0]):7.3f} {rms(sg[1]):12.3f} {rms(sg[2]):9.3f} |           {rms(st[0]):7.3f} "
              f"{rms(st[1]):7.3f} {float(np.mean(st[3])):7.3f}")
    _onset(jerks, args.sigma, snaps=snaps, models=args.models)


if __name__ == "__main__":
    main()
