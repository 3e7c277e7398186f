"""Denoiser benchmark: render fidelity per millisecond, with and without OIDN (issue 14).

Shadow-sweep's scene (sunsky, the building edge, the b/w tag gliding from 4 to 2.5 m, sun
45 deg), for each resolution, spp and denoiser, on the same frames:

* ms per frame: render (+ denoise), Dr.Jit on every core, as the loop renders;
* per-corner error on the UNSHADOWED frames (0-9): an independent OpenCV sub-pixel
  detection (cv2.aruco, tag36h11 dictionary, ``CORNER_REFINE_SUBPIX``) on the ideal
  camera's 8-bit image, median [px] against the ground-truth projected corners (this
  detector puts a tag's outer corners ~0.3 px inside along each axis, ~0.4 px in all,
  even at 256 spp: its floor; their mean cancels to 0.01 px) and against the same
  detector on the 256-spp reference render (the render's grain alone), and the mean signed
  offset against that reference;
* the same corners measured independently of any corner model, by line fits to the
  square's four sides in linear light (:func:`alight.eval.corners.edge_fit_corners`, no
  floor of its own: 0.002 px median on synthetic tags): median [px] against the truth (the
  issue's per-corner target, <= 0.3 px) and the mean RADIAL offset against the truth,
  + outwards (does the denoiser move tag edges? a square that grows or shrinks cancels in
  a mean of vectors; target |bias| <= 0.05 px);
* in the shadowed frames (10-29): AprilTag 3 (gray) recall and false detections, against
  the same on the 256-spp reference (does the denoiser invent or erase edges in shadow?).

The ideal camera (no sensor noise) isolates the renderer's grain; the sensor's own noise
comes after either way. Prints one table row per case; ratios against the same spp
without denoising, measured in the same run.

    .venv/bin/python bench/bench_denoise.py [--quick] [--frames 30]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np


def _scene(width: int, height: int):
    from alight.render.dataset import expand, load_config

    cfg = load_config("shadow-sweep")
    seq = next(s for s in expand(cfg) if dict(s.overrides) == {"scenario.tag.print": "bw",
                                                               "scenario.sun.elevation_deg": 45.0})
    cam = dataclasses.replace(seq.config.camera, width_px=width, height_px=height)
    return seq.config.scenario, cam, seq.times()


def _gray8(img: np.ndarray, exposure: float) -> np.ndarray:
    from alight.render.sensor import IdealSensor

    rgb8 = IdealSensor().deliver(img, exposure)
    return np.round(rgb8.astype(float) @ [0.299, 0.587, 0.114]).astype(np.uint8)


def _renders(sc, cam, times, spp: int, denoise: str, frames, quality: str = "high") -> tuple[list, float, list]:
    from alight.render.dataset import tag_truths
    from alight.render.scene import RenderConfig, SceneRenderer
    from alight.scenes.scenario import world_states

    r = SceneRenderer(sc, cam, RenderConfig(spp=spp, max_depth=3, denoise=denoise, denoise_quality=quality))
    states = world_states(sc, times)
    r.render(states[0], seed=12345)                   # warm-up: kernels compiled
    exp = r.metering_exposure()
    imgs, wall = [], 0.0
    for k in frames:
        t0 = time.perf_counter()
        img = r.render(states[k], seed=1000 + k)
        wall += time.perf_counter() - t0
        imgs.append(_gray8(img, exp))
    truths = [tag_truths(r, states[k])[0] for k in frames]
    return imgs, 1e3 * wall / len(frames), truths


def _corners(gray: np.ndarray):
    from alight.detector.backends.aruco import ArucoBackend

    d = [x for x in ArucoBackend(corner_refinement="subpix").detect(gray) if x.tag_id == 0]
    return None if not d else d[0].corners_px


def _edge_fit(gray: np.ndarray, approx, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(per-corner error [px], radial offset [px]) of the edge-fit corners, or None."""
    from alight.eval.corners import edge_fit_corners, radial_offsets

    c = edge_fit_corners(gray, approx) if approx is not None else None
    return None if c is None else (np.linalg.norm(c - truth, axis=1), radial_offsets(c, truth))


def _recall(imgs, truths) -> tuple[int, int, int]:
    """(frames detected, frames with the tag visible, false detections) with AprilTag 3."""
    from alight.detector.backends.apriltag3 import AprilTag3Backend

    det = AprilTag3Backend(families=("tag36h11",))
    hit = vis = false = 0
    for g, tr in zip(imgs, truths):
        ids = [d.tag_id for d in det.detect(g)]
        vis += bool(tr.visible)
        hit += bool(tr.visible) and 0 in ids
        false += sum(i != 0 for i in ids) + (0 in ids and not tr.visible)
    return hit, vis, false


def run_case(res, spp: int, denoise: str, ref: dict, n_frames: int, quality: str = "high") -> dict:
    sc, cam, times = _scene(*res)
    lit = [k for k in range(min(10, n_frames))]
    shade = [k for k in range(10, n_frames)]
    imgs, ms, truths = _renders(sc, cam, times, spp, denoise, lit + shade, quality)
    err, err_ref, off, fit, radial = [], [], [], [], []
    for g, tr, c_ref in zip(imgs[:len(lit)], truths[:len(lit)], ref["corners"]):
        c = _corners(g)
        if c is None:
            continue
        ef = _edge_fit(g, c, tr.corners())
        if ef is not None:
            fit.extend(ef[0])
            radial.extend(ef[1])
        err.extend(np.linalg.norm(c - tr.corners(), axis=1))
        if c_ref is not None:
            err_ref.extend(np.linalg.norm(c - c_ref, axis=1))
            off.append((c - c_ref).mean(axis=0))
    hit, vis, false = _recall(imgs[len(lit):], truths[len(lit):])
    return {"res": f"{res[0]}x{res[1]}", "spp": spp, "denoise": denoise if denoise == "none" else f"{denoise} {quality}",
            "ms": ms,
            "corner_median_px": float(np.median(err)) if err else float("nan"),
            "corner_vs_ref_median_px": float(np.median(err_ref)) if err_ref else float("nan"),
            "corners_found": len(err) // 4, "lit": len(lit),
            "offset_vs_ref_px": float(np.linalg.norm(np.mean(off, axis=0))) if off else float("nan"),
            "fit_median_px": float(np.median(fit)) if fit else float("nan"),
            "fit_radial_px": float(np.mean(radial)) if radial else float("nan"),
            "shadow_recall": f"{hit}/{vis}", "false": false, "ref_recall": ref["recall"]}


def reference(res, n_frames: int, spp: int = 256) -> dict:
    sc, cam, times = _scene(*res)
    lit = list(range(min(10, n_frames)))
    imgs, _, truths = _renders(sc, cam, times, spp, "none", lit + list(range(10, n_frames)))
    hit, vis, false = _recall(imgs[len(lit):], truths[len(lit):])
    cs = [_corners(g) for g in imgs[:len(lit)]]
    err = [np.linalg.norm(c - tr.corners(), axis=1) for c, tr in zip(cs, truths) if c is not None]
    fits = [f for f in (_edge_fit(g, c, tr.corners()) for g, c, tr in zip(imgs, cs, truths)) if f is not None]
    return {"corners": cs, "recall": f"{hit}/{vis} ({false} false)",
            "corner_median_px": float(np.median(np.concatenate(err))) if err else float("nan"),
            "fit_median_px": float(np.median(np.concatenate([f[0] for f in fits]))) if fits else float("nan"),
            "fit_radial_px": float(np.mean(np.concatenate([f[1] for f in fits]))) if fits else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="320x240 only, spp 1, 4, 16")
    ap.add_argument("--frames", type=int, default=30, help="frames of the 30-frame sequence (10 lit, then shadow)")
    ap.add_argument("--res", default="320x240,640x480", help="resolutions, e.g. 320x240,640x480")
    ap.add_argument("--no-reference", action="store_true",
                    help="skip the 256-spp reference render (its columns read nan): the corner-vs-truth and "
                         "edge-fit columns need none")
    ap.add_argument("--spp", default="1,2,4,9,16,36,64",
                    help="samples per pixel (the multijitter sampler rounds to a product of two near-equal "
                         "integers: 32 would render 35)")
    a = ap.parse_args()
    resolutions = [tuple(int(v) for v in r.split("x")) for r in a.res.split(",")]
    spps = tuple(int(v) for v in a.spp.split(","))
    if a.quick:
        resolutions, spps = [(320, 240)], (1, 4, 16)
    print(f"# {platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')}")
    print("| res | spp | denoise | ms/frame | x none | corner vs truth, median [px] | corner vs 256 spp, median [px] | "
          "corners found | edge offset vs 256 spp [px] | edge-fit vs truth, median [px] | "
          "edge-fit radial bias [px] | shadow recall (gray) | false |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for res in resolutions:
        if a.no_reference:
            ref = {"corners": [None] * min(10, a.frames), "recall": "-"}
        else:
            ref = reference(res, a.frames)
            print(f"| {res[0]}x{res[1]} | 256 | none (reference) | - | - | {ref['corner_median_px']:.3f} | 0 | - | 0 | "
                  f"{ref['fit_median_px']:.3f} | {ref['fit_radial_px']:+.3f} | {ref['recall']} | - |", flush=True)
        for spp in spps:
            base = None
            for dn, q in (("none", "high"), ("oidn", "high"), ("oidn", "fast")):
                r = run_case(res, spp, dn, ref, a.frames, q)
                base = r["ms"] if dn == "none" else base
                print(f"| {r['res']} | {spp} | {r['denoise']} | {r['ms']:.0f} | {r['ms'] / base:.2f} | "
                      f"{r['corner_median_px']:.3f} | {r['corner_vs_ref_median_px']:.3f} | "
                      f"{r['corners_found']}/{r['lit']} | {r['offset_vs_ref_px']:.3f} | "
                      f"{r['fit_median_px']:.3f} | {r['fit_radial_px']:+.3f} | "
                      f"{r['shadow_recall']} | {r['false']} |", flush=True)


if __name__ == "__main__":
    main()
