"""Rolling-shutter benchmark: what the bands cost and what they buy (issue 14).

A camera 3 m above the tag glides sideways past it (5 m in 2 s, ~4 m/s at mid-glide, ~300 px/s
at 320x240 and 70 deg), read out top to bottom in 30 ms (``row_readout_s`` = 30 ms / rows).
For each resolution and band count, on the same frames around mid-glide:

* ms per frame (median): the render of all bands (Dr.Jit on every core), after a warm-up that
  compiled each band's crop (a new crop offset compiles a kernel once per process, ~0.1 s);
  the ratio against the global shutter measured in the same run;
* per-corner error of AprilTag 3 (ideal camera, 8-bit gray) against the per-row ground
  truth, median and max [px] (the global shutter's row: against its own projection, the
  detector's floor); and against the global projection at the frame's time (what a
  dataset without a rolling-shutter model would have called the truth).

``bands = rows`` renders every row at its own time (the exact image).

    .venv/bin/python bench/bench_rolling.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

READOUT_S = 0.030


def _scenario():
    from alight.config import from_dict
    from alight.scenes.scenario import ScenarioConfig

    return from_dict(ScenarioConfig, {"sun": {"model": "directional", "elevation_deg": 60.0, "azimuth_deg": 30.0},
                                      "quadrotor": {"cast_shadow": False}, "duration": 2.0,
                                      "approach": {"kind": "glide", "start_offset": [-0.6, -2.5, 3.0],
                                                   "end_offset": [0.6, 2.5, 3.0]}})


def _case(sc, width: int, height: int, bands: int | None, spp: int, times) -> dict:
    from alight.detector.backends.apriltag3 import AprilTag3Backend
    from alight.render.camera import CameraConfig
    from alight.render.dataset import SequenceCamera, tag_truths
    from alight.render.scene import RenderConfig, SceneRenderer
    from alight.render.sensor import IdealSensor
    from alight.scenes.scenario import world_states

    ro = 0.0 if bands is None else READOUT_S / (height - 1)
    cam = CameraConfig(width_px=width, height_px=height, fov_deg=70.0, row_readout_s=ro,
                       rolling_shutter_bands=bands or 16)
    r = SceneRenderer(sc, cam, RenderConfig(spp=spp, max_depth=2))
    sq = SequenceCamera(r, 30.0)
    states = world_states(sc, times)
    sq.linear(states[0], seed=1)                       # warm-up: every band's kernel compiled
    det = AprilTag3Backend(families=("tag36h11",))
    truth_r = SceneRenderer(sc, dataclasses.replace(cam, row_readout_s=READOUT_S / (height - 1)), RenderConfig(spp=1))
    global_r = SceneRenderer(sc, dataclasses.replace(cam, row_readout_s=0.0), RenderConfig(spp=1))
    err, err_global, wall = [], [], []
    for k, st in enumerate(states):
        t0 = time.perf_counter()
        lin = sq.linear(st, seed=100 + k)
        wall.append(time.perf_counter() - t0)
        png = IdealSensor().deliver(lin, r.metering_exposure())
        gray = np.round(png.astype(float) @ [0.299, 0.587, 0.114]).astype(np.uint8)
        d = [x for x in det.detect(gray) if x.tag_id == 0]
        glob = tag_truths(global_r, st)[0].corners()
        truth = glob if bands is None else tag_truths(truth_r, st)[0].corners()
        if d:
            err.extend(np.linalg.norm(d[0].corners_px - truth, axis=1))
            err_global.extend(np.linalg.norm(d[0].corners_px - glob, axis=1))
    return {"ms": 1e3 * float(np.median(wall)), "n_det": len(err) // 4,
            "median": float(np.median(err)) if err else float("nan"),
            "max": float(np.max(err)) if err else float("nan"),
            "median_global": float(np.median(err_global)) if err_global else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="320x240 only, fewer band counts")
    ap.add_argument("--frames", type=int, default=5)
    a = ap.parse_args()
    sc = _scenario()
    times = 1.0 + (np.arange(a.frames) - a.frames // 2) * 0.05
    sizes = [(320, 240)] if a.quick else [(320, 240), (640, 480)]
    print(f"# rolling shutter, readout {READOUT_S * 1e3:g} ms/frame, {platform.processor() or platform.machine()}")
    print("size     bands  ms/frame  x global  detected  median px  max px  (vs global truth: median px)")
    for w, h in sizes:
        counts = [None, 4, 16, h] if a.quick else [None, 4, 8, 16, 32, 64, h]
        base = None
        for b in counts:
            c = _case(sc, w, h, b, 16, times)
            base = c["ms"] if b is None else base
            name = "global" if b is None else str(b)
            print(f"{w}x{h:<4} {name:>6} {c['ms']:9.1f} {c['ms'] / base:9.2f} {c['n_det']:5d}/{len(times):<3} "
                  f"{c['median']:10.2f} {c['max']:7.2f}   {c['median_global']:.2f}", flush=True)


if __name__ == "__main__":
    main()
