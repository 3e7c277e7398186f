"""The ``alight`` command line: thin verbs over importable functions.

Each verb parses its arguments and calls one function; errors in the input (config
keys, files) end with a one-line message naming the offending key or file and exit
status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .config import ConfigError


def _add_config_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--preset", help="built-in dataset preset (see `alight dataset --list-presets`)")
    g.add_argument("--config", help="dataset config TOML file (see presets/*.toml for the format)")


def cmd_dataset(args) -> int:
    from .render import dataset as ds

    if args.list_presets:
        for name in ds.list_presets():
            print(name)
        return 0
    if args.action == "info":
        if not args.path:
            raise ConfigError("", "usage: alight dataset info DIR")
        s = ds.summarize(args.path)
        print(json.dumps(s, indent=2) if args.json else ds.format_summary(s))
        return 0
    if args.action is not None or args.path is not None:
        raise ConfigError("", f"unexpected argument {args.action or args.path!r}; did you mean `alight dataset info DIR`?")
    if not args.out:
        raise ConfigError("", "--out DIR is required")
    cfg = ds.load_config(args.preset or (None if args.config else "shadow-sweep"), args.config)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    summary = ds.generate(cfg, args.out, workers=workers, overwrite=args.overwrite, progress=not args.quiet)
    print(ds.format_summary(summary))
    return 0


def cmd_render(args) -> int:
    import numpy as np

    from .render import dataset as ds
    from .render.imageio import write_exr, write_png
    from .render.scene import SceneRenderer
    from .render.sensor import IdealSensor
    from .scenes.scenario import world_states

    cfg = ds.load_config(args.preset or (None if args.config else "shadow-sweep"), args.config)
    seqs = ds.expand(cfg)
    if not 0 <= args.sequence < len(seqs):
        raise ConfigError("--sequence", f"{args.sequence} is out of range (0..{len(seqs) - 1})")
    seq = seqs[args.sequence]
    if not 0 <= args.frame < seq.n_frames:
        raise ConfigError("--frame", f"{args.frame} is out of range (0..{seq.n_frames - 1})")
    rcfg = seq.config.render
    r = SceneRenderer(seq.config.scenario, seq.config.camera, rcfg)
    st = world_states(seq.config.scenario, seq.times()[[args.frame]])[0]
    i = seq.first_frame + args.frame
    seed = ds.mitsuba_seed(cfg.seed, i)
    img = r.render(st, seed, spp=args.spp)
    exposure = r.metering_exposure()
    png = IdealSensor().deliver(img, exposure, ds.frame_rng(cfg.seed, i))
    write_png(args.out, png)
    if args.exr:
        write_exr(args.exr, img)
    rec = ds.frame_record(r, seq, args.frame, st, seed, exposure)
    if args.json:
        print(rec.to_json())
    else:
        print(f"wrote {args.out} ({png.shape[1]}x{png.shape[0]}, variant {r.variant_choice.variant}, "
              f"sequence {seq.index} frame {args.frame}, t = {st.t:.2f} s, exposure {exposure:.3g})")
        for t in rec.tags:
            print(f"  {t.family} id {t.tag_id}: in frame {t.in_frame}, visible {t.visible}, side {t.side_px:.1f} px, "
                  f"shadow fraction {t.shadow_fraction:.2f}")
    _ = np
    return 0


def cmd_doctor(args) -> int:
    from .render.backend import choose_variant, find_libllvm

    path, reason = find_libllvm()
    c = choose_variant("auto")
    print(f"Mitsuba variant: {c.variant} ({c.reason})")
    print(f"libLLVM: {path or 'none'} ({reason})")
    try:
        from .render.backend import load_mitsuba, versions

        mi, dr, _ = load_mitsuba("auto")
        print(f"mitsuba {mi.__version__}, drjit {dr.__version__}; variants in this build: {', '.join(mi.variants())}")
    except Exception as e:  # doctor reports, it does not fail
        print(f"Mitsuba could not be loaded: {e}")
    print(f"CPU cores: {os.cpu_count()}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="alight", description="Vision-based quadrotor landing on a moving platform: "
                                "physically based datasets, detector scoring, closed-loop landing.")
    sub = p.add_subparsers(dest="verb", required=True)

    d = sub.add_parser("dataset", help="render a dataset (or `alight dataset info DIR` to summarise one)",
                       description="Render a shadow-stress dataset: `alight dataset --preset shadow-sweep --out data/sweep`. "
                                   "Re-running the same command resumes an interrupted run. "
                                   "`alight dataset info DIR` summarises an existing dataset.")
    d.add_argument("action", nargs="?", choices=["info"], help="'info': summarise the dataset at PATH")
    d.add_argument("path", nargs="?", help="dataset folder (with 'info')")
    _add_config_args(d)
    d.add_argument("--out", help="output folder")
    d.add_argument("--workers", type=int, default=None, help="render processes (default: CPU cores); output is identical for any N")
    d.add_argument("--overwrite", action="store_true", help="replace a dataset of a different config in --out")
    d.add_argument("--list-presets", action="store_true", help="list the built-in presets and exit")
    d.add_argument("--json", action="store_true", help="with 'info': print the summary as JSON")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_dataset)

    r = sub.add_parser("render", help="render one frame to a PNG for a quick look",
                       description="Render one frame of a preset/config to PNG (all CPU threads) and print its ground truth.")
    _add_config_args(r)
    r.add_argument("--sequence", type=int, default=0, help="sequence index (default 0)")
    r.add_argument("--frame", type=int, default=0, help="frame index within the sequence (default 0)")
    r.add_argument("--out", default="frame.png", help="PNG path (default frame.png)")
    r.add_argument("--exr", help="also write the linear EXR here")
    r.add_argument("--spp", type=int, default=None, help="override samples per pixel")
    r.add_argument("--json", action="store_true", help="print the frame's ground-truth record as JSON")
    r.set_defaults(func=cmd_render)

    doc = sub.add_parser("doctor", help="which Mitsuba variant alight uses and why",
                         description="Print the Mitsuba variant alight will use, why, and the libraries found.")
    doc.set_defaults(func=cmd_doctor)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"alight {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as e:
        print(f"alight {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except Exception as e:  # DatasetExistsError and friends: one clear line
        from .render.dataset import DatasetExistsError

        if isinstance(e, DatasetExistsError):
            print(f"alight {args.verb}: error: {e}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
