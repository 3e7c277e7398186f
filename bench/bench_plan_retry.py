"""The cost of landing plans that cannot succeed, with and without the retry interval.

A plan bound of 5 deg (``planner.theta_max_deg``) cannot hold the fast-geometric
scenario's 14 m/s against the drag (a 20 deg lean), so every landing plan fails and the
tracker keeps flying: a cold Ipopt solve that fails takes ~0.06 s on an idle core (more
under load), and tried at every control tick (``plan_retry_s = 0``, the behaviour before
it existed) it costs most of the flight's wall time. Prints both runs' failed plans and wall time and their ratio, measured
in the same run. ``python bench/bench_plan_retry.py [--retry 0.25] [--seconds 10]``
"""

from __future__ import annotations

import argparse
import time

from alight.config import replace_path
from alight.eval.land import load_scenario
from alight.eval.loop import ClosedLoop


def _fly(retry: float, seconds: float) -> tuple[int, float, float, float]:
    """(failed plans, seconds of land mode, wall time [s], solver time [s]) of one flight."""
    base = replace_path(load_scenario("fast-geometric"), "planner.theta_max_deg", 5.0)
    cfg = replace_path(replace_path(base, "plan_retry_s", retry), "max_time_s", seconds)
    t0 = time.perf_counter()
    res = ClosedLoop(cfg).run()
    wall = time.perf_counter() - t0
    t_land = next(tr.t for tr in res.transitions if tr.to_mode == "land")
    return len(res.plans), res.t_end - t_land, wall, sum(p.solve_time_s for p in res.plans)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--retry", type=float, default=0.25, help="plan_retry_s to compare with 0 [s]")
    ap.add_argument("--seconds", type=float, default=10.0, help="flight length (max_time_s) [s]")
    args = ap.parse_args()
    rows = {r: _fly(r, args.seconds) for r in (0.0, args.retry)}
    for r, (n, land_s, wall, solve) in rows.items():
        print(f"plan_retry_s {r:g}: {n} failed plans over {land_s:.2f} s of land mode; wall {wall:.1f} s for "
              f"{args.seconds:g} s of flight (solver {solve:.1f} s)")
    print(f"wall-time ratio (every tick / retry {args.retry:g} s): {rows[0.0][2] / rows[args.retry][2]:.1f}x")


if __name__ == "__main__":
    main()
