"""Closed-loop benchmark: real-time factor of `alight land`, rendered and geometric.

Runs the built-in `default` scenario (Mitsuba at 320x240, 20 Hz, sunsky-fast, 2 spp), the
same with the full sunsky emitter, and the
same flight with the geometric camera in one process, and prints sim time / wall time
(target for the rendered loop on a 2-core machine: >= 1.0x), the per-frame render and
detector times and the landing result. Wall time includes the scene build, the
planner's construction and the first kernel compile.

    .venv/bin/python bench/bench_land.py [--spp N]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile

from alight.eval.land import load_scenario, run_landing


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--spp", type=int, action="append", help="samples per pixel to try (default: 2 and 1)")
    args = ap.parse_args()
    print(f"{'run':38s} {'landed':>6s} {'sim s':>6s} {'wall s':>7s} {'RTF':>6s} {'RTF*':>6s} {'render ms':>9s} {'detect ms':>9s} {'offset m':>8s}")
    print("(RTF* excludes the first frame's kernel compile; render ms includes the camera model)")
    from alight.config import replace_path

    base = load_scenario("default")
    sky = base.scenario.sun.model
    md = base.render.max_depth
    runs = [(f"rendered 320x240 {sky} {s} spp, max_depth {md}", replace_path(base, "render.spp", s))
            for s in (args.spp or [2])]
    runs.append(("  same, max_depth 3 (one bounce)", replace_path(base, "render.max_depth", 3)))
    full = replace_path(base, "scenario.sun.model", "sunsky")
    runs.append((f"rendered 320x240 sunsky (full) 2 spp, max_depth {md}", full))
    runs.append(("geometric (same flight)", dataclasses.replace(base, camera_mode="geometric")))
    for name, cfg in runs:
        with tempfile.TemporaryDirectory() as tmp:
            m = run_landing(cfg, tmp, progress=False)
        off = m.get("touchdown", {}).get("offset_from_tag_m")
        rm = m["render_ms_median"]
        print(f"{name:38s} {str(m['landed']):>6s} {m['sim_time_s']:6.1f} {m['wall_time_s']:7.1f} {m['real_time_factor']:6.2f} "
              f"{m.get('real_time_factor_after_first_frame', float('nan')):6.2f} "
              f"{rm if rm is None else round(rm, 1)!s:>9s} {m['detect_ms_median']:9.2f} {off if off is None else round(off, 3)!s:>8s}",
              flush=True)


if __name__ == "__main__":
    main()
