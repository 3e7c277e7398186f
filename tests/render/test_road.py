"""The procedural road and the pickup body (scenes/road.py, scenario.platform.body)."""

import numpy as np
import pytest

from alight.config import from_dict
from alight.render.camera import CameraConfig, project
from alight.render.scene import RenderConfig, SceneRenderer
from alight.scenes.road import RoadConfig, asphalt_texture, road_parts
from alight.scenes.scenario import ScenarioConfig, world_states


def test_road_geometry_and_texture():
    """Dashes of dash_m every dash_m + gap_m along the centre line, edge lines inside the
    asphalt, a seeded texture in [0, 1] that tiles without a seam."""
    cfg = RoadConfig(enabled=True, x_min=0.0, x_max=60.0)
    parts = {p.name: p for p in road_parts(cfg)}
    d = parts["road_centre"].mesh.vertices
    assert len(d) == 4 * 5 and np.ptp(d[:, 0]) == pytest.approx(51.0)   # 5 dashes: 0-3, 12-15, ... 48-51
    assert np.abs(d[:, 1]).max() == pytest.approx(cfg.line_width_m / 2)
    e = parts["road_edges"].mesh.vertices
    assert np.abs(e[:, 1]).max() <= cfg.width_m / 2 - 0.2 + 1e-12 and np.abs(e[:, 1]).min() > 3.0
    t = asphalt_texture(cfg)
    assert t.min() >= 0.0 and t.max() <= 1.0 and 0.3 < t.mean() < 0.7
    np.testing.assert_array_equal(t, asphalt_texture(cfg))
    assert not np.array_equal(t, asphalt_texture(RoadConfig(seed=1)))
    # periodic: the jump across the tile's edge is no larger than inside it
    assert np.abs(t[0] - t[-1]).mean() < 2.0 * np.abs(np.diff(t, axis=0)).mean()
    with pytest.raises(ValueError, match="x_max"):
        RoadConfig(x_min=5.0, x_max=5.0)


def _render(body: str, road: bool, sun_az: float = 90.0, el: float = 20.0):
    sc = from_dict(ScenarioConfig, {
        "sun": {"model": "directional", "elevation_deg": el, "azimuth_deg": sun_az},
        "road": {"enabled": road, "x_min": 3.5}, "quadrotor": {"cast_shadow": False},
        "platform": {"body": body, "motion": {"profile": "static", "start_xy": [5.0, -1.75]}},
        "approach": {"kind": "hover", "start_offset": [0.0, 0.0, 4.0]}})
    r = SceneRenderer(sc, CameraConfig(width_px=160, height_px=120, fov_deg=80.0), RenderConfig(spp=4))
    st = world_states(sc, np.array([0.0]))[0]
    return r, st, r.render(st, seed=1)


def _pixel(r, st, p_W):
    T_CW = np.linalg.inv(st.T_WC)
    uv = project(r.K, T_CW[:3, :3] @ np.asarray(p_W, dtype=float) + T_CW[:3, 3])
    row, col = int(round(uv[1])), int(round(uv[0]))
    assert 0 <= row < r.camera.height_px and 0 <= col < r.camera.width_px, (p_W, row, col)
    return row, col


def test_rendered_road_paint_asphalt_and_verge():
    """Seen from 4 m up: the centre-line paint is several times brighter than the asphalt,
    the verge beyond the road is green, and the plain ground (road off) is neither."""
    r, st, img = _render("box", True)
    paint = img[_pixel(r, st, (5.0, 0.0, 0.0))].mean()        # a dash from x = 3.5 to 6.5
    asphalt = img[_pixel(r, st, (5.0, 1.0, 0.0))].mean()
    verge = img[_pixel(r, st, (5.0, -4.2, 0.0))]
    assert paint > 4.0 * asphalt
    assert verge[1] > 1.2 * verge[0] and verge[1] > 1.2 * verge[2]
    _, _, plain = _render("box", False)
    assert plain[_pixel(r, st, (5.0, 0.0, 0.0))].mean() == pytest.approx(plain[_pixel(r, st, (5.0, 1.0, 0.0))].mean(),
                                                                          rel=0.2)


def test_a_pickup_cab_shades_its_bed_when_the_sun_is_low_ahead():
    """The pickup's cab (ahead of the bed, +x of the platform) casts its shadow over the
    tag with the sun low in the east (ahead); the box body, or the sun behind, do not."""
    spec_of = lambda r: r.design.tags[0]   # noqa: E731
    r, st, _ = _render("pickup", True, sun_az=90.0, el=25.0)
    r.set_state(st)
    ahead = r.shadow_fraction(st, spec_of(r))
    r2, st2, _ = _render("box", True, sun_az=90.0, el=25.0)
    r2.set_state(st2)
    r3, st3, _ = _render("pickup", True, sun_az=270.0, el=25.0)
    r3.set_state(st3)
    assert ahead > 0.3 and r2.shadow_fraction(st2, spec_of(r2)) == 0.0 and r3.shadow_fraction(st3, spec_of(r3)) == 0.0


@pytest.mark.slow
def test_the_road_pickup_scenario_lands_with_the_cabs_shadow_edge_across_the_tag(fly_with_descent_shade):
    """`alight land --scenario road-pickup` (rendered, ~10 s): on the pickup's bed the cab's
    hard shadow edge crosses the tag (shadow fraction 0.54 from the cab alone, rising to
    ~0.9 as the quadrotor's own shadow joins low down: never lit, never fully shaded)
    while the quadrotor descends from 1.5 to 0.6 m, and the invariant detector on the
    blue/green tag lands it on the deck."""
    from alight.eval.land import load_scenario

    cfg = load_scenario("road-pickup")
    assert cfg.scenario.platform.body == "pickup" and cfg.scenario.road.enabled
    res, shade = fly_with_descent_shade("road-pickup")
    assert res.status == "touchdown" and res.touchdown.failure_mode is None
    assert shade and 0.3 < min(shade) and max(shade) < 0.95, shade
