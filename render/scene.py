"""Scene description + poses -> images, and the geometric ground truth that needs rays.

``SceneRenderer`` builds the Mitsuba scene of a scenario ONCE and then moves the
camera, the quadrotor and the platform per frame by updating parameters through
``mi.traverse`` (re-loading with ``mi.load_dict`` recompiles every frame, about 4-6x
slower per frame at 320x240). Moving objects are meshes whose vertex positions are
rewritten from their rest geometry and the new pose.

Shadow fractions and visibility come from the same Mitsuba scene (occlusion rays), not
from pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import frames
from ..config import param
from ..scenes import meshes, tags
from ..scenes.casters import caster_mesh
from ..scenes.materials import print_inks, reflectance_rgb
from ..scenes.quadrotor import quadrotor_mesh
from ..scenes.scenario import TAG_LIFT, ScenarioConfig, WorldState, pad_design
from ..scenes.sun import SUN_APERTURE_DEG, sun_disk_directions_W
from .backend import load_mitsuba
from .camera import CameraConfig, T_WM_from_T_WC, intrinsics

# Lit white paper maps to this fraction of full scale at the metered exposure,
# leaving headroom for specular-free highlights (and the sky) before clipping.
EXPOSURE_KEY_WHITE = 0.8


@dataclass(frozen=True)
class RenderConfig:
    variant: str = param("auto", doc="'auto' (cuda > llvm > scalar), 'cuda', 'llvm', 'scalar' or a Mitsuba variant name")
    spp: int = param(16, ge=1, le=65536, doc="samples per pixel (multijitter sampler)")
    max_depth: int = param(3, ge=2, le=64, doc="path length: 2 = direct light only, 3 = one indirect bounce")
    shadow_grid: int = param(24, ge=2, le=256, doc="tag shadow fraction: occlusion rays from a grid of this many points per side")
    shadow_disk_rings: int = param(2, ge=0, le=8, doc="sun disk sampled by the centre plus this many rings of 6 directions")


def _bitmap(mi, arr: np.ndarray):
    a = np.ascontiguousarray(arr, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    return {"type": "bitmap", "data": mi.TensorXf(a), "filter_type": "nearest", "raw": True, "wrap_mode": "clamp"}


def _diffuse(rgb) -> dict:
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [float(c) for c in rgb]}}


class SceneRenderer:
    """Mitsuba scene of one scenario, re-posed per frame.

    ``threads``: Dr.Jit threads (1 for bit-reproducible datasets).
    """

    def __init__(self, scenario: ScenarioConfig, camera: CameraConfig, render: RenderConfig, threads: int | None = None):
        mi, dr, choice = load_mitsuba(render.variant, spectral=False, threads=threads)
        self.mi, self.dr, self.variant_choice = mi, dr, choice
        self.scenario, self.camera, self.render_cfg = scenario, camera, render
        self.K = intrinsics(camera)
        self.design = pad_design(scenario.tag)
        self.pad_side = tags.pad_side(self.design)
        self._build()

    # ------------------------------------------------------------------ build
    def _mesh(self, name: str, m: meshes.TriMesh, bsdf: dict):
        mi = self.mi
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(bsdf)
        has_uv = m.uv is not None
        mesh = mi.Mesh(name, len(m.vertices), len(m.faces), props=props, has_vertex_texcoords=has_uv)
        p = mi.traverse(mesh)
        # Buffer types differ by variant (mi.Float for JIT variants, an ArrayXf in scalar
        # ones): build each from the type the mesh already holds.
        fbuf, ubuf = type(p["vertex_positions"]), type(p["faces"])
        self._fbuf = fbuf
        p["vertex_positions"] = fbuf(np.asarray(m.vertices, dtype=np.float32).ravel())
        p["faces"] = ubuf(np.asarray(m.faces, dtype=np.uint32).ravel())
        if has_uv:
            p["vertex_texcoords"] = fbuf(np.asarray(m.uv, dtype=np.float32).ravel())
        p.update()
        return mesh

    def _build(self):
        mi = self.mi
        sc = self.scenario
        deck = sc.platform.deck_height
        dark, light = print_inks(sc.tag.print)
        self.ink_rgb = {"dark": reflectance_rgb(dark), "light": reflectance_rgb(light)}

        # Rest geometry of moving meshes, in their own frames (P or B).
        L, Wd = sc.platform.deck_size
        body_h = max(deck, 0.02)
        self._rest = {
            "platform": meshes.box((L, Wd, body_h), center=(0.0, 0.0, deck - body_h / 2)),
            "deck": meshes.quad(L / 2, Wd / 2, deck + TAG_LIFT / 2),
        }
        # Tag quad in P: UV so that texture row 0 is the tag's top (F -y = +x_P) and
        # column 0 its left (F -x = +y_P). Mitsuba's bitmap row r sits at v = (r+.5)/H.
        h = self.pad_side / 2
        q = meshes.quad(h, h, deck + TAG_LIFT)
        uv = np.stack([(h - q.vertices[:, 1]) / (2 * h), (h - q.vertices[:, 0]) / (2 * h)], axis=1)
        self._rest["tag"] = meshes.TriMesh(q.vertices, q.faces, uv)
        if sc.quadrotor.cast_shadow:
            self._rest["quad"] = quadrotor_mesh(sc.quadrotor)

        mask, _side = tags.pad_mask(self.design)
        tag_bsdf = {"type": "blendbsdf", "weight": _bitmap(mi, mask.astype(np.float32)),
                    "bsdf_0": _diffuse(self.ink_rgb["dark"]), "bsdf_1": _diffuse(self.ink_rgb["light"])}

        scene = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": self.render_cfg.max_depth},
            "sensor": {
                "type": "perspective",
                "fov": self.camera.fov_deg,
                "fov_axis": "x",
                "near_clip": 0.01,
                "far_clip": 5000.0,
                "to_world": mi.ScalarTransform4f(np.eye(4)),
                "film": {"type": "hdrfilm", "width": self.camera.width_px, "height": self.camera.height_px,
                         "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                "sampler": {"type": "multijitter", "sample_count": self.render_cfg.spp},
            },
            "ground": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([1000.0, 1000.0, 1.0]),
                       "bsdf": _diffuse(reflectance_rgb(sc.ground_reflectance))},
            "platform": self._mesh("platform", self._rest["platform"], _diffuse(reflectance_rgb(sc.platform.body_reflectance))),
            "deck": self._mesh("deck", self._rest["deck"], _diffuse(self.ink_rgb["light"])),
            "tag": self._mesh("tag", self._rest["tag"], tag_bsdf),
        }
        if "quad" in self._rest:
            scene["quad"] = self._mesh("quad", self._rest["quad"], _diffuse(reflectance_rgb("neutral3.5")))
        for i, c in enumerate(sc.casters):
            scene[f"caster{i}"] = self._mesh(f"caster{i}", caster_mesh(c), _diffuse(reflectance_rgb(c.reflectance)))
        scene.update(self._emitters())
        self.scene = mi.load_dict(scene)
        self.params = mi.traverse(self.scene)
        self._moving = {"platform": "P", "deck": "P", "tag": "P"}
        if "quad" in self._rest:
            self._moving["quad"] = "B"

    def _emitters(self) -> dict:
        from ..scenes.sun import direction_to_sun_W, sun_angles_deg

        s = self.scenario.sun
        el, az = sun_angles_deg(s)
        d = direction_to_sun_W(el, az)
        if s.model == "sunsky":
            return {"sun": {"type": "sunsky", "sun_direction": [float(x) for x in d], "turbidity": s.turbidity,
                            "sun_scale": s.sun_scale, "sky_scale": s.sky_scale,
                            "sun_aperture": SUN_APERTURE_DEG, "albedo": 0.2}}
        return {
            "sun": {"type": "directional", "direction": [float(-x) for x in d],
                    "irradiance": {"type": "rgb", "value": s.directional_irradiance * s.sun_scale}},
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": s.directional_sky_radiance * s.sky_scale}},
        }

    # ------------------------------------------------------------------ pose
    def set_state(self, st: WorldState) -> None:
        """Move camera, platform, deck, tag and quadrotor to the poses of ``st``."""
        mi = self.mi
        for name, frame in self._moving.items():
            T = st.T_WP if frame == "P" else st.T_WB
            v = frames.transform_points(T, self._rest[name].vertices).astype(np.float32)
            self.params[f"{name}.vertex_positions"] = self._fbuf(v.ravel())
        self.params["sensor.to_world"] = type(self.params["sensor.to_world"])(T_WM_from_T_WC(st.T_WC))
        self.params.update()

    @property
    def _scalar(self) -> bool:
        return self.variant_choice.variant.startswith("scalar")

    def render(self, st: WorldState, seed: int, spp: int | None = None) -> np.ndarray:
        """Linear RGB radiance (H, W, 3) float32 of the frame ``st`` with Mitsuba ``seed``."""
        self.set_state(st)
        img = self.mi.render(self.scene, seed=int(seed) & 0xFFFFFFFF, spp=spp or self.render_cfg.spp)
        return np.array(img, dtype=np.float32)[..., :3]

    # ------------------------------------------------------------ exposure
    def metering_exposure(self) -> float:
        """Exposure that maps lit white paper (this print's light ink under the full sun
        and sky) to ``EXPOSURE_KEY_WHITE``: metered by rendering a small white
        horizontal plane lit by this scenario's emitters alone."""
        mi = self.mi
        scene = mi.load_dict({
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 2},
            "sensor": {"type": "perspective", "fov": 20.0,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 2], target=[0, 0, 0], up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 8, "height": 8, "rfilter": {"type": "box"}},
                       "sampler": {"type": "multijitter", "sample_count": 256}},
            "plane": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([50.0, 50.0, 1.0]),
                      "bsdf": _diffuse([1.0, 1.0, 1.0])},
            **self._emitters(),
        })
        img = np.array(mi.render(scene, seed=0), dtype=np.float64)[..., :3]
        lum = float(np.mean(img @ np.array([0.2126, 0.7152, 0.0722])))
        white = float(np.dot(self.ink_rgb["light"], [0.2126, 0.7152, 0.0722]))
        if not math.isfinite(lum) or lum <= 0:
            raise RuntimeError("metering render returned no light: check the sun and sky settings")
        return EXPOSURE_KEY_WHITE / (lum * white)

    # ------------------------------------------------------------ rays
    def _ray_test(self, o: np.ndarray, d: np.ndarray, maxt: np.ndarray | float | None = None) -> np.ndarray:
        """Occlusion test for rays (N, 3) origins/directions; returns bool (N,)."""
        mi = self.mi
        n = len(o)
        if maxt is None:
            maxt = np.full(n, np.inf)
        maxt = np.broadcast_to(np.asarray(maxt, dtype=np.float64), (n,))
        if self._scalar:
            out = np.zeros(n, dtype=bool)
            for i in range(n):
                r = mi.Ray3f(mi.Point3f(*o[i]), mi.Vector3f(*d[i]))
                r.maxt = float(maxt[i]) if np.isfinite(maxt[i]) else float("inf")
                out[i] = bool(self.scene.ray_test(r))
            return out
        ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, k].astype(np.float32)) for k in range(3)]),
                       mi.Vector3f(*[mi.Float(d[:, k].astype(np.float32)) for k in range(3)]))
        mt = np.where(np.isfinite(maxt), maxt, 3.0e38).astype(np.float32)
        ray.maxt = mi.Float(mt)
        return np.array(self.scene.ray_test(ray), dtype=bool)

    def tag_grid_W(self, T_WF: np.ndarray, spec: tags.TagSpec, n: int) -> np.ndarray:
        """(n*n, 3) points at cell centres of an n x n grid over the tag's printed area."""
        half = tags.total_size(spec) / 2
        c = (np.arange(n) + 0.5) / n * 2 * half - half
        X, Y = np.meshgrid(c, c)
        p_F = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
        return frames.transform_points(T_WF, p_F)

    def shadow_fraction(self, st: WorldState, spec: tags.TagSpec) -> float:
        """Fraction of the tag's printed area in the shadow of the sun's disk, in [0, 1].

        Occlusion rays towards the sun from a ``shadow_grid``^2 grid on the tag, each
        averaged over a fixed set of directions across the sun's disk (so penumbrae
        give fractional values). Requires :meth:`set_state` to have been called with ``st``.
        """
        n = self.render_cfg.shadow_grid
        pts = self.tag_grid_W(st.T_WF, spec, n)
        normal_W = -st.T_WF[:3, 2]  # z_F points into the tag; the lit side faces -z_F
        if float(np.dot(normal_W, st.d_sun_W)) <= 0.0:
            return 1.0  # the tag faces away from the sun
        dirs = sun_disk_directions_W(st.d_sun_W, n_rings=self.render_cfg.shadow_disk_rings)
        o = np.repeat(pts + 2e-4 * normal_W, len(dirs), axis=0)
        d = np.tile(dirs, (len(pts), 1))
        hit = self._ray_test(o, d)
        return float(hit.mean())

    def visible_fraction(self, st: WorldState, spec: tags.TagSpec) -> float:
        """Fraction of the tag's corner and grid points with a clear line of sight to the camera."""
        pts = self.tag_grid_W(st.T_WF, spec, 6)
        c = st.T_WC[:3, 3]
        v = pts - c
        dist = np.linalg.norm(v, axis=1)
        hit = self._ray_test(np.repeat(c[None], len(pts), axis=0), v / dist[:, None], dist * (1 - 1e-4) - 1e-3)
        return float(1.0 - hit.mean())
