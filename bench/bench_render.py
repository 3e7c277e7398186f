"""Render benchmark: per-frame time by variant, resolution, sky model and spp.

For each case, in one process: the first frame (scene build + kernel compile), then
frames 2..N through alight's per-frame path (traverse updates + render + ground
truth: projection, shadow and visibility rays), then the same number of bare
``mi.render`` calls on the same scene. Prints the ratio alight / bare (target <= 1.15).
Dr.Jit runs with ONE thread, as dataset workers do.

    .venv/bin/python bench/bench_render.py [--quick] [--frames N]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np


def run_case(variant: str, w: int, h: int, model: str, spp: int, n: int) -> dict:
    from alight.render.camera import CameraConfig
    from alight.render.dataset import tag_truths
    from alight.render.scene import RenderConfig, SceneRenderer
    from alight.scenes.approach import ApproachConfig
    from alight.scenes.casters import CasterConfig
    from alight.scenes.scenario import ScenarioConfig, world_states
    from alight.scenes.sun import SunConfig

    sc = ScenarioConfig(
        sun=SunConfig(model=model, elevation_deg=45.0, azimuth_deg=180.0),
        casters=(CasterConfig(kind="building", xy=(40.0, -18.0), footprint=(60.0, 30.0), height=25.0),),
        approach=ApproachConfig(kind="glide", start_offset=(0.0, 0.0, 4.0), end_offset=(0.0, 0.0, 2.5)),
        duration=3.0,
    )
    t0 = time.perf_counter()
    r = SceneRenderer(sc, CameraConfig(width_px=w, height_px=h, fov_deg=70.0), RenderConfig(variant=variant, spp=spp), threads=1)
    states = world_states(sc, np.arange(n + 1) / 10.0)
    r.render(states[0], 0)
    tag_truths(r, states[0])
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        r.render(states[k], k)
        tag_truths(r, states[k])
    ours = (time.perf_counter() - t0) / n
    mi = r.mi
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        img = mi.render(r.scene, seed=k, spp=spp)
        np.array(img)  # same host copy as alight's path
    bare = (time.perf_counter() - t0) / n
    return {"variant": r.variant_choice.variant, "res": f"{w}x{h}", "sky": model, "spp": spp,
            "first_s": first, "frame_s": ours, "bare_s": bare, "ratio": ours / bare}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="llvm only, 320x240")
    ap.add_argument("--variant", choices=("llvm", "scalar", "cuda"), action="append",
                    help="variants to measure (default: llvm and scalar)")
    args = ap.parse_args()
    cases = []
    for variant in args.variant or ("llvm", "scalar"):
        for (w, h) in ((320, 240), (640, 480)):
            for model in ("sunsky", "sunsky-fast", "directional"):
                for spp in (4, 16):
                    if args.quick and (variant == "scalar" or w == 640):
                        continue
                    if variant == "scalar" and spp == 16:
                        continue  # scalar is the slow fallback: measured at 4 spp only
                    cases.append((variant, w, h, model, spp))
    print(f"machine: {platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores, "
          f"Dr.Jit threads 1, frames per case {args.frames}")
    print(f"{'variant':14s} {'res':8s} {'sky':12s} {'spp':>4s} {'first s':>8s} {'frame s':>8s} {'bare s':>8s} {'ratio':>6s}")
    for c in cases:
        # Each variant in its own process would isolate JIT caches; one process is
        # fine here because every case builds its own scene.
        r = run_case(*c, n=args.frames)
        print(f"{r['variant']:14s} {r['res']:8s} {r['sky']:12s} {r['spp']:4d} {r['first_s']:8.3f} {r['frame_s']:8.3f} "
              f"{r['bare_s']:8.3f} {r['ratio']:6.3f}", flush=True)


if __name__ == "__main__":
    main()
