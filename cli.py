"""The ``alight`` command line: thin verbs over importable functions.

Each verb parses its arguments and calls one function; errors in the input (config
keys, files) end with a one-line message naming the offending key or file and exit
status 2, without a traceback (``ConfigError``, ``InputError``, ``OSError``); any other
exception is a bug: its traceback is shown and the exit status is 70.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import traceback
from pathlib import Path

from .config import ConfigError, InputError

#: Exit status of an internal error (a bug; sysexits' EX_SOFTWARE): 2 is bad input, 1 a flight that did not land.
EXIT_INTERNAL = 70


def _add_out_and_quiet(p: argparse.ArgumentParser, out_help: str, required: bool = False) -> None:
    """The output folder and the progress switch every long-running verb has."""
    p.add_argument("--out", required=required, help=out_help)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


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
    if args.camera:
        cfg = ds.apply_camera_option(cfg, args.camera)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    summary = ds.generate(cfg, args.out, workers=workers, overwrite=args.overwrite, progress=not args.quiet,
                          scheduler=args.scheduler, scheduler_file=args.scheduler_file)
    print(ds.format_summary(summary))
    return 0


def cmd_render(args) -> int:
    from .render import dataset as ds
    from .render.imageio import write_exr, write_png

    cfg = ds.load_config(args.preset or (None if args.config else "shadow-sweep"), args.config)
    if args.camera:
        cfg = ds.apply_camera_option(cfg, args.camera)
    sensor = cfg.camera.sensor
    replay = sensor.model == "physical" and sensor.exposure == "auto" and not args.no_ae_replay
    if replay and args.frame > 0:
        print(f"note: auto-exposure: rendering frames 0-{args.frame - 1} first for this frame's exposure, as the dataset "
              f"does (--no-ae-replay starts from the metered exposure instead)", file=sys.stderr)
    img, d, rec = ds.render_single(cfg, args.sequence, args.frame, spp=args.spp, replay_auto_exposure=replay)
    write_png(args.out, d.srgb8)
    if args.exr:
        write_exr(args.exr, img)
    if args.png16 and d.png16 is None:
        print(f"note: no --png16 written: this camera ({ds.camera_label(cfg.camera)}) delivers no 16-bit image",
              file=sys.stderr)
    elif args.png16:
        write_png(args.png16, d.png16)
    if args.json:
        print(rec.to_json())
    else:
        print(f"wrote {args.out} ({d.srgb8.shape[1]}x{d.srgb8.shape[0]}, sequence {rec.sequence} frame "
              f"{rec.index_in_sequence}, t = {rec.t:.2f} s, exposure {d.exposure:.3g})")
        for t in rec.tags:
            print(f"  {t.family} id {t.tag_id}: in frame {t.in_frame}, visible {t.visible}, side {t.side_px:.1f} px, "
                  f"shadow fraction {t.shadow_fraction:.2f}")
    return 0


def cmd_score(args) -> int:
    from .eval.score import ScoreConfig, score

    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    if not variants:
        raise ConfigError("--variants", "give at least one variant, e.g. gray,invariant+window")
    det = _detector_config(args)
    out = args.out or str(Path(args.dataset) / "scores")
    s = score(args.dataset, variants, out, ScoreConfig(detector=det, input=args.input), progress=not args.quiet)
    print(s["table"])
    print(f"\nwrote {s['out']}/summary.json, summary.md, <variant>.jsonl and plots/")
    if args.input != "delivered":
        print("note: ORACLE input: the detectors read the renderer's noiseless radiance (exr/), not what the camera "
              "delivers; these scores are ground-truth studies, not the method's performance", file=sys.stderr)
    return 0


def _detector_config(args):
    """DetectorConfig from the CLI flags, validated like a config file (errors name the key)."""
    from .config import from_dict
    from .detector.pipeline import DetectorConfig

    d = {"backend": args.backend, "quad_decimate": args.quad_decimate}
    if args.alpha is not None:
        d["alpha"] = args.alpha
    return from_dict(DetectorConfig, d, "detector")


def cmd_detect(args) -> int:
    import numpy as np

    from .detector.pipeline import TagDetector, parse_variant
    from .render.imageio import write_png
    from .scenes import tags as _tags

    path = Path(args.image)
    v = parse_variant(args.variant)
    srgb, linear = _detect_input(path)
    H, W = srgb.shape[:2]
    if args.K:
        try:
            fx, fy, cx, cy = (float(t) for t in args.K.split(","))
        except ValueError:
            raise ConfigError("--K", f"expected fx,fy,cx,cy, got {args.K!r}") from None
        if not (fx > 0 and fy > 0 and np.isfinite([fx, fy, cx, cy]).all()):
            raise ConfigError("--K", f"focal lengths must be > 0 and all values finite, got {args.K!r}")
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    else:
        if args.fov_deg is None and args.tag_size is not None:
            raise ConfigError("--tag-size", "a metric pose needs the camera: give --K fx,fy,cx,cy or --fov-deg "
                                            "(alight does not guess a field of view)")
        fov = 90.0 if args.fov_deg is None else args.fov_deg   # no pose is computed: K only sizes the search
        if not 0 < fov < 180:
            raise ConfigError("--fov-deg", f"{fov} is out of range (allowed: > 0 and < 180)")
        fx = (W / 2) / np.tan(np.radians(fov) / 2)
        K = np.array([[fx, 0, W / 2 - 0.5], [0, fx, H / 2 - 0.5], [0, 0, 1.0]])
    ncodes = _tags.family_layout(args.family).ncodes
    try:
        ids = [int(t) for t in args.ids.split(",")] if args.ids else list(range(ncodes))
    except ValueError:
        raise ConfigError("--ids", f"expected comma-separated integers, got {args.ids!r}") from None
    if any(not 0 <= i < ncodes for i in ids):
        raise ConfigError("--ids", f"{args.family} ids are 0..{ncodes - 1}, got {args.ids!r}")
    if args.tag_size is not None and not args.tag_size > 0:
        raise ConfigError("--tag-size", f"must be > 0, got {args.tag_size}")
    if args.variant != "gray" and ("window" in args.variant or "resize" in args.variant):
        print("note: window/resize need a previous frame; on a single image they search the full frame", file=sys.stderr)
    targets = {(args.family, i): (args.tag_size, 0) for i in ids}
    det = TagDetector(v, _detector_config(args), K, targets=targets)
    fd = det.process(srgb8=srgb, linear=linear)
    dets = [d for d in fd.detections if d.tag_id in ids]
    rows = [{"family": d.family, "id": d.tag_id, "corners_px": d.corners_px.tolist(), "hamming": d.hamming,
             "margin": d.margin, **({"T_CF": d.T_CF.tolist(), "distance_m": float(np.linalg.norm(d.T_CF[:3, 3]))}
                                    if d.T_CF is not None else {})} for d in dets]
    if args.json:
        print(json.dumps(rows))
    else:
        print(f"{path}: {len(rows)} detection(s), variant {v.name}, {1e3 * fd.latency_s:.1f} ms")
        for r in rows:
            c = np.asarray(r["corners_px"]).mean(axis=0)
            pose = f", {r['distance_m']:.3f} m away" if "distance_m" in r else ""
            print(f"  {r['family']} id {r['id']}: centre ({c[0]:.1f}, {c[1]:.1f}) px, hamming {r['hamming']}, "
                  f"margin {r['margin']:.1f}{pose}")
    if args.overlay:
        import cv2

        over = np.ascontiguousarray(srgb[..., ::-1])
        for d in dets:
            pts = np.round(d.corners_px * 4).astype(np.int32)  # 2 fractional bits; OpenCV draws in pixel-centre coordinates
            cv2.polylines(over, [pts], True, (0, 255, 0), 1, cv2.LINE_AA, shift=2)
            c0 = tuple(int(x) for x in np.round(d.corners_px[0]))
            cv2.circle(over, c0, 3, (0, 0, 255), -1)
            cv2.putText(over, str(d.tag_id), tuple(int(x) for x in d.center_px), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 0, 255), 1)
        write_png(args.overlay, over[..., ::-1])
    return 0


def _rgb(img, path: Path):
    """Any PNG/JPEG layout as (H, W, 3): gray repeated, gray+alpha's gray, RGBA's RGB."""
    import numpy as np

    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[2] not in (1, 2, 3, 4) or min(img.shape[:2]) < 1:
        raise InputError(f"{path}: unsupported image layout {img.shape} (expected gray, gray+alpha, RGB or RGBA)")
    c = img.shape[2]
    return np.repeat(img[..., :1], 3, axis=2) if c <= 2 else np.ascontiguousarray(img[..., :3])


def _detect_input(path: Path):
    """``(srgb8, linear)`` of an image for ``alight detect``: an EXR is linear radiance
    (scaled to its 99.5th percentile for the 8-bit view), a 16-bit PNG LINEAR counts (raw
    camera output), an 8-bit image sRGB (linearised for the invariant)."""
    import numpy as np

    from .render.imageio import read_exr, read_png
    from .render.sensor import srgb_decode, srgb_encode

    if path.suffix.lower() == ".exr":
        linear = read_exr(path)
        scale = float(np.percentile(linear, 99.5)) or 1.0
        return np.round(srgb_encode(linear / scale) * 255).astype(np.uint8), linear
    img = _rgb(read_png(path), path)
    if img.dtype not in (np.uint8, np.uint16):
        raise InputError(f"{path}: unsupported pixel type {img.dtype} (expected an 8- or 16-bit PNG/JPEG, or an EXR)")
    if img.dtype == np.uint16:
        linear = img.astype(np.float32)
        return np.round(srgb_encode(linear / 65535.0) * 255).astype(np.uint8), linear
    return img, srgb_decode(img)


def cmd_estimate(args) -> int:
    from .eval.estimate import EstimateConfig, ScoresNotFoundError, run_estimate

    cfg = _config_or_default(EstimateConfig, args.config)
    try:
        m = run_estimate(args.path, args.variant, args.out, cfg, progress=not args.quiet)
    except ScoresNotFoundError as e:
        raise ConfigError("", str(e)) from e
    print(m["summary_text"])
    return 0


def cmd_calibrate(args) -> int:
    from .eval.calibrate import run_calibrate, summary_text
    from .eval.estimate import ScoresNotFoundError

    try:
        res = run_calibrate(args.path, args.variant, args.out, tuple(args.range))
    except ScoresNotFoundError as e:
        raise ConfigError("", str(e)) from e
    print(summary_text(res))
    print(f"wrote {args.out}/calibration.json, noise.toml ([noise] for `alight estimate --config`; the same keys "
          "go under [measurement_noise] in a landing scenario)")
    return 0


def _config_or_default(cls, path):
    from . import config as _config

    return _config.load_toml(cls, path) if path else cls()


def cmd_land(args) -> int:
    from .runtime import interrupts_held

    # A Ctrl-C during the imports and the config's loading is held, then answered with a
    # run folder that says so (a KeyboardInterrupt inside an import would leave no folder,
    # or surface as an ImportError).
    with interrupts_held(raise_after=False) as held:
        from .eval.land import format_metrics, load_scenario, run_landing, write_interrupted_start

        cfg = _land_config(args, load_scenario)
        out = args.out or f"runs/{cfg.name}"
    try:
        if held:
            write_interrupted_start(out, cfg)
            raise KeyboardInterrupt
        with _sigint_recorded() as got:
            m = run_landing(cfg, out, video=args.video, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"interrupted: the partial run is in {out} (metrics.json says status 'interrupted')", file=sys.stderr)
        raise
    if got:   # Python dropped it (it came while a finalizer ran): the flight went on to its end
        print(f"note: Ctrl-C came while Python could not stop the flight; it completed and {out} holds its "
              f"complete outputs", file=sys.stderr)
        return 130
    print(format_metrics(m))
    video = [p.name for p in (Path(out) / "camera.mp4", Path(out) / "camera.png") if p.exists()]
    if args.video and not video:
        print("note: --video records rendered frames; a geometric run has none", file=sys.stderr)
    print(f"wrote {out}/metrics.json, trajectory.csv, detections.jsonl, top_view.png, altitude_distance.png, "
          f"estimate_vs_truth.png{''.join(', ' + v for v in video)}")
    return 0 if m["landed"] else 1


@contextlib.contextmanager
def _sigint_recorded():
    """Ctrl-C raises KeyboardInterrupt as usual, and is also recorded: Python swallows a
    KeyboardInterrupt raised inside a finalizer (``Exception ignored in ...``), and the
    caller can then still answer the user's Ctrl-C."""
    from .runtime import sigint_handler

    got: list[int] = []

    def handler(signum, frame):
        got.append(signum)
        raise KeyboardInterrupt

    with sigint_handler(handler):
        yield got


def _land_config(args, load_scenario):
    """The land config of ``alight land``'s flags (errors name the flag)."""
    from .config import replace_path

    cfg = load_scenario(None if args.config else args.scenario, args.config)
    for flag, key, value in (("--camera", "camera_mode", args.camera), ("--variant", "variant", args.variant),
                             ("--seed", "seed", args.seed)):
        if value is not None:
            try:
                cfg = replace_path(cfg, key, value)  # validated like the scenario file
            except (ConfigError, ValueError) as e:
                raise ConfigError(flag, str(e)) from e
    return cfg


def cmd_campaign(args) -> int:
    from .eval.campaign import format_summary, list_presets, load_campaign, run_campaign

    if args.list_presets:
        for name in list_presets():
            print(name)
        return 0
    cfg, source = load_campaign(args.preset, args.config)
    executor = _executor_config(args)
    out = args.out or f"campaigns/{cfg.name}"
    s = run_campaign(cfg, out, executor, source=source, progress=not args.quiet, overwrite=args.overwrite,
                     retry_failed=args.retry_failed, report=not args.no_report)
    print(format_summary(s, out))
    unfinished = s["trials"] - s["finished"]
    if unfinished:
        print(f"note: {unfinished} trial(s) were lost with their worker; run the same command again to fly them",
              file=sys.stderr)
    return 1 if unfinished else 0


def _executor_config(args):
    """ExecutorConfig from --workers / --scheduler / --scheduler-file (errors name the flag)."""
    from .runtime.executor import ExecutorConfig

    try:
        return ExecutorConfig(workers=args.workers if args.workers is not None else 0, scheduler=args.scheduler,
                              scheduler_file=args.scheduler_file)
    except ValueError as e:
        flag = str(e).split(":", 1)[0].replace("_", "-")
        raise ConfigError(f"--{flag}", str(e).split(": ", 1)[-1]) from e


def cmd_report(args) -> int:
    from .eval.report import write_report

    if not (Path(args.campaign) / "trials.parquet").is_file():
        raise ConfigError("", f"{args.campaign} holds no campaign results (no trials.parquet)")
    paths = write_report(args.campaign)
    print(f"wrote {paths['html']}, {paths['md']} and {len(paths['plots'])} plots in {Path(args.campaign) / 'plots'}")
    return 0


def cmd_doctor(args) -> int:
    from .render.backend import choose_variant, find_libllvm

    path, reason = find_libllvm()
    c = choose_variant("auto")
    print(f"Mitsuba variant: {c.variant} ({c.reason})")
    print(f"libLLVM: {path or 'none'} ({reason})")
    try:
        from .render.backend import load_mitsuba

        mi, dr, _ = load_mitsuba("auto")
        print(f"mitsuba {mi.__version__}, drjit {dr.__version__}; variants in this build: {', '.join(mi.variants())}")
    except Exception as e:  # doctor reports, it does not fail
        print(f"Mitsuba could not be loaded: {e}")
    from .render.backend import gpu_status
    from .render.denoise import status as denoise_status

    print(f"GPU: {gpu_status()}")
    print(f"denoiser (render.denoise = 'oidn'): {denoise_status()}")
    print(f"CPU cores: {os.cpu_count()}")
    return 0


def _add_dataset(sub) -> None:
    d = sub.add_parser("dataset", help="render a dataset (or `alight dataset info DIR` to summarise one)",
                       description="Render a shadow-stress dataset: `alight dataset --preset shadow-sweep --out data/sweep`. "
                                   "Re-running the same command resumes an interrupted run. "
                                   "`alight dataset info DIR` summarises an existing dataset.")
    d.add_argument("action", nargs="?", choices=["info"], help="'info': summarise the dataset at PATH")
    d.add_argument("path", nargs="?", help="dataset folder (with 'info')")
    _add_config_args(d)
    _add_out_and_quiet(d, "output folder")
    d.add_argument("--camera", help="camera model: 'rgb' (default), 'spectral' (Nikon D5100 curves) or "
                                    "'spectral:<name>' (nikon-d5100, sigma-sd-merrill, narrowband)")
    d.add_argument("--workers", type=int, default=None, help="render processes (default: CPU cores; 1: in this process); "
                                                           "output is identical for any N")
    g = d.add_mutually_exclusive_group()
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="render on the workers of this running dask scheduler (they must see --out at the same path); "
                        "--workers then only sizes the tasks")
    g.add_argument("--scheduler-file", metavar="FILE", help="as --scheduler, from `dask scheduler --scheduler-file FILE`")
    d.add_argument("--overwrite", action="store_true", help="replace a dataset of a different config in --out")
    d.add_argument("--list-presets", action="store_true", help="list the built-in presets and exit")
    d.add_argument("--json", action="store_true", help="with 'info': print the summary as JSON")
    d.set_defaults(func=cmd_dataset)


def _add_render(sub) -> None:
    r = sub.add_parser("render", help="render one frame to a PNG for a quick look",
                       description="Render one frame of a preset/config to PNG (all CPU threads) and print its ground truth.")
    _add_config_args(r)
    r.add_argument("--sequence", type=int, default=0, help="sequence index (default 0)")
    r.add_argument("--frame", type=int, default=0, help="frame index within the sequence (default 0)")
    r.add_argument("--out", default="frame.png", help="PNG path (default frame.png)")
    r.add_argument("--exr", help="also write the linear EXR here (the renderer's noiseless radiance, before the sensor)")
    r.add_argument("--png16", help="also write the delivered 16-bit linear PNG here (the physical sensor, the default)")
    r.add_argument("--camera", help="camera model: rgb, spectral or spectral:<name> (as for `alight dataset`)")
    r.add_argument("--spp", type=int, default=None, help="override samples per pixel")
    r.add_argument("--no-ae-replay", action="store_true",
                   help="auto-exposure: start the frame from the metered exposure instead of rendering the frames "
                        "before it (fast; its exposure then differs from the dataset's)")
    r.add_argument("--json", action="store_true", help="print the frame's ground-truth record as JSON")
    r.set_defaults(func=cmd_render)


def _add_score(sub) -> None:
    sc = sub.add_parser("score", help="score detector variants on a dataset",
                        description="Run detector variants over a dataset and score them against its ground truth: "
                                    "`alight score data/sweep --variants gray,invariant,invariant+window --out scores/sweep`.")
    sc.add_argument("dataset", help="dataset folder (from `alight dataset`)")
    sc.add_argument("--variants", default="gray,invariant,invariant+window,invariant+window+resize+nested",
                    help="comma-separated variants; parts gray|invariant|window|resize|nested joined by '+'")
    _add_out_and_quiet(sc, "output folder (default DATASET/scores)")
    sc.add_argument("--backend", default="apriltag3", choices=["apriltag3", "aruco"])
    sc.add_argument("--quad-decimate", type=float, default=2.0, help="AprilTag 3 quad_decimate (default 2)")
    sc.add_argument("--alpha", type=float, default=None, help="invariant a (default: camera peaks, else entropy estimate)")
    sc.add_argument("--input", default="delivered", choices=["delivered", "oracle-radiance"],
                    help="'delivered' (default): what the dataset's camera delivers (gray: png/ 8-bit sRGB; invariant: "
                         "png16/ 16-bit linear, else png/ decoded to linear); 'oracle-radiance': the renderer's "
                         "noiseless EXR, labelled ORACLE and written to OUT/oracle-radiance/")
    sc.set_defaults(func=cmd_score)


def _add_detect(sub) -> None:
    de = sub.add_parser("detect", help="detect tags in one image (PNG, JPEG or EXR)",
                        description="Detect AprilTags in a single image from any camera and print them.")
    de.add_argument("image")
    de.add_argument("--variant", default="gray", help="gray or invariant (window/resize need a sequence)")
    de.add_argument("--family", default="tag36h11", choices=["tag36h11", "tag16h5", "tagCustom48h12"])
    de.add_argument("--ids", help="comma-separated ids to report (default: all)")
    de.add_argument("--tag-size", type=float, help="tag size [m] (the detected square's edge): enables the pose")
    de.add_argument("--fov-deg", type=float, default=None,
                    help="horizontal field of view [deg] for the pose when --K is not given (one of them is required "
                         "with --tag-size)")
    de.add_argument("--K", help="intrinsics fx,fy,cx,cy [px], OpenCV pixel-centre convention")
    de.add_argument("--backend", default="apriltag3", choices=["apriltag3", "aruco"])
    de.add_argument("--quad-decimate", type=float, default=2.0)
    de.add_argument("--alpha", type=float, default=None, help="invariant a (default: entropy estimate on this image)")
    de.add_argument("--json", action="store_true", help="print the detections as a JSON list")
    de.add_argument("--overlay", help="write the image with the detections drawn to this PNG")
    de.set_defaults(func=cmd_detect)


def _add_scored_variant(p: argparse.ArgumentParser, variant_help: str) -> None:
    """The scored dataset and the variant of it that a verb reads."""
    p.add_argument("path", help="scores folder (from `alight score`) or dataset folder (uses DATASET/scores)")
    p.add_argument("--variant", required=True, help=variant_help)


def _add_estimate(sub) -> None:
    es = sub.add_parser("estimate", help="run the measurement chain and EKF over a scored dataset",
                        description="Turn a scored variant's detections into target estimates (camera -> gimbal -> "
                                    "body-planar -> world, then the two-wheel EKF at 200 Hz) and score them against the "
                                    "platform's true state: `alight estimate scores/sweep --variant invariant+window "
                                    "--out est/sweep`.")
    _add_scored_variant(es, "the scored detector variant to use")
    _add_out_and_quiet(es, "output folder", required=True)
    es.add_argument("--config", help="EstimateConfig TOML (EKF noise, measurement model, latency)")
    es.set_defaults(func=cmd_estimate)


def _add_calibrate(sub) -> None:
    ca = sub.add_parser("calibrate", help="fit the measurement noise model to a scored dataset",
                        description="Fit the filter's measurement model (white corner noise sigma_px / "
                                    "sigma_common_px by maximum likelihood, the detector's systematic range and image "
                                    "offsets per sequence) to a scored variant's detections against the dataset's "
                                    "truth: `alight calibrate scores/sweep --variant invariant+window --out cal/sweep`.")
    _add_scored_variant(ca, "the scored detector variant to calibrate")
    ca.add_argument("--out", required=True, help="output folder (calibration.json, noise.toml)")
    ca.add_argument("--range", nargs=2, type=float, default=[0.0, math.inf], metavar=("MIN", "MAX"),
                    help="[m] use only detections of tags this far from the camera (default: all)")
    ca.set_defaults(func=cmd_calibrate)


def _preset_names(prefix: str) -> list[str]:
    """The built-in presets ``presets/<prefix><name>.toml`` by name (for --help, without importing their modules)."""
    return sorted(p.stem[len(prefix):] for p in (Path(__file__).resolve().parent / "presets").glob(f"{prefix}*.toml"))


def _add_land(sub) -> None:
    la = sub.add_parser("land", help="fly a closed-loop landing with Mitsuba in the loop",
                        description="Closed loop: every camera frame rendered by Mitsuba from the true state, detected, "
                                    "estimated by the EKF; the planner and controllers fly the quadrotor onto the moving "
                                    "platform. `alight land --scenario default --out runs/demo`. Exit status 0 if it "
                                    "landed, 1 if not.")
    la.add_argument("--scenario", default="default",
                    help=f"built-in scenario (presets/land-*.toml): {', '.join(_preset_names('land-'))}")
    la.add_argument("--config", help="scenario TOML file instead of --scenario")
    _add_out_and_quiet(la, "run folder (default runs/<scenario>)")
    la.add_argument("--camera", choices=["rendered", "geometric"],
                    help="'geometric': projected corners with noise instead of rendering (fast; never the default)")
    la.add_argument("--variant", help="detector variant (default: the scenario's, invariant+window)")
    la.add_argument("--seed", type=int, help="run seed (default: the scenario's)")
    la.add_argument("--video", action="store_true", help="write the camera view with detections as camera.mp4")
    la.set_defaults(func=cmd_land)


def _add_campaign(sub) -> None:
    c = sub.add_parser("campaign", help="many seeded landings over a design of axes, on dask; resumable",
                       description="Fly a campaign of closed-loop landings (axes over any `alight land` setting, grids "
                                   "or Latin-hypercube ranges, seeds per cell) on a dask LocalCluster or an existing "
                                   "scheduler, write trials.csv / trials.parquet, one folder per trial and the report. "
                                   "Running the same command again flies only the trials not finished yet: "
                                   "`alight campaign --preset smoke --out campaigns/smoke`.")
    g = c.add_mutually_exclusive_group()
    g.add_argument("--preset", help="built-in campaign (presets/campaign-*.toml; --list-presets names them): "
                                    + ", ".join(_preset_names("campaign-")))
    g.add_argument("--config", help="campaign TOML file (see presets/campaign-*.toml for the format)")
    _add_out_and_quiet(c, "campaign folder (default campaigns/<name>)")
    c.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: CPU cores; 1: in this process); results are the same for any N")
    c.add_argument("--scheduler", help="address of an existing dask scheduler, tcp://HOST:PORT (workers elsewhere; "
                                       "--out must be on a filesystem they share)")
    c.add_argument("--scheduler-file", help="scheduler file of an existing dask scheduler (dask scheduler --scheduler-file)")
    c.add_argument("--overwrite", action="store_true", help="use an --out that holds another campaign (nothing is deleted)")
    c.add_argument("--retry-failed", action="store_true", help="fly again the trials that raised an error")
    c.add_argument("--no-report", action="store_true", help="skip the report at the end (`alight report DIR` writes it)")
    c.add_argument("--list-presets", action="store_true", help="list the built-in campaigns and exit")
    c.set_defaults(func=cmd_campaign)


def _add_report(sub) -> None:
    r = sub.add_parser("report", help="the report of a campaign: report.html, report.md, plots",
                       description="Write a campaign's report (success against platform speed with Wilson 95% "
                                   "intervals per detector, touchdown and time-to-land distributions, detection against "
                                   "shadow and sun, failures by axis, the failing trials with their re-fly commands): "
                                   "`alight report campaigns/smoke`.")
    r.add_argument("campaign", help="campaign folder (from `alight campaign`)")
    r.set_defaults(func=cmd_report)


def _add_doctor(sub) -> None:
    doc = sub.add_parser("doctor", help="which Mitsuba variant alight uses and why",
                         description="Print the Mitsuba variant alight will use, why, and the libraries found.")
    doc.set_defaults(func=cmd_doctor)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="alight", description="Vision-based quadrotor landing on a moving platform: "
                                "physically based datasets, detector scoring, closed-loop landing.")
    sub = p.add_subparsers(dest="verb", required=True)
    for add in (_add_dataset, _add_render, _add_score, _add_detect, _add_estimate, _add_calibrate, _add_land,
                _add_campaign, _add_report, _add_doctor):
        add(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ConfigError, InputError, OSError) as e:  # bad config, bad input files, unreadable/unwritable paths
        print(f"alight {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except Exception as e:  # noqa: BLE001
        from .render.dataset import DatasetExistsError
        from .runtime import is_interrupt

        if is_interrupt(e):   # a Ctrl-C that a library (Mitsuba) or an interrupted import turned into another error
            return 130
        if isinstance(e, DatasetExistsError):
            print(f"alight {args.verb}: error: {e}", file=sys.stderr)
            return 2
        # Anything else is a bug in alight, not the user's input: show where.
        traceback.print_exc()
        print(f"alight {args.verb}: internal error ({type(e).__name__}); this is a bug in alight, the traceback "
              f"above says where (exit {EXIT_INTERNAL})", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
