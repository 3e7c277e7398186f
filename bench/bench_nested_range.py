"""Which of the nested pad's tags the detector reads as the camera comes down onto it, rendered
against the geometric camera's model of the same views.

The `speed` campaign's pad (``tagCustom48h12-2level``: a 0.12 m tag inside a 0.6 m one) is
read by the outer tag from afar and by the inner one near the deck. Between the two there
is a band of heights where the outer tag no longer fits the 320x240 frame (or comes within
a cell of its edge: the edge rule) and the inner one is still small. This bench renders the
pad on a still deck below a hovering quadrotor (the loop's camera, physical sensor and own
shadow; the sun of the default scenario) at the quadrotor's heights ``--heights`` above the
tag and on the grid of its offsets ``--offsets`` along and across the heading, and delivers
each render ``--draws`` times with fresh sensor noise. Per height it
prints the inner tag's side and cell [px], the fraction of frames in which each detector
variant chose a tag (and which level), and what the geometric camera would report for the
same view (any in-frame tag with side >= ``geometric.min_side_px`` is detected 95 % of the
time): the baseline its ratio column compares against.

    .venv/bin/python bench/bench_nested_range.py [--heights 0.5 0.6 ... 1.6] [--draws 8]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

VARIANTS = (("nested", "bw"), ("invariant+nested", "bluegreen"))


def _land(print_: str):
    from alight.eval.land import load_scenario

    cfg = load_scenario("default")
    tag = dataclasses.replace(cfg.scenario.tag, pad="tagCustom48h12-2level", print=print_)
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, tag=tag))


def _scene(cfg, height: float, dx: float, dy: float):
    from alight.scenes.approach import ApproachConfig
    from alight.scenes.motion import MotionConfig

    sc = cfg.scenario
    platform = dataclasses.replace(sc.platform, motion=MotionConfig(profile="static"))
    return dataclasses.replace(sc, platform=platform,
                               approach=ApproachConfig(kind="hover", start_offset=(dx, dy, height)))


def _geometric_rate(cfg, world, design) -> tuple[float, str]:
    """(fraction detected, level) the geometric camera gives this view (its noise aside)."""
    from alight.eval.cameras import GeometricCamera

    cam = GeometricCamera(dataclasses.replace(cfg.geometric, dropout=0.0), cfg.camera, design,
                          np.random.default_rng(0), (cfg.detector.edge_clearance_cells, cfg.detector.edge_min_cell_px))
    d = cam.capture(world, 0).detections.chosen
    return (0.0, "-") if d is None else (1.0 - cfg.geometric.dropout, str(cam.levels[(d.family, d.tag_id)]))


def _cell(cfg, r, variant: str, height: float, dx: float, dy: float, draws: int) -> dict:
    from alight.detector.pipeline import TagDetector
    from alight.render.dataset import SequenceCamera, tag_truths
    from alight.scenes.scenario import pad_design, world_states
    from alight.scenes.tags import family_layout

    sc = _scene(cfg, height, dx, dy)   # one renderer serves every pose: it re-poses the whole scene
    design = pad_design(sc.tag)
    world = world_states(sc, np.zeros(1))[0]
    cam = SequenceCamera(r, cfg.rates.camera_hz)
    state = cam.initial_state()
    lin = cam.linear(world, 0, state)
    side = tag_truths(r, world)[-1].side_px
    rng = np.random.default_rng(1)
    det = TagDetector(variant, cfg.detector, r.K, design)
    levels = []
    for _ in range(draws):
        d = cam.deliver(lin, state, rng)
        det.reset()   # each draw a fresh sequence: no window, no a estimate carried over
        ch = det.process(srgb8=d.srgb8, linear=d.linear() if det.variant.invariant else None).chosen
        levels.append("-" if ch is None else str(det.levels[(ch.family, ch.tag_id)]))
    geo, geo_level = _geometric_rate(cfg, world, design)
    cell = side / family_layout(design.tags[-1].family).width_at_border
    return {"side": side, "cell": cell, "rate": float(np.mean([lv != "-" for lv in levels])),
            "levels": "".join(levels), "geo": geo, "geo_level": geo_level}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--heights", type=float, nargs="+", default=[0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.6])
    ap.add_argument("--offsets", type=float, nargs="+", default=[-0.2, 0.0, 0.2],
                    help="[m] the quadrotor's offsets from the tag, along and across the heading (a grid)")
    ap.add_argument("--draws", type=int, default=8)
    args = ap.parse_args()
    from alight.render.scene import SceneRenderer

    grid = [(dx, dy) for dx in args.offsets for dy in args.offsets]
    for variant, print_ in VARIANTS:
        cfg = _land(print_)
        r = SceneRenderer(_scene(cfg, 1.0, 0.0, 0.0), cfg.camera, cfg.render, threads=None)
        print(f"\n{variant} on the {print_} print (levels: 0 outer 0.6 m, 1 inner 0.12 m; '-' none)")
        print(f"offsets (along, across) [m]: {' '.join(f'({dx:+.1f},{dy:+.1f})' for dx, dy in grid)}")
        print("| height above the tag [m] | inner side [px] | inner cell [px] | rendered: chosen (geometric) per offset | "
              "rendered rate | geometric rate | rendered / geometric |")
        print("|---|---|---|---|---|---|---|")
        for h in args.heights:
            cells = [_cell(cfg, r, variant, h, dx, dy, args.draws) for dx, dy in grid]
            rate, geo = np.mean([c["rate"] for c in cells]), np.mean([c["geo"] for c in cells])
            ratio = f"{rate / geo:.2f}" if geo > 0 else "-"
            chosen = " ".join(f"{c['levels']}({c['geo_level']})" for c in cells)
            print(f"| {h:.2f} | {cells[0]['side']:.0f} | {cells[0]['cell']:.1f} | {chosen} | {rate:.2f} | "
                  f"{geo:.2f} | {ratio} |")


if __name__ == "__main__":
    main()
