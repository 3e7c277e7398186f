"""Render fidelity on real tiny renders: the denoiser (render/denoise.py, OIDN with Mitsuba's AOV
guides), motion blur against its analytic form, and what `alight doctor` says of GPU and denoiser."""

import numpy as np
import pytest

from alight.detector.backends.apriltag3 import AprilTag3Backend
from alight.render.camera import CameraConfig
from alight.render.dataset import tag_truths
from alight.render.scene import RenderConfig, SceneRenderer
from alight.render.sensor import IdealSensor
from alight.scenes.approach import ApproachConfig
from alight.scenes.scenario import ScenarioConfig, world_states
from alight.scenes.sun import SunConfig

SC = ScenarioConfig(sun=SunConfig(model="sunsky-fast", elevation_deg=50.0, azimuth_deg=30.0),
                    approach=ApproachConfig(kind="hover", start_offset=(-0.3, 0.2, 2.0), yaw_offset_deg=15.0))
CAM = CameraConfig(width_px=160, height_px=120, fov_deg=60.0)


@pytest.fixture(scope="module")
def renders():
    st = world_states(SC, np.array([0.5]))[0]
    ref = SceneRenderer(SC, CAM, RenderConfig(spp=256)).render(st, seed=1)
    raw = SceneRenderer(SC, CAM, RenderConfig(spp=2)).render(st, seed=7)
    r = SceneRenderer(SC, CAM, RenderConfig(spp=2, denoise="oidn"))
    dn = r.render(st, seed=7)
    return st, r, ref, raw, dn


def _tag_box(r, st):
    c = tag_truths(r, st)[0].corners()
    (x0, y0), (x1, y1) = np.floor(c.min(axis=0)).astype(int), np.ceil(c.max(axis=0)).astype(int)
    return slice(max(y0, 0), y1 + 1), slice(max(x0, 0), x1 + 1)


def _gray8(img, r):
    png = IdealSensor().deliver(img, r.metering_exposure())
    return np.round(png.astype(float) @ [0.299, 0.587, 0.114]).astype(np.uint8)


def test_denoised_tag_region_is_within_tolerance_of_a_256_spp_reference(renders):
    """On the tag's region the 2-spp OIDN render is within 15% RMS of the 256-spp reference
    (relative to its mean; measured 12.7%, the raw 2-spp render 22.7%, 4 spp 15.9%: most of
    what remains is the edges' coverage aliasing at 2 samples, which no denoiser recovers),
    at most 0.65x the raw render's error, and keeps the mean radiance within 2%."""
    st, r, ref, raw, dn = renders
    ys, xs = _tag_box(r, st)
    m = ref[ys, xs].mean()
    e_raw = np.sqrt(np.mean((raw[ys, xs] - ref[ys, xs]) ** 2)) / m
    e_dn = np.sqrt(np.mean((dn[ys, xs] - ref[ys, xs]) ** 2)) / m
    assert e_dn < 0.15 and e_dn < 0.65 * e_raw, (e_dn, e_raw)
    assert abs(dn[ys, xs].mean() / m - 1.0) < 0.02
    assert dn.shape == ref.shape and dn.dtype == np.float32 and np.all(np.isfinite(dn)) and dn.min() >= 0.0


def test_denoised_tag_is_detected_where_the_geometry_puts_it(renders):
    """AprilTag 3 finds the denoised tag's corners within 0.5 px of the projected corners:
    the denoiser does not move the tag's edges."""
    st, r, _, _, dn = renders
    dets = AprilTag3Backend(families=("tag36h11",)).detect(_gray8(dn, r))
    assert [d.tag_id for d in dets] == [0]
    err = np.linalg.norm(dets[0].corners_px - tag_truths(r, st)[0].corners(), axis=1)
    assert err.max() < 0.5, err


def test_edge_fit_corners_of_the_256_spp_render_are_the_projected_corners(renders):
    """The render's ground truth checked by a measurement with no corner model of its own
    (line fits to the square's sides, eval/corners.py): on the 256-spp render of a 37-px tag,
    turned 15 deg, every corner within 0.05 px of the projected one (measured 0.009-0.017;
    aruco's CORNER_REFINE_SUBPIX on the same image: 0.6-1.4 px); the 2-spp renders, raw and
    denoised, within 0.35 px (measured <= 0.24)."""
    from alight.detector.backends.aruco import ArucoBackend
    from alight.eval.corners import edge_fit_corners

    st, r, ref, raw, dn = renders
    truth = tag_truths(r, st)[0].corners()
    for img, tol in ((ref, 0.05), (raw, 0.35), (dn, 0.35)):
        g = _gray8(img, r)
        approx = [d for d in ArucoBackend(corner_refinement="subpix").detect(g) if d.tag_id == 0][0].corners_px
        err = np.linalg.norm(edge_fit_corners(g, approx) - truth, axis=1)
        assert err.max() < tol, (tol, err)


def test_denoise_setting_is_validated_by_name():
    with pytest.raises(ValueError, match="denoise"):
        RenderConfig(denoise="optix")


def test_doctor_says_which_gpu_and_denoiser_and_why(capsys):
    import importlib.metadata

    from alight.cli import main
    from alight.render.backend import _cuda_present

    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    gpu = next(line for line in out.splitlines() if line.startswith("GPU: "))
    assert ("cuda_ad_" in gpu) == _cuda_present() and ("libcuda.so.1" in gpu)
    assert f"pyoidn {importlib.metadata.version('pyoidn')}" in out


def test_motion_blur_matches_the_analytic_blur_of_a_moving_square():
    """A camera sliding 8 px sideways (parallel to the tag's plane) during the exposure:
    the mean of 16 sub-frame renders (SceneRenderer.render_exposure) against the sharp
    render convolved with the analytic 8-px box along the motion, on the tag's region:
    within 4% RMS (of its mean), while the sharp render itself is 5x further off."""
    import dataclasses

    from scipy import ndimage

    from alight.config import from_dict

    sc = from_dict(ScenarioConfig, {"sun": {"model": "directional", "elevation_deg": 60.0, "azimuth_deg": 30.0},
                                    "quadrotor": {"cast_shadow": False},
                                    "approach": {"kind": "hover", "start_offset": [0.0, 0.0, 2.0]}})
    r = SceneRenderer(sc, CAM, RenderConfig(spp=64))
    st = world_states(sc, np.array([0.0]))[0]
    f = r.K[0, 0]
    depth = float((np.linalg.inv(st.T_WC) @ st.T_WF)[2, 3])
    L = 8.0                                                   # blur length [px] along the image x axis
    x_C_W = st.T_WC[:3, 0]                                     # the camera's x axis in W
    subs = []
    for j in range(16):
        T = st.T_WC.copy()
        T[:3, 3] += x_C_W * ((j + 0.5) / 16 - 0.5) * L * depth / f
        subs.append(dataclasses.replace(st, T_WC=T))
    blurred = SceneRenderer(sc, CAM, RenderConfig(spp=16)).render_exposure(st, subs, seed=3)
    sharp = r.render(st, seed=5)
    # moving the camera by +d moves the image by -d: average the sharp image over the shifts
    shifts = -((np.arange(64) + 0.5) / 64 - 0.5) * L
    analytic = np.mean([ndimage.shift(sharp, (0.0, s, 0.0), order=1, mode="nearest") for s in shifts], axis=0)
    ys, xs = _tag_box(r, st)
    m = analytic[ys, xs].mean()
    err = np.sqrt(np.mean((blurred[ys, xs] - analytic[ys, xs]) ** 2)) / m
    err_sharp = np.sqrt(np.mean((sharp[ys, xs] - analytic[ys, xs]) ** 2)) / m
    assert err < 0.04 and err_sharp > 5.0 * err, (err, err_sharp)
