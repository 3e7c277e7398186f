"""How a tag's detection degrades as its quad nears the image border.

AprilTag finds the dark square's edges against the white ring around it (one cell wide on
tag36h11); where the image's edge clips that ring, the edge fit has light on one side only
and the corners, and the pose from them, move. This bench renders the default pad
(tag36h11, 0.5 m, blue/green print) at three heights straight under a 320x240 camera of
70 deg (the loop's), slides it toward the image's bottom edge, and reports per clearance
(the detected corners' distance to the edge in the tag's own cells, as
``detector.pipeline.border_clearance_cells`` measures it, and the true one): detected or
not, the corners' largest error and the position error against the tag at the image
centre measured in the same run (the baseline: the ratio column). Both ``gray`` on the
delivered 8-bit image and ``invariant`` on it linearised (no oracle radiance).

    .venv/bin/python bench/bench_border.py [--heights 0.8 1.5 3.0] [--spp 16]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np


def _scene(height: float, dx: float):
    from alight.scenes.approach import ApproachConfig
    from alight.scenes.motion import MotionConfig
    from alight.scenes.scenario import PlatformConfig, ScenarioConfig, TagConfig
    from alight.scenes.sun import SunConfig

    return ScenarioConfig(tag=TagConfig(pad="tag36h11", print="bluegreen"),
                          sun=SunConfig(model="sunsky", elevation_deg=45.0, azimuth_deg=180.0),
                          platform=PlatformConfig(motion=MotionConfig(profile="static")),
                          approach=ApproachConfig(kind="hover", start_offset=(dx, 0.0, height)))


def _frame(height: float, dx: float, spp: int):
    """(delivered sRGB8, linearised, truth of the outer tag, K, design) of one render."""
    from alight.render.camera import CameraConfig
    from alight.render.dataset import tag_truths
    from alight.render.scene import RenderConfig, SceneRenderer
    from alight.render.sensor import IdealSensor, srgb_decode
    from alight.scenes.scenario import world_states

    sc = _scene(height, dx)
    r = SceneRenderer(sc, CameraConfig(width_px=320, height_px=240, fov_deg=70.0), RenderConfig(spp=spp))
    st = world_states(sc, np.zeros(1))[0]
    png = IdealSensor().deliver(r.render(st, seed=0), r.metering_exposure())
    return png, srgb_decode(png), tag_truths(r, st)[0], r.K, r.design


def _row(height, dx, spp, variants):
    from alight.detector.pipeline import DetectorConfig, TagDetector, border_clearance_cells

    png, lin, truth, K, design = _frame(height, dx, spp)
    c_true = truth.corners()
    out = {"true_clearance": border_clearance_cells(c_true, "tag36h11", (-0.5, -0.5, 319.5, 239.5)),
           "side_px": float(np.mean(np.linalg.norm(c_true - np.roll(c_true, 1, axis=0), axis=1)))}
    cfg = DetectorConfig(edge_clearance_cells=0.0)     # report every detection: the gate is what is measured
    for v in variants:
        fd = TagDetector(v, cfg, K, design).process(srgb8=png, linear=lin)
        d = fd.chosen
        if d is None or d.T_CF is None:
            out[v] = None
            continue
        out[v] = (float(np.linalg.norm(d.corners_px - c_true, axis=1).max()),
                  float(np.linalg.norm(d.T_CF[:3, 3] - np.asarray(truth.T_CF)[:3, 3])),
                  border_clearance_cells(d.corners_px, d.family, (-0.5, -0.5, 319.5, 239.5)))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--heights", type=float, nargs="+", default=[0.8, 1.5, 3.0])
    ap.add_argument("--spp", type=int, default=16)
    args = ap.parse_args()
    variants = ("gray", "invariant")
    f_px = 160.0 / np.tan(np.radians(35.0))
    print("| height [m] | cell [px] | true clearance [cells] | " +
          " | ".join(f"{v}: detected clearance [cells] | corner err [px] / position err [mm] (x centre)" for v in variants) + " |")
    print("|---|---|---|" + "---|---|" * len(variants))
    for h in args.heights:
        base = _row(h, 0.0, args.spp, variants)
        side = base["side_px"]
        cell, rng = side / 8.0, f_px * 0.5 / side   # tag36h11: 8 cells across the detected square
        # the tag's far edge at clearance c: its centre 4 + c cells short of the edge
        for c in (2.0, 1.0, 0.75, 0.5, 0.25, 0.0, -0.1, -0.25, -0.5, -1.0):
            v_far = 239.5 - c * cell
            dx = (v_far - 119.5 - 4.0 * cell) / f_px * rng
            r = _row(h, dx, args.spp, variants)
            cells = []
            for v in variants:
                if r[v] is None:
                    cells.append("- | missed")
                else:
                    ratio = "" if base[v] is None else f" (x{r[v][1] / max(base[v][1], 1e-9):.1f})"
                    cells.append(f"{r[v][2]:.2f} | {r[v][0]:.2f} / {1e3 * r[v][1]:.1f}{ratio}")
            print(f"| {h:g} | {cell:.1f} | {r['true_clearance']:.2f} | " + " | ".join(cells) + " |", flush=True)
        print("| | | centre (baseline) | " + " | ".join(
            "missed | " if base[v] is None else f"{base[v][2]:.2f} | {base[v][0]:.2f} / {1e3 * base[v][1]:.1f}" for v in variants) + " |")


if __name__ == "__main__":
    main()
