"""Detector variants: invariant math, window arithmetic, and real renders."""

import dataclasses
import math

import numpy as np
import pytest

from alight.detector.invariant import InvariantTransform, alpha_by_entropy, invariant_image
from alight.detector.pipeline import DetectorConfig, TagDetector, border_clearance_cells, clear_of_edge, parse_variant
from alight.detector.window import ResizeConfig, WindowConfig, resize_factor, roi_from_detection, scale_K
from alight.render.camera import CameraConfig
from alight.render.dataset import tag_truths
from alight.render.scene import RenderConfig, SceneRenderer
from alight.render.sensor import IdealSensor
from alight.scenes.approach import ApproachConfig
from alight.scenes.casters import CasterConfig
from alight.scenes.motion import MotionConfig
from alight.scenes.scenario import PlatformConfig, ScenarioConfig, TagConfig, world_states
from alight.scenes.spectra import alpha_from_peaks
from alight.scenes.sun import SunConfig

PEAKS = {"B": 470.0, "G": 540.0, "R": 610.0}


def test_alpha_formula():
    # a = l1 (l3 - l2) / (l2 (l3 - l1)) = 470 * 70 / (540 * 140)
    assert alpha_from_peaks(470, 540, 610) == pytest.approx(32900 / 75600, rel=1e-12)
    with pytest.raises(ValueError, match="blue < green < red"):
        alpha_from_peaks(610, 540, 470)
    # one definition: the detector's invariant and the renderer's cameras use this one
    from alight.detector import invariant
    from alight.render import spectral

    assert invariant.alpha_from_peaks is alpha_from_peaks and spectral.alpha_from_peaks is alpha_from_peaks


def _planckian_pair(rng, n=200):
    """Lit and shadowed RGB pixels whose illuminants differ as Wien's approximation says:
    channel c is scaled by m * exp(k / l_c), intensity m and colour k random per pixel."""
    rho = rng.uniform(0.05, 0.9, (n, 3))
    lit = rho * rng.uniform(0.5, 2.0, (n, 1))
    lam = np.array([PEAKS["R"], PEAKS["G"], PEAKS["B"]])  # RGB order
    # Sun (~5,500 K) against sky (~15,000 K) in Wien's approximation: k = c2 (1/T1 - 1/T2)
    # with c2 = 1.4388e7 nm K gives about 1,650 nm.
    k = rng.uniform(1000.0, 3000.0, (n, 1))
    m = rng.uniform(0.05, 0.5, (n, 1))
    shadow = lit * m * np.exp(k / lam)
    return lit.reshape(n, 1, 3), shadow.reshape(n, 1, 3)


def test_invariant_cancels_planckian_illuminant_change(rng):
    lit, shadow = _planckian_pair(rng)
    a = alpha_from_peaks(PEAKS["B"], PEAKS["G"], PEAKS["R"])
    i_lit, _ = invariant_image(lit, a)
    i_sh, _ = invariant_image(shadow, a)
    np.testing.assert_allclose(i_sh, i_lit, atol=2e-5)
    # The buffered transform gives the same numbers.
    np.testing.assert_allclose(InvariantTransform(a)(shadow), i_sh, atol=1e-6)


def test_channel_order_trap(rng):
    """Applying a to red (a BGR image read as RGB, as the authors' code did) leaves the
    shadow in the invariant image."""
    lit, shadow = _planckian_pair(rng)
    a = alpha_from_peaks(PEAKS["B"], PEAKS["G"], PEAKS["R"])
    bgr_lit, bgr_sh = lit[..., ::-1], shadow[..., ::-1]
    diff = np.abs(invariant_image(bgr_sh, a)[0] - invariant_image(bgr_lit, a)[0])
    assert np.median(diff) > 0.05


def test_invariant_bad_input():
    with pytest.raises(ValueError, match="shape"):
        invariant_image(np.zeros((4, 4)), 0.5)
    img = np.zeros((4, 4, 3), np.float32)
    img[0, 0] = np.nan
    inv, valid = invariant_image(img, 0.5)
    assert np.isfinite(inv).all() and valid.sum() == 15  # zeros clamp to eps in EVERY channel; NaN flagged
    assert np.allclose(inv, 0.5)
    np.testing.assert_array_equal(InvariantTransform(0.5)(img), inv)
    inv16, _ = invariant_image(np.zeros((3, 3, 3), np.uint16), 0.5)
    assert np.allclose(inv16, 0.5)  # log 0 avoided: count 0 read as 0.5 in every channel


def test_window_roi_matches_hand_computed_eqs_1_to_6():
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    roi = roi_from_detection(np.array([0.2, -0.1, 4.0]), 0.5, K, 640, 480, WindowConfig(pad_x=0.25, pad_y=0.25))
    # X in [0.2 - 0.5, 0.2 + 0.5] -> u in [500 * -0.3 / 4 + 319.5, 500 * 0.7 / 4 + 319.5] = [282.0, 407.0];
    # Y in [-0.6, 0.4] -> v in [164.5, 289.5]. Pixels whose area meets those spans:
    assert (roi.u0, roi.u1, roi.v0, roi.v1) == (282, 408, 165, 290)
    # Clipped at the image border, None when behind the camera.
    roi = roi_from_detection(np.array([2.0, 0.0, 2.0]), 0.5, K, 640, 480, WindowConfig())
    assert roi.u1 == 640
    assert roi_from_detection(np.array([0.0, 0.0, -1.0]), 0.5, K, 640, 480, WindowConfig()) is None


def test_resize_rule_and_intrinsics():
    cfg = ResizeConfig()
    assert [resize_factor(d, cfg) for d in (None, 12.0, 5.0, 0.2)] == [1.0, 1.0, 0.5, 0.25]
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    Ks = scale_K(K, 0.5)
    # The image centre stays the image centre: (640/2 - 0.5) -> (320/2 - 0.5).
    assert (Ks[0, 0], Ks[0, 2], Ks[1, 2]) == (250.0, 159.5, 119.5)


def test_variant_names():
    assert parse_variant("invariant+window+resize+nested").name == "invariant+window+resize+nested"
    assert parse_variant("gray").name == "gray"
    with pytest.raises(ValueError, match="'windw'"):
        parse_variant("invariant+windw")


# ------------------------------------------------------------------ renders
def _scene(print_name, shadow: bool, pad="tag36h11", height=2.0):
    casters = (CasterConfig(kind="building", xy=(10.0, -5.1), footprint=(20.0, 0.2), height=10.0),) if shadow else ()
    return ScenarioConfig(
        tag=TagConfig(pad=pad, print=print_name),
        sun=SunConfig(model="sunsky", elevation_deg=45.0, azimuth_deg=180.0),
        casters=casters,
        platform=PlatformConfig(motion=MotionConfig(profile="static")),
        approach=ApproachConfig(kind="hover", start_offset=(0.0, 0.0, height)),
    )


def _render(sc, n=2, size=(320, 240), spp=16):
    cam = CameraConfig(width_px=size[0], height_px=size[1], fov_deg=70.0)
    r = SceneRenderer(sc, cam, RenderConfig(spp=spp))
    e = r.metering_exposure()
    out = []
    for k, st in enumerate(world_states(sc, np.arange(n) * 0.1)):
        lin = r.render(st, seed=k)
        out.append((IdealSensor().deliver(lin, e), lin, tag_truths(r, st)))
    return r, out


@pytest.fixture(scope="module")
def bluegreen_lit():
    return _render(_scene("bluegreen", shadow=False))


@pytest.fixture(scope="module")
def bluegreen_half_shadow():
    return _render(_scene("bluegreen", shadow=True), n=1)


@pytest.mark.parametrize("variant, tol_px", [
    ("gray", 0.5), ("invariant", 0.5), ("invariant+window", 0.5), ("window", 0.5),
    # Resized to half (range 2 m < 10 m): the corners come from a 2x coarser image.
    ("invariant+window+resize", 1.0), ("invariant+window+resize+nested", 1.0),
])
def test_each_variant_finds_the_rendered_tag(bluegreen_lit, variant, tol_px):
    r, frames = bluegreen_lit
    det = TagDetector(variant, DetectorConfig(), r.K, r.design)
    for k, (png, lin, truth) in enumerate(frames):
        fd = det.process(srgb8=png, linear=lin)
        assert fd.chosen is not None and fd.chosen.tag_id == 0, f"frame {k}"
        err = np.linalg.norm(fd.chosen.corners_px - truth[0].corners(), axis=1).max()
        assert err < tol_px, (k, err)
        if k == 1 and "window" in variant:
            assert fd.roi is not None and fd.roi.area_fraction(320, 240) < 0.5  # tracked: searched a window
        if k == 1 and "resize" in variant:
            assert fd.scale == 0.5
    assert np.linalg.norm(fd.chosen.T_CF[:3, 3] - np.asarray(truth[0].T_CF)[:3, 3]) < 0.02


def test_half_shadow_bluegreen_missed_by_gray_found_by_invariant(bluegreen_half_shadow):
    r, [(png, lin, truth)] = bluegreen_half_shadow
    assert truth[0].shadow_fraction == pytest.approx(0.5, abs=0.05)
    gray = TagDetector("gray", DetectorConfig(), r.K, r.design).process(srgb8=png)
    inv = TagDetector("invariant", DetectorConfig(), r.K, r.design).process(linear=lin)
    assert gray.chosen is None
    assert inv.chosen is not None and np.abs(inv.chosen.corners_px - truth[0].corners()).max() < 0.5
    assert 0.35 < inv.alpha < 0.65  # estimated by entropy from the image


def test_nested_pad_uses_inner_tag_when_both_seen():
    # 1.1 m up, 480x480 px: the outer tag's 1 m printed side fits and the inner tag's
    # cells are about 6 px.
    sc = _scene("bw", shadow=False, pad="tagCustom48h12-2level", height=1.1)
    r, [(png, lin, truth)] = _render(sc, n=1, size=(480, 480))
    assert all(t.visible for t in truth)
    fd = TagDetector("nested", DetectorConfig(), r.K, r.design).process(srgb8=png)
    assert {d.tag_id for d in fd.detections} == {0, 1}
    assert fd.chosen.tag_id == 1  # the inner tag
    plain = TagDetector("gray", DetectorConfig(), r.K, r.design).process(srgb8=png)
    assert plain.chosen.tag_id == 0


def test_alpha_by_entropy_on_a_render(bluegreen_half_shadow):
    _, [(_, lin, _)] = bluegreen_half_shadow
    a = alpha_by_entropy(lin)
    assert math.isfinite(a) and 0.35 < a < 0.65


def test_border_clearance_in_the_tags_own_cells():
    # tag36h11: 8 cells across the detected square; an 80 px square has 10 px cells
    sq = np.array([[20.0, 100.0], [100.0, 100.0], [100.0, 20.0], [20.0, 20.0]])
    assert border_clearance_cells(sq, "tag36h11", (-0.5, -0.5, 319.5, 239.5)) == pytest.approx(2.05)
    assert border_clearance_cells(sq + [0.0, 134.5], "tag36h11", (-0.5, -0.5, 319.5, 239.5)) == pytest.approx(0.5)
    # tag16h5: 6 cells; a corner outside the bounds is negative
    got = border_clearance_cells(sq - [30.0, 0.0], "tag16h5", (-0.5, -0.5, 319.5, 239.5))
    assert got == pytest.approx(-9.5 / (80 / 6))


def test_the_edge_rule_spares_small_tags():
    # 10 px cells (an 80 px tag36h11 square) half a cell from the bottom edge: cut by the rule at
    # the default 10 px; at 8 px cells (64 px) the same half cell is spared
    big = np.array([[20.0, 234.5], [100.0, 234.5], [100.0, 154.5], [20.0, 154.5]])
    small = np.array([[20.0, 235.5], [84.0, 235.5], [84.0, 171.5], [20.0, 171.5]])
    bounds, cfg = (-0.5, -0.5, 319.5, 239.5), DetectorConfig()
    assert border_clearance_cells(big, "tag36h11", bounds) == pytest.approx(0.5)
    assert border_clearance_cells(small, "tag36h11", bounds) == pytest.approx(0.5)
    assert not clear_of_edge(big, "tag36h11", bounds, cfg.edge_clearance_cells, cfg.edge_min_cell_px)
    assert clear_of_edge(small, "tag36h11", bounds, cfg.edge_clearance_cells, cfg.edge_min_cell_px)
    assert not clear_of_edge(small, "tag36h11", bounds, 1.0, 0.0)            # every size
    assert clear_of_edge(big, "tag36h11", bounds, 0.5, 10.0)                 # at the clearance asked


def _slid_to_the_edge(clearance_cells: float, height: float = 0.8):
    """A render with the tag slid toward the image's bottom edge until its true corners are
    ``clearance_cells`` of its cells from it (the slide from a first render at the centre)."""
    r, [(_, _, truth)] = _render(_scene("bluegreen", shadow=False, height=height), n=1, spp=4)
    c = truth[0].corners()
    side = float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))
    f_px = float(r.K[1, 1])
    v_far = 239.5 - clearance_cells * side / 8.0
    dx = (v_far - c[:, 1].max()) / f_px * (f_px * 0.5 / side)   # pixels -> metres at the tag's range
    sc = dataclasses.replace(_scene("bluegreen", shadow=False, height=height),
                             approach=ApproachConfig(kind="hover", start_offset=(dx, 0.0, height)))
    return _render(sc, n=1, spp=4)


def test_a_tag_cut_by_the_image_edge_is_reported_but_not_chosen():
    # The true corners on the image's edge: the detector still decodes the tag but fits its
    # quad to what the edge leaves (measured: corners 11-19 px off, the position 2-3 cm;
    # bench/bench_border.py), reporting it some 0.35-0.6 of a cell inside the image.
    r, [(png, _, truth)] = _slid_to_the_edge(0.0)
    assert border_clearance_cells(truth[0].corners(), "tag36h11", (-0.5, -0.5, 319.5, 239.5)) == pytest.approx(0.0, abs=0.05)
    every = TagDetector("gray", DetectorConfig(edge_clearance_cells=0.0), r.K, r.design).process(srgb8=png)
    assert every.chosen is not None and every.chosen.tag_id == 0
    assert np.linalg.norm(every.chosen.corners_px - truth[0].corners(), axis=1).max() > 5.0
    det = TagDetector("gray", DetectorConfig(), r.K, r.design)
    fd = det.process(srgb8=png)
    assert [d.tag_id for d in fd.detections] == [0] and fd.chosen is None
    assert det._last is fd.detections[0]          # the window still follows it
    # the rule is for near tags only (edge_min_cell_px): these cells are ~20 px
    small = TagDetector("gray", DetectorConfig(edge_min_cell_px=25.0), r.K, r.design).process(srgb8=png)
    assert small.chosen is not None and small.chosen.tag_id == 0
    # A cell and a half inside, the same tag is chosen, its corners within a pixel (4 spp)
    r, [(png, _, truth)] = _slid_to_the_edge(1.5)
    fd = TagDetector("gray", DetectorConfig(), r.K, r.design).process(srgb8=png)
    assert fd.chosen is not None and np.linalg.norm(fd.chosen.corners_px - truth[0].corners(), axis=1).max() < 1.0
