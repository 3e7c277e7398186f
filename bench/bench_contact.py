"""Cost of the contact touchdown (alight.scenes.contact.settle) against the flight it ends.

For platform speeds 2-20 m/s: the vehicle trimmed at the deck's speed (scenes.plant.trim),
descending 0.6 m/s, its lowest foot touching the deck; settle() until it rests or fails.
Baseline in the same run: one second of the geometric closed loop (the fast-geometric
scenario's flight, its wall time per simulated second). Prints per speed the outcome, the
simulated settling time, the wall time and the ratio to the baseline (how many seconds of
flight a touchdown costs), then the same for the plant's 200 Hz flight step alone.

Usage: ``python bench/bench_contact.py [--repeat 3]``
"""

from __future__ import annotations

import argparse
import math
import platform
import time

from alight.control import AttitudeCommand
from alight.eval.land import load_scenario
from alight.eval.loop import ClosedLoop
from alight.scenes import contact as C
from alight.scenes.motion import MotionConfig, PlatformState
from alight.scenes.plant import PlantConfig, QuadState, step, trim
from alight.scenes.scenario import PlatformConfig


def _touching(speed: float, td: C.TouchdownConfig, deck: PlatformConfig) -> QuadState:
    return C.placed_on_deck(trim([0.0, 0.0, 0.0], [speed, 0.0, -0.6], 0.0), deck, td)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}")
    res = None
    base = math.inf
    for _ in range(args.repeat):   # baseline: the geometric loop's wall time per simulated second
        t0 = time.perf_counter()
        res = ClosedLoop(load_scenario("fast-geometric")).run()
        base = min(base, (time.perf_counter() - t0) / res.t_end)
    print(f"baseline: geometric closed loop {1e3 * base:.1f} ms wall per simulated s ({res.t_end:.1f} s flight)")
    deck, plant, td = PlatformConfig(deck_size=(1.2, 1.0), deck_height=0.5), PlantConfig(), C.TouchdownConfig()
    print("| deck speed [m/s] | tilt at contact [deg] | outcome | settled after [s] | verdict at [s] | wall [ms] | "
          "x loop-second |")
    print("|---|---|---|---|---|---|---|")
    for speed in (2.0, 6.0, 10.0, 14.0, 18.0, 20.0):
        q = _touching(speed, td, deck)
        ps = PlatformState(0.0, 0.0, 0.0, 0.0, speed, 0.0)
        wall = math.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            out = C.settle(q, ps, MotionConfig(speed=speed), deck, plant, td)
            wall = min(wall, time.perf_counter() - t0)
        st = "-" if out.settle_time_s is None else f"{out.settle_time_s:.2f}"
        print(f"| {speed:.0f} | {math.degrees(q.tilt):.1f} | {out.failure_mode or 'rests'} | {st} | "
              f"{out.t_end - out.t:.2f} | {1e3 * wall:.0f} | {wall / base:.2f} |")
    q = QuadState.hover([0.0, 0.0, 10.0])
    cmd = AttitudeCommand(0.0, 0.1, 9.9, yaw=0.0)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        q = step(q, cmd, 0.005, plant)
    per = (time.perf_counter() - t0) / n
    print(f"plant flight step (200 Hz, 2 RK4 sub-steps, body-frame drag): {1e6 * per:.0f} us "
          f"({per * 200 / base:.2f} x loop-second per simulated second)")


if __name__ == "__main__":
    main()
