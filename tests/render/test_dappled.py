"""Dappled shade: a crown of leaves (scenes/casters.py) and the shadow-fraction ground truth."""

import dataclasses
import math

import numpy as np
import pytest

from alight.config import from_dict
from alight.render.camera import CameraConfig
from alight.render.scene import RenderConfig, SceneRenderer
from alight.scenes import tags
from alight.scenes.casters import CasterConfig, caster_mesh, leaf_count
from alight.scenes.scenario import ScenarioConfig, world_states
from alight.scenes.sun import SUN_APERTURE_DEG


def _ray_hits(o: np.ndarray, d: np.ndarray, v0, v1, v2) -> np.ndarray:
    """Möller-Trumbore in numpy: does each ray (o, d) hit any triangle (v0, v1, v2)? (n,) bool."""
    e1, e2 = v1 - v0, v2 - v0
    hit = np.zeros(len(o), dtype=bool)
    for i in range(0, len(o), 256):
        oo, dd = o[i:i + 256, None, :], d[i:i + 256, None, :]
        p = np.cross(dd, e2)
        det = np.einsum("rtk,tk->rt", p, e1)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = oo - v0
        u = np.einsum("rtk,rtk->rt", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("rk,rtk->rt", dd[:, 0], q) * inv
        t = np.einsum("tk,rtk->rt", e2, q) * inv
        hit[i:i + 256] = np.any(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6), axis=1)
    return hit


def _cone(d: np.ndarray, half_angle: float, n: int, rng) -> np.ndarray:
    """n directions uniform over a cone of ``half_angle`` [rad] about the unit ``d``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    cos_t = 1.0 - rng.random(n) * (1.0 - math.cos(half_angle))
    sin_t = np.sqrt(1.0 - cos_t ** 2)
    ph = rng.uniform(0.0, 2.0 * math.pi, n)
    return cos_t[:, None] * d + sin_t[:, None] * (np.cos(ph)[:, None] * e1 + np.sin(ph)[:, None] * e2)


def test_leaf_count_follows_the_gap_fraction():
    """More leaves for a denser crown; the Beer-Lambert count of the module doc; a ray
    through the crown's centre passes between them with the stated probability, on average
    over crowns (8 seeds x 500 rays; one crown's value swings with the few leaves nearest
    its centre, 0.04-0.43 measured)."""
    c = CasterConfig(kind="tree", crown="leaves", crown_radius=1.5, leaf_size=0.2, gap_fraction=0.3)
    n = leaf_count(c)
    assert n == round(-math.log(0.3) * 4 * math.pi * 1.5 ** 2 / (3 * 0.04))
    assert leaf_count(dataclasses.replace(c, gap_fraction=0.1)) > n
    centre = np.array([c.xy[0], c.xy[1], c.height - c.crown_radius])
    gaps = []
    for seed in range(8):
        m = caster_mesh(dataclasses.replace(c, seed=seed))
        crown = m.vertices[m.faces][-2 * n:]               # the leaves come after the trunk
        d = np.random.default_rng(100 + seed).standard_normal((500, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        gaps.append(1.0 - _ray_hits(centre - 3.0 * d, d, crown[:, 0], crown[:, 1], crown[:, 2]).mean())
    assert np.mean(gaps) == pytest.approx(0.3, abs=0.05)
    with pytest.raises(ValueError, match="leaves"):
        CasterConfig(kind="tree", crown="leaves", crown_radius=10.0, leaf_size=0.02, gap_fraction=0.05)


def test_dappled_shadow_fraction_against_brute_force_occlusion_sampling():
    """The renderer's shadow fraction of a tag under a crown of leaves (a grid of points,
    each over a fixed set of directions across the sun's disk, Mitsuba's ray tests) against
    brute force: 6000 random points on the tag, each towards a random direction in the
    sun's disk, intersected in numpy with every triangle of the tree. Within 0.03."""
    tree = CasterConfig(kind="tree", crown="leaves", xy=(0.0, -0.5), height=4.5, radius=0.1, crown_radius=1.2,
                        leaf_size=0.12, gap_fraction=0.35, seed=7)
    sc = from_dict(ScenarioConfig, {"sun": {"model": "directional", "elevation_deg": 70.0, "azimuth_deg": 160.0},
                                    "quadrotor": {"cast_shadow": False},
                                    "approach": {"kind": "hover", "start_offset": [0.0, 0.0, 2.0]}})
    sc = dataclasses.replace(sc, casters=(tree,))
    r = SceneRenderer(sc, CameraConfig(width_px=64, height_px=48, fov_deg=60.0), RenderConfig(spp=1, shadow_grid=48))
    st = world_states(sc, np.array([0.0]))[0]
    r.set_state(st)
    spec = r.design.tags[0]
    gt = r.shadow_fraction(st, spec)
    rng = np.random.default_rng(1)
    half = tags.total_size(spec) / 2
    p_F = np.column_stack([rng.uniform(-half, half, 6000), rng.uniform(-half, half, 6000), np.zeros(6000)])
    pts = p_F @ st.T_WF[:3, :3].T + st.T_WF[:3, 3]
    dirs = _cone(np.asarray(st.d_sun_W, dtype=float), math.radians(SUN_APERTURE_DEG / 2), 6000, rng)
    m = caster_mesh(tree)
    tri = m.vertices[m.faces]
    brute = _ray_hits(pts + 1e-4 * dirs, dirs, tri[:, 0], tri[:, 1], tri[:, 2]).mean()
    assert 0.1 < brute < 0.9                              # the tag is dappled, neither lit nor shaded
    assert gt == pytest.approx(brute, abs=0.03)


@pytest.mark.slow
def test_the_dappled_scenario_lands_with_its_final_descent_in_dappled_shade(fly_with_descent_shade):
    """`alight land --scenario dappled` (rendered, ~20 s): the tag lies in the leaves'
    dappled shade (shadow fraction 0.2-0.9, neither lit nor shaded) while the quadrotor
    descends from 1.5 to 0.6 m (lower, its own shadow joins in), and it lands on the deck."""
    res, shade = fly_with_descent_shade("dappled")
    assert res.status == "touchdown" and res.touchdown.failure_mode is None
    assert shade and 0.2 < min(shade) and max(shade) < 0.9, shade
