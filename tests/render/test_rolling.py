"""Rolling shutter (render/shutter.py) on real tiny renders: detected corners against the
per-row projection, the per-row ground truth against its own definition, band seams that
leave no trace (with a distorting lens and the denoiser), and the loop's use of it."""

import dataclasses

import numpy as np
import pytest

from alight.config import ConfigError, from_dict
from alight.detector.backends.apriltag3 import AprilTag3Backend
from alight.render.camera import CameraConfig, make_lens, project
from alight.render.dataset import ROLLING_CORNERS, SequenceCamera, camera_meta, tag_truths
from alight.render.scene import RenderConfig, SceneRenderer
from alight.render.sensor import IdealSensor
from alight.render.shutter import RowBand, rolling_corners, row_bands, row_offsets_s
from alight.scenes import tags as _tags
from alight.scenes.scenario import ScenarioConfig, world_states

# The camera glides 3 m sideways (and 1 m along) at 2 m above the tag in 1 s: at t = 0.5 s
# it moves 4.7 m/s, ~330 px/s across a 160x120 image of 60 deg.
SC = from_dict(ScenarioConfig, {"sun": {"model": "directional", "elevation_deg": 60.0, "azimuth_deg": 30.0},
                                "quadrotor": {"cast_shadow": False}, "duration": 1.0,
                                "approach": {"kind": "glide", "start_offset": [-1.5, -0.5, 2.0],
                                             "end_offset": [1.5, 0.5, 2.0]}})
READOUT = 5e-4   # [s/row]: 60 ms over the 120 rows, a slow CMOS readout, so the skew is several px
CAM = CameraConfig(width_px=160, height_px=120, fov_deg=60.0, row_readout_s=READOUT, rolling_shutter_bands=40)
T = 0.5


def _gray(r, lin):
    png = IdealSensor().deliver(lin, r.metering_exposure())
    return np.round(png.astype(float) @ [0.299, 0.587, 0.114]).astype(np.uint8)


def test_rolling_shutter_corners_match_the_per_row_projection():
    """AprilTag 3 on a rolling-shutter render (40 bands of 3 rows: the image's time error
    at most one row, 0.5 ms, ~0.2 px here) finds the corners within 0.5 px of the per-row
    ground truth, while the global projection at the frame's time is > 2 px off for some
    corner (the test can fail both ways)."""
    r = SceneRenderer(SC, CAM, RenderConfig(spp=16))
    st = world_states(SC, np.array([T]))[0]
    lin = SequenceCamera(r, 30.0).linear(st, seed=3)
    truth = tag_truths(r, st)[0]
    assert truth.corners_model == ROLLING_CORNERS and truth.in_frame
    dets = AprilTag3Backend(families=("tag36h11",)).detect(_gray(r, lin))
    assert [d.tag_id for d in dets] == [0]
    err = np.linalg.norm(dets[0].corners_px - truth.corners(), axis=1)
    glob = tag_truths(SceneRenderer(SC, dataclasses.replace(CAM, row_readout_s=0.0), RenderConfig(spp=1)), st)[0]
    assert glob.corners_model is None
    err_global = np.linalg.norm(dets[0].corners_px - glob.corners(), axis=1)
    assert err.max() < 0.5 and err_global.max() > 2.0, (err, err_global)


def test_per_row_ground_truth_puts_each_corner_at_its_own_rows_time():
    """Each ground-truth corner, re-projected with the world at the capture time of the
    row it lies on, lands where the ground truth says (within 0.02 px: the interpolation
    between the 33 sampled row times); the corners' rows differ, so their times do."""
    r = SceneRenderer(SC, CAM, RenderConfig(spp=1))
    st = world_states(SC, np.array([T]))[0]
    truth = tag_truths(r, st)[0].corners()
    corners_F = _tags.tag_corners_F(r.design.tags[0])
    for i, (u, v) in enumerate(truth):
        t_row = T + float(row_offsets_s(v, CAM.height_px, READOUT, "centre"))
        w = world_states(SC, np.array([t_row]))[0]
        T_CF = np.linalg.inv(w.T_WC) @ w.T_WF
        uv = project(r.K, corners_F @ T_CF[:3, :3].T + T_CF[:3, 3])[i]
        assert np.linalg.norm(uv - [u, v]) < 0.02, (i, uv, (u, v))
    assert np.ptp(truth[:, 1]) > 30.0


def test_rolling_corners_solves_a_constant_image_velocity_exactly():
    """A point moving down the image at vy px per row-time: its row r solves
    r = v0 + vy (r - r0) exactly, r = (v0 - vy r0) / (1 - vy); above the image it takes
    row 0's time."""
    rows = np.linspace(0.0, 99.0, 33)
    v0, vy, u0, vx = 40.0, 0.3, 10.0, -0.5            # position at row r0 = 0's time, px per row
    uv = np.stack([np.stack([u0 + vx * rows, v0 + vy * rows], axis=-1)[:, None, :],
                   np.stack([u0 + vx * rows, -20.0 + vy * rows], axis=-1)[:, None, :]], axis=1)[:, :, 0, :]
    out = rolling_corners(uv, rows)
    r = v0 / (1.0 - vy)
    np.testing.assert_allclose(out[0], [u0 + vx * r, v0 + vy * r], atol=1e-9)
    np.testing.assert_allclose(out[1], [u0, -20.0], atol=1e-9)       # never reaches the rows: row 0's time
    assert rolling_corners(np.full((33, 1, 2), np.nan), rows) is None


@pytest.mark.parametrize("denoise, limit_image, limit_band", [("none", 1.15, 1.25), ("oidn", 1.35, 1.8)])
def test_band_seams_leave_no_trace_with_a_lens(denoise, limit_image, limit_band):
    """A rolling shutter whose readout is negligible (1e-9 s/row) renders the same image
    as the global shutter up to Monte Carlo noise: the bands' film crops and their lens
    resampling (barrel distortion + vignetting) join without seams. Each difference is
    measured against the same rows' difference between two global renders (the noise
    floor): the whole image, the worst band and the rows at the seams (+-2 rows). Raw:
    measured 1.01, 1.11, 1.04. Denoised bands (each with 8 context rows) differ a little
    more from a whole-frame denoise than two of those do (OIDN sees less context): 1.17,
    1.55, 1.13 measured; the seams themselves no worse than the image."""
    cam = CameraConfig(width_px=160, height_px=120, fov_deg=60.0, distortion=(-0.1, 0.02, 0.0, 0.0, 0.0),
                       vignetting=1.0, row_readout_s=1e-9, rolling_shutter_bands=7)
    sc = dataclasses.replace(SC, approach=dataclasses.replace(SC.approach, kind="hover"))
    st = world_states(sc, np.array([T]))[0]
    rc = RenderConfig(spp=16, denoise=denoise)
    rolled = SequenceCamera(SceneRenderer(sc, cam, rc), 30.0).linear(st, seed=3)
    g = SceneRenderer(sc, dataclasses.replace(cam, row_readout_s=0.0), rc)
    a, b = g.render(st, seed=3), g.render(st, seed=11)
    assert rolled.shape == a.shape

    def ratio(rows):
        return float(np.sqrt(np.mean((rolled[rows] - a[rows]) ** 2) / np.mean((b[rows] - a[rows]) ** 2)))

    bands = row_bands(120, 7)
    seams = np.concatenate([np.arange(x.rows[0] - 2, x.rows[0] + 2) for x in bands[1:]])
    worst_band = max(ratio(slice(*x.rows)) for x in bands)
    assert ratio(slice(None)) < limit_image and ratio(seams) < limit_image and worst_band < limit_band, \
        (ratio(slice(None)), ratio(seams), worst_band)


def test_row_bands_cover_the_delivered_rows_and_their_lens_preimage():
    lens = make_lens(CameraConfig(width_px=160, height_px=120, distortion=(-0.1, 0.02, 0.0, 0.0, 0.0)))
    bands = row_bands(120, 7, lens, lens.render_size[1], context_rows=8)
    assert [b.rows[0] for b in bands][0] == 0 and bands[-1].rows[1] == 120
    assert all(x.rows[1] == y.rows[0] for x, y in zip(bands, bands[1:]))
    for b in bands:
        ys = lens.map_y[b.rows[0]:b.rows[1]]
        assert b.render_rows[0] <= np.floor(ys.min()) - 8 or b.render_rows[0] == 0
        assert b.render_rows[1] >= np.ceil(ys.max()) + 1 + 8 or b.render_rows[1] == lens.render_size[1]
    assert row_bands(120, 500)[-1] == RowBand((119, 120), (119, 120), 119.0)     # at most one band per row


def test_shutter_is_recorded_and_validated():
    meta = camera_meta(CAM)["shutter"]
    assert meta["model"] == "rolling" and meta["row_readout_s"] == READOUT
    assert meta["max_image_time_error_s"] == pytest.approx(READOUT)          # 3 rows per band: 1 row off
    assert camera_meta(CameraConfig())["shutter"]["model"] == "global"
    with pytest.raises(ValueError, match="rolling_shutter_bands"):
        CameraConfig(height_px=100, rolling_shutter_bands=101, row_readout_s=1e-4)
    assert CameraConfig(width_px=8, height_px=8).rolling_shutter_bands == 16   # a global shutter ignores it
    with pytest.raises(ConfigError, match="row_readout_s"):
        from_dict(CameraConfig, {"row_readout_s": -1.0})
