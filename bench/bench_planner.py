"""Benchmark of the landing planner (alight.control.planner); prints a table.

Same problem, same transcription (N = 50 exact-ZOH multiple shooting, 304
variables, 200 defect constraints), four ways:

* ``ipopt cold``   our CasADi Ipopt solve from the straight-line seed (first plan);
* ``sqp warm``     our re-plan: sqpmethod + qrqp warm-started from the cold plan
                   (resampled) and its multipliers, for the state 0.1 s later with a
                   2 cm / 2 cm/s disturbance (what a re-plan at 10 Hz sees);
* ``slsqp fd``     ``scipy.optimize.minimize(method="SLSQP")`` with finite-difference
                   gradients, as the authors' code did (the baseline of the ratios);
* ``slsqp exact``  SLSQP with exact gradients (CasADi's derivatives of the same NLP: a
                   fairer SLSQP).

Cases: the closed-loop test's landing (1.5 m behind, 4 m above, platform at 5 m/s)
and ``--cases - 1`` random ones (seeded). Timings are the best of ``--repeat``
runs for the CasADi solvers, one run for SLSQP (seconds each). An ablation row
re-runs the warm SQP of case 0 with the bound multipliers *not* zeroed (qrqp's
``min_lam = 0``), the slowdown the planner's ``lam_zero_below`` avoids, and a
second and third solve every case with the input cost from hover (the default before
2026-12-24) and the literal ``|u|^2``.

Every solver runs single-threaded: the script pins OpenBLAS/OpenMP to one thread
before numpy loads (measured on the shared 2-core machine: SLSQP's dense
subproblem with two OpenBLAS threads competing with other work ran 17x slower,
19.6 s vs 1.2 s for 20 iterations).

Usage: ``python bench/bench_planner.py [--cases 3] [--repeat 5] [--seed 0] [--fd-cases 1]``
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from alight.control.planner import (  # noqa: E402
    Planner,
    PlannerConfig,
    PlanRequest,
    horizon_for,
    plan_sample,
    solve_slsqp,
)


def make_cases(n: int, rng: np.random.Generator, cfg: PlannerConfig) -> list[PlanRequest]:
    start, end = np.array([-1.5, 0.0, 4.0, 0.0]), np.array([0.0, 0.0, 0.0, 0.0])
    cases = [PlanRequest(start, end, horizon_for(start, end, cfg), v_platform=5.0)]
    for _ in range(n - 1):
        s = np.array([rng.uniform(-4, 4), rng.uniform(-1, 1), rng.uniform(2, 8), rng.uniform(-0.5, 0.5)])
        e = np.array([0.0, 0.0, rng.uniform(0.0, 0.3), 0.0])
        cases.append(PlanRequest(s, e, horizon_for(s, e, cfg) * rng.uniform(1.0, 1.5),
                                 v_platform=rng.uniform(0.0, 10.0)))
    return cases


def replan_request(plan, req: PlanRequest, rng: np.random.Generator, after: float = 0.1) -> PlanRequest:
    s = plan_sample(plan, req.t0 + after)
    d = rng.normal(0.0, 0.02, 4)
    return PlanRequest([s.x + d[0], s.xdot + d[1], s.z + d[2], s.zdot + d[3]], req.end, req.horizon - after,
                       v_platform=req.v_platform, t0=req.t0 + after)


def best(repeat: int, fn):
    out = None
    for _ in range(repeat):
        r = fn()
        if out is None or r.solve_time_s < out.solve_time_s:
            out = r
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fd-cases", type=int, default=1, help="cases on which to run the (slow) finite-difference SLSQP")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cfg = PlannerConfig()
    t0 = time.perf_counter()
    planner = Planner(cfg)
    build = time.perf_counter() - t0
    import casadi
    import scipy

    print(f"alight planner benchmark: N = {cfg.n_steps}, {platform.machine()} {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}, casadi {casadi.__version__}, scipy {scipy.__version__}, "
          f"numpy {np.__version__}, seed {args.seed}, OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")
    print(f"NLP build {build * 1e3:.0f} ms (once); first Ipopt call includes plugin loading, so one warm-up solve\n")
    cases = make_cases(args.cases, rng, cfg)
    planner.plan(cases[0])  # warm-up (plugin load)
    rows = []
    for i, req in enumerate(cases):
        cold = best(args.repeat, lambda: planner.plan(req))
        req2 = replan_request(cold, req, rng)
        warm = best(args.repeat, lambda: planner.replan(req2, cold))
        exact = solve_slsqp(req, cfg, jac="analytic")
        fd = solve_slsqp(req, cfg, jac="2-point") if i < args.fd_cases else None
        rows.append((i, req, cold, warm, exact, fd))

    def cell(p):
        if p is None:
            return f"{'-':>10} {'-':>9} {'-':>4} {'-':>4}"
        return f"{p.solve_time_s * 1e3:10.2f} {p.cost:9.5f} {p.iterations:4d} {'ok' if p.success else 'FAIL':>4}"

    print(f"{'case':>4} {'T s':>5} {'vP':>4} | {'ipopt cold':^30} | {'sqp warm (re-plan)':^30} | "
          f"{'slsqp exact':^30} | {'slsqp fd (authors)':^30}")
    print(f"{'':>4} {'':>5} {'':>4} | " + " | ".join([f"{'ms':>10} {'cost':>9} {'it':>4} {'':>4}"] * 4))
    for i, req, cold, warm, exact, fd in rows:
        print(f"{i:4d} {req.horizon:5.2f} {req.v_platform:4.1f} | {cell(cold)} | {cell(warm)} | {cell(exact)} | {cell(fd)}")
    print("\nwarm solver used:", ", ".join(sorted({r[3].solver + (' (fallback)' if r[3].reason else '') for r in rows})))

    print("\nratios (SLSQP time / ours; cost difference ours - SLSQP, <= 0 is no worse):")
    for i, req, cold, warm, exact, fd in rows:
        parts = [f"case {i}:"]
        for name, base in (("fd", fd), ("exact", exact)):
            if base is None:
                continue
            parts.append(f"slsqp {name}/ipopt {base.solve_time_s / cold.solve_time_s:7.0f}x, "
                         f"/sqp-warm {base.solve_time_s / warm.solve_time_s:7.0f}x, "
                         f"dcost {cold.cost - base.cost:+.2e}{'' if base.success else ' (SLSQP failed)'};")
        print("  " + " ".join(parts))

    # Ablation: warm SQP without zeroing the small bound multipliers.
    raw = Planner(PlannerConfig(lam_zero_below=0.0))
    i, req, cold, warm, *_ = rows[0]
    raw.plan(req)
    req2 = warm.request
    slow = best(max(1, args.repeat // 2), lambda: raw.replan(req2, cold))
    print(f"\nablation, case 0 warm SQP: multipliers < 1e-6 zeroed {warm.solve_time_s * 1e3:.2f} ms, "
          f"left as they are {slow.solve_time_s * 1e3:.2f} ms ({slow.solve_time_s / warm.solve_time_s:.0f}x slower, "
          f"solver {slow.solver}{', ' + slow.reason if slow.reason else ''})")

    # Ablation: the other input costs (module doc of control.planner): from hover,
    # |[a_z - g, theta]|^2 (the default before 2026-12-24), and the literal |u|^2 (different
    # problems, so only their solve times are comparable, not their costs).
    for kind in ("hover", "literal"):
        alt = Planner(PlannerConfig(input_cost=kind))
        alt.plan(rows[0][1])
        print(f"ablation, input cost {PlannerConfig().input_cost} (the default) vs {kind} "
              "(Ipopt cold ms / iterations; warm re-plan ms, solver):")
        for i, req, cold, warm, *_ in rows:
            lc = best(args.repeat, lambda: alt.plan(req))
            lw = best(args.repeat, lambda: alt.replan(warm.request, lc))
            print(f"  case {i}: default {cold.solve_time_s * 1e3:6.2f} ms / {cold.iterations:2d} it, warm "
                  f"{warm.solve_time_s * 1e3:5.2f} ms {warm.solver}; {kind} {lc.solve_time_s * 1e3:6.2f} ms / "
                  f"{lc.iterations:2d} it, warm {lw.solve_time_s * 1e3:5.2f} ms {lw.solver}; "
                  f"{kind} plan's mean a_z {lc.a_z.mean():.2f} vs {cold.a_z.mean():.2f} m/s^2, "
                  f"largest tilt {np.degrees(np.abs(lc.theta)).max():.1f} vs {np.degrees(np.abs(cold.theta)).max():.1f} deg")


if __name__ == "__main__":
    main()
