"""What the contact physics lets a fast touchdown get away with (scenes.contact.settle).

The vehicle's lowest foot just touching a deck that drives at ``--speed`` in still air,
with a residual pitch (nose down, the lean the level-off has not yet taken out), a descent
speed and a horizontal speed behind the deck's (the level-off's loss); thrust at hover on
contact, then cut (the landing controller's default). Prints the verdict of each: ``ok``
(rests on the deck) or the failure mode. The gear's limits: 1 m/s each way.

    .venv/bin/python bench/bench_tipping.py [--speed 20] [--pitch 0 3 6]
"""

from __future__ import annotations

import argparse
import math

from alight.scenes import contact as C
from alight.scenes.motion import MotionConfig, PlatformState
from alight.scenes.plant import PlantConfig, QuadState
from alight.scenes.scenario import PlatformConfig


def _touching(pitch: float, v_W, td: C.TouchdownConfig, deck: PlatformConfig) -> QuadState:
    return C.placed_on_deck(QuadState(0.0, [0.0, 0.0, 0.0], v_W, (0.0, pitch, 0.0), 9.81), deck, td)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--pitch", type=float, nargs="+", default=[0.0, 3.0, 6.0], help="[deg] nose down")
    args = ap.parse_args()
    td, deck, plant = C.TouchdownConfig(), PlatformConfig(), PlantConfig()
    behind = (0.0, 0.2, 0.4, 0.6, 0.8, 0.95)
    print(f"deck at {args.speed:g} m/s; columns: speed behind the deck's [m/s]")
    print("| pitch [deg] | descent [m/s] | " + " | ".join(f"{u:g}" for u in behind) + " |")
    print("|---|---|" + "---|" * len(behind))
    for pitch in args.pitch:
        for descent in (0.4, 0.5, 0.6):
            cells = []
            for u in behind:
                q = _touching(math.radians(pitch), (args.speed - u, 0.0, -descent), td, deck)
                out = C.settle(q, PlatformState(0.0, 0.0, 0.0, 0.0, args.speed, 0.0),
                               MotionConfig(profile="straight", speed=args.speed), deck, plant, td)
                cells.append(out.failure_mode or "ok")
            print(f"| {pitch:g} | {descent:g} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
