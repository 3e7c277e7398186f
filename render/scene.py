"""Scene description + poses -> images, and the geometric ground truth that needs rays.

``SceneRenderer`` builds the Mitsuba scene of a scenario ONCE and then moves the
camera, the quadrotor and the platform per frame by updating parameters through
``mi.traverse`` (re-loading with ``mi.load_dict`` recompiles every frame, about 4-6x
slower per frame at 320x240). Moving objects are meshes whose vertex positions are
rewritten from their rest geometry and the new pose.

Shadow fractions and visibility come from the same Mitsuba scene (occlusion rays), not
from pixels.

Camera models (``CameraConfig.model``): ``rgb`` renders Mitsuba's RGB variant with each
surface's linear-sRGB reflectance under D65; ``spectral`` renders the spectral variant
with every diffuse surface's measured reflectance spectrum (``scenes.materials``) and a
``specfilm`` whose three bands are the camera's channel sensitivities
(``render.spectral``), so each channel integrates the scene's spectrum against the
camera's curve. The tag keeps one ``blendbsdf`` driven by its bit mask in both, so each
cell is exactly one ink. A lens (``render.camera.Lens``) is applied after rendering.

A passing cloud (``SunConfig.cloud``) dims the direct sun only. Mitsuba bakes sunsky's
``sun_scale`` into the compiled kernel (a new value recompiles, ~4 s), so with sunsky a
clouded sequence renders the sun and the sky as two passes (each compiled once) and
sums ``f(t) sun + sky``: twice the render cost per frame. The directional model's
irradiance is an opaque parameter and is simply updated per frame.

Mitsuba's variant is process-global: every renderer re-selects its own before calling
Mitsuba, so RGB and spectral renderers can live in one process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import frames
from ..config import configclass, param
from ..scenes import meshes, tags
from ..scenes.casters import caster_mesh
from ..scenes.materials import print_inks, reflectance_rgb, reflectance_spectrum
from ..scenes.quadrotor import quadrotor_mesh
from ..scenes.scenario import TAG_LIFT, ScenarioConfig, WorldState, pad_design
from ..scenes.sun import SUN_APERTURE_DEG, cloud_active, sun_cloud_factor, sun_disk_directions_W
from .backend import load_mitsuba
from .camera import CameraConfig, T_WM_from_T_WC, intrinsics, make_lens
from .spectral import CameraSensitivities, camera_sensitivities, irregular, specfilm_bands

# Lit white paper maps to this fraction of full scale at the metered exposure,
# leaving headroom for specular-free highlights (and the sky) before clipping.
EXPOSURE_KEY_WHITE = 0.8
_LUMA = np.array([0.2126, 0.7152, 0.0722])
# Seed offsets of the extra passes of one frame (sky pass of a clouded sequence,
# motion-blur sub-frames): odd 32-bit constants, so the passes draw other samples.
_GUIDE_SEED = 0x5A5A5A5A   # the denoiser's guide render: its own sample stream
_SKY_PASS_SEED = 0x5BD1E995
_SUBFRAME_SEED = 0x9E3779B1
_BAND_SEED = 0x7FEB352D    # rolling-shutter bands: each band its own sample stream


@dataclass(frozen=True, eq=False)
class Metering:
    """What the metering renders measured (full sun and sky, horizontal surface):
    ``white_linear`` (3,) a perfect white reflector, ``ink_linear`` (3,) the print's light
    ink, ``white_balance`` (3,) the gains that make white neutral (1 for the RGB camera,
    whose images stay as they were), ``exposure`` the ideal sensor's factor: the lit light
    ink at ``EXPOSURE_KEY_WHITE`` of full scale in luminance (RGB camera, as alight always
    metered) or in its brightest white-balanced channel (spectral camera)."""

    exposure: float
    white_linear: np.ndarray
    ink_linear: np.ndarray
    white_balance: np.ndarray


@configclass
class RenderConfig:
    variant: str = param("auto", doc="'auto' (cuda > llvm > scalar), 'cuda', 'llvm', 'scalar' or a Mitsuba variant name")
    spp: int = param(16, ge=1, le=65536, doc="samples per pixel (multijitter sampler)")
    max_depth: int = param(3, ge=2, le=64, doc="path length: 2 = direct light only, 3 = one indirect bounce")
    shadow_grid: int = param(24, ge=2, le=256, doc="tag shadow fraction: occlusion rays from a grid of this many points per side")
    shadow_disk_rings: int = param(2, ge=0, le=8, doc="sun disk sampled by the centre plus this many rings of 6 directions")
    denoise: str = param("none", choices=("none", "oidn"),
                         doc="denoise the render before the sensor (render/denoise.py): 'oidn' = Intel Open "
                             "Image Denoise with Mitsuba's albedo and normal AOVs; 'none' = the raw Monte Carlo "
                             "image")
    denoise_quality: str = param("high", choices=("high", "balanced", "fast"), doc="OIDN's quality preset")

    def __post_init__(self):
        import re

        if self.variant not in ("auto", "cuda", "llvm", "scalar") and not re.fullmatch(
                r"(scalar|llvm_ad|cuda_ad)_(rgb|spectral)", self.variant):
            raise ValueError(f"variant {self.variant!r} is not 'auto', 'cuda', 'llvm', 'scalar' or a Mitsuba "
                             f"variant like 'llvm_ad_rgb' / 'scalar_spectral'")


def check_sun_for_camera(sun_model: str, camera_model: str, key: str = "scenario.sun.model") -> None:
    """ConfigError (naming ``key``) when the sun model cannot light this camera's renders:
    'sunsky-fast' integrates sunsky into RGB irradiances, so a spectral camera needs 'sunsky'."""
    if camera_model == "spectral" and sun_model == "sunsky-fast":
        from ..config import ConfigError

        raise ConfigError(key, "'sunsky-fast' is for the RGB camera (its irradiances are RGB); a spectral "
                               "camera (camera.model = 'spectral') needs 'sunsky' or 'directional'")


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
        self.spectral = camera.model == "spectral"
        self._alpha_ref: float | None | bool = False    # not computed yet
        mi, dr, choice = load_mitsuba(render.variant, spectral=self.spectral, threads=threads)
        if ("spectral" in choice.variant) != self.spectral:
            raise ValueError(f"render.variant {choice.variant!r} does not match camera.model {camera.model!r}")
        self.mi, self.dr, self.variant_choice = mi, dr, choice
        self.scenario, self.camera, self.render_cfg = scenario, camera, render
        self.K = intrinsics(camera)
        self.lens = make_lens(camera)
        self.sensitivities: CameraSensitivities | None = (
            camera_sensitivities(camera.sensitivities, camera.narrowband_peaks_nm, camera.narrowband_fwhm_nm)
            if self.spectral else None)
        self.design = pad_design(scenario.tag)
        self.pad_side = tags.pad_side(self.design)
        self._metering: Metering | None = None
        self._emitter_spec: dict | None = None  # see _emitters
        self._build()

    def _activate(self) -> None:
        """Select this renderer's Mitsuba variant (process-global) before calling Mitsuba."""
        if self.mi.variant() != self.variant_choice.variant:
            self.mi.set_variant(self.variant_choice.variant)

    def _surface(self, name: str) -> dict:
        """Diffuse BSDF of ink/surface ``name``: its spectrum (spectral) or linear sRGB (RGB)."""
        if self.spectral:
            sp = reflectance_spectrum(name)
            return {"type": "diffuse", "reflectance": irregular(sp.wavelengths_nm, sp.values)}
        return _diffuse(reflectance_rgb(name))

    def _film(self, width: int, height: int) -> dict:
        if self.spectral:
            return {"type": "specfilm", "width": width, "height": height, "rfilter": {"type": "box"},
                    "component_format": "float32", **specfilm_bands(self.sensitivities)}
        return {"type": "hdrfilm", "width": width, "height": height, "rfilter": {"type": "box"}, "pixel_format": "rgb"}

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

    def _rest_meshes(self) -> dict:
        """Rest geometry of the moving meshes, in their own frames (P or B)."""
        sc = self.scenario
        deck = sc.platform.deck_height
        L, Wd = sc.platform.deck_size
        body_h = max(deck, 0.02)
        rest = {
            "platform": meshes.box((L, Wd, body_h), center=(0.0, 0.0, deck - body_h / 2)),
            "deck": meshes.quad(L / 2, Wd / 2, deck + TAG_LIFT / 2),
        }
        # Tag quad in P: UV so that texture row 0 is the tag's top (F -y = +x_P) and
        # column 0 its left (F -x = +y_P). Mitsuba's bitmap row r sits at v = (r+.5)/H.
        h = self.pad_side / 2
        q = meshes.quad(h, h, deck + TAG_LIFT)
        uv = np.stack([(h - q.vertices[:, 1]) / (2 * h), (h - q.vertices[:, 0]) / (2 * h)], axis=1)
        rest["tag"] = meshes.TriMesh(q.vertices, q.faces, uv)
        if sc.quadrotor.cast_shadow:
            rest["quad"] = quadrotor_mesh(sc.quadrotor)
        if sc.platform.body == "pickup":   # a cab in front of the bed (P: x forward)
            cab_h = deck + 0.9
            rest["cab"] = meshes.box((1.2, Wd, cab_h), center=(L / 2 + 0.6, 0.0, cab_h / 2))
        return rest

    def _build(self):
        mi = self.mi
        sc = self.scenario
        dark, light = print_inks(sc.tag.print)
        self.ink_rgb = {"dark": reflectance_rgb(dark), "light": reflectance_rgb(light)}

        self._rest = self._rest_meshes()

        self.inks = {"dark": dark, "light": light}
        mask, _side = tags.pad_mask(self.design)
        tag_bsdf = {"type": "blendbsdf", "weight": _bitmap(mi, mask.astype(np.float32)),
                    "bsdf_0": self._surface(dark), "bsdf_1": self._surface(light)}

        # With barrel distortion the pinhole image is rendered with a margin (same focal
        # length, wider field): render/camera.py Lens.
        distorts = self.lens is not None and self.lens.distorts
        W, H = self.render_size
        scene = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": self.render_cfg.max_depth},
            "sensor": {
                "type": "perspective",
                "fov": self.lens.render_fov_deg() if distorts else self.camera.fov_deg,
                "fov_axis": "x",
                "near_clip": 0.01,
                "far_clip": 5000.0,
                "to_world": mi.ScalarTransform4f(np.eye(4)),
                "film": self._film(W, H),
                "sampler": {"type": "multijitter", "sample_count": self.render_cfg.spp},
            },
            "ground": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([1000.0, 1000.0, 1.0]),
                       "bsdf": self._surface(sc.ground_reflectance)},
            "platform": self._mesh("platform", self._rest["platform"], self._surface(sc.platform.body_reflectance)),
            "deck": self._mesh("deck", self._rest["deck"], self._surface(light)),
            "tag": self._mesh("tag", self._rest["tag"], tag_bsdf),
        }
        if "quad" in self._rest:
            scene["quad"] = self._mesh("quad", self._rest["quad"], self._surface("neutral3.5"))
        if "cab" in self._rest:
            scene["cab"] = self._mesh("cab", self._rest["cab"], self._surface(sc.platform.body_reflectance))
        if sc.road.enabled:
            scene["ground"]["bsdf"] = self._surface(sc.road.verge_reflectance)
            scene.update(self._road(sc.road))
        for i, c in enumerate(sc.casters):
            bsdf = self._surface(c.reflectance)
            if c.kind == "tree" and c.crown == "leaves":   # leaves are seen from both sides
                bsdf = {"type": "twosided", "bsdf": bsdf}
            scene[f"caster{i}"] = self._mesh(f"caster{i}", caster_mesh(c), bsdf)
        scene.update(self._emitters())
        self.scene = mi.load_dict(scene)
        self.params = mi.traverse(self.scene)
        self._aov = (None if self.render_cfg.denoise == "none"
                     else mi.load_dict({"type": "aov", "aovs": "albedo:albedo,nn:sh_normal"}))
        self._moving = {"platform": "P", "deck": "P", "tag": "P"}
        if "quad" in self._rest:
            self._moving["quad"] = "B"
        if "cab" in self._rest:
            self._moving["cab"] = "P"
        s = sc.sun
        # sunsky + cloud: sun and sky in two passes (module doc); directional: update.
        self._split_sun = cloud_active(s) and s.model == "sunsky" and s.sun_scale > 0.0
        self._sun_factor = 1.0  # cloud factor the directional sun's parameter holds now
        self._sun_key, self._sun_value0 = None, None
        if s.model in ("directional", "sunsky-fast") and cloud_active(s) and "sun.to_world" in self.params.keys():
            # RGB: the irradiance colour; spectral: an 'rgb' emitter spectrum is stored as
            # upsampling coefficients times a D65 table, so the table is what scales.
            self._sun_key = next(k for k in ("sun.irradiance.d65.values", "sun.irradiance.value") if k in self.params.keys())
            v = self.params[self._sun_key]
            self._sun_value0 = type(v)(v)

    def _road(self, road) -> dict:
        """The road's meshes (scenes/road.py): textured asphalt, painted lines, in W."""
        from ..scenes.road import asphalt_texture, road_parts

        tex = {**_bitmap(self.mi, asphalt_texture(road)), "filter_type": "bilinear", "wrap_mode": "repeat"}
        out = {}
        for part in road_parts(road):
            bsdf = ({"type": "blendbsdf", "weight": tex, "bsdf_0": self._surface("black"),
                     "bsdf_1": self._surface("neutral3.5")} if part.material == "asphalt" else self._surface(part.material))
            out[part.name] = self._mesh(part.name, part.mesh, bsdf)
        return out

    def _emitters(self) -> dict:
        """The emitter dicts of this scenario (plain data), built once: the scene and the
        metering scenes reuse them (``sunsky-fast`` integrates sunsky to build them)."""
        import copy

        if self._emitter_spec is None:
            self._emitter_spec = self._build_emitters()
        return copy.deepcopy(self._emitter_spec)

    def _build_emitters(self) -> dict:
        from ..scenes.sun import direction_to_sun_W, sun_angles_deg

        s = self.scenario.sun
        el, az = sun_angles_deg(s)
        d = direction_to_sun_W(el, az)
        if s.model == "sunsky":
            return {"sun": self._sunsky_dict(d, s.sun_scale, s.sky_scale)}
        if s.model == "sunsky-fast":
            if self.spectral:
                raise ValueError("sun.model 'sunsky-fast' is for the RGB camera; use 'sunsky' with a spectral camera")
            e_sun, e_sky = self._sunsky_irradiances(d)
            return {"sun": {"type": "directional", "direction": [float(-x) for x in d],
                            "irradiance": {"type": "rgb", "value": [float(v) for v in e_sun * s.sun_scale]}},
                    "sky": {"type": "constant",
                            "radiance": {"type": "rgb", "value": [float(v) for v in e_sky / math.pi * s.sky_scale]}}}
        out = {
            "sun": {"type": "directional", "direction": [float(-x) for x in d],
                    "irradiance": {"type": "rgb", "value": s.directional_irradiance * s.sun_scale}},
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": s.directional_sky_radiance * s.sky_scale}},
        }
        if self.spectral:
            # The spectral variant cannot build an emitter of zero power (its wavelength
            # distribution has no mass): leave such an emitter out.
            if s.directional_irradiance * s.sun_scale == 0.0:
                del out["sun"]
            if s.directional_sky_radiance * s.sky_scale == 0.0:
                del out["sky"]
        return out

    def _sunsky_dict(self, d, sun_scale, sky_scale) -> dict:
        return {"type": "sunsky", "sun_direction": [float(x) for x in d], "turbidity": self.scenario.sun.turbidity,
                "sun_scale": float(sun_scale), "sky_scale": float(sky_scale), "sun_aperture": SUN_APERTURE_DEG,
                "albedo": 0.2}

    def _sunsky_irradiances(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sun irradiance normal to its rays, sky irradiance on a horizontal plane), RGB,
        integrated from Mitsuba's sunsky for sun direction ``d`` (3,): the sky over a
        polar grid of the upper hemisphere (cos-weighted), the sun over a square grid
        covering its disk. Checked against renders of a white plane: within 0.4% (sun)
        and 0.01% (sky)."""
        mi, dr = self.mi, self.dr
        s = self.scenario.sun

        def emitter(sun_scale, sky_scale):
            return mi.load_dict({"type": "sunsky", "sun_direction": [float(x) for x in d], "turbidity": s.turbidity,
                                 "sun_scale": sun_scale, "sky_scale": sky_scale, "sun_aperture": SUN_APERTURE_DEG,
                                 "albedo": 0.2})

        def radiance(em, dirs):
            if self._scalar:  # no vector evaluation: one direction at a time (coarser grids below)
                out = []
                for v in dirs:
                    si = dr.zeros(mi.SurfaceInteraction3f)
                    si.wi = mi.Vector3f(*(-v))
                    out.append(np.array(em.eval(si), dtype=float).reshape(-1)[:3])
                return np.array(out)
            si = dr.zeros(mi.SurfaceInteraction3f, len(dirs))
            si.wi = mi.Vector3f(*[mi.Float(-dirs[:, k].astype(np.float32)) for k in range(3)])
            return np.array(em.eval(si), dtype=float).T

        n = 40 if self._scalar else 200
        th = (np.arange(n) + 0.5) / n * (math.pi / 2)
        ph = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * math.pi
        T, P = np.meshgrid(th, ph, indexing="ij")
        dirs = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
        dw = (math.pi / 2 / n) * (2 * math.pi / (2 * n)) * np.sin(T).reshape(-1)
        e_sky = (radiance(emitter(0.0, 1.0), dirs) * (dirs[:, 2] * dw)[:, None]).sum(axis=0)
        r = math.radians(SUN_APERTURE_DEG) / 2 * 1.2
        m = 30 if self._scalar else 200
        u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(d, u)
        a = np.linspace(-r, r, m)
        A, B = np.meshgrid(a, a)
        sd = d[None] + A.reshape(-1, 1) * u + B.reshape(-1, 1) * w
        sd /= np.linalg.norm(sd, axis=1, keepdims=True)
        e_sun = radiance(emitter(1.0, 0.0), sd).sum(axis=0) * (a[1] - a[0]) ** 2
        return e_sun, e_sky

    def shadow_cancelling_alpha(self) -> float | None:
        """The invariant's ``a`` that cancels a shadow in this scene's light: from the RGB
        irradiances of sun + sky (lit, on a horizontal surface) and sky alone (shadowed),
        ``scenes.spectra.alpha_cancelling``. None where the change has no colour (the
        directional model's white sun and grey sky) or for a spectral camera (whose a
        comes from its channels' peaks). Ground truth for scoring the estimate of ``a``."""
        from ..scenes.spectra import alpha_cancelling
        from ..scenes.sun import direction_to_sun_W, sun_angles_deg

        if self._alpha_ref is not False:
            return self._alpha_ref
        s = self.scenario.sun
        ref = None
        if not self.spectral and s.model in ("sunsky", "sunsky-fast"):
            el, az = sun_angles_deg(s)
            e_sun, e_sky = self._sunsky_irradiances(direction_to_sun_W(el, az))
            lit = e_sun * s.sun_scale * math.sin(math.radians(el)) + e_sky * s.sky_scale
            try:
                ref = alpha_cancelling(lit, e_sky * s.sky_scale)
            except ValueError:
                ref = None
        self._alpha_ref = ref
        return ref

    # ------------------------------------------------------------------ pose
    def set_state(self, st: WorldState) -> None:
        """Move camera, platform, deck, tag and quadrotor to the poses of ``st``."""
        self._activate()
        for name, frame in self._moving.items():
            T = st.T_WP if frame == "P" else st.T_WB
            v = frames.transform_points(T, self._rest[name].vertices).astype(np.float32)
            self.params[f"{name}.vertex_positions"] = self._fbuf(v.ravel())
        self.params["sensor.to_world"] = type(self.params["sensor.to_world"])(T_WM_from_T_WC(st.T_WC))
        self.params.update()

    @property
    def _scalar(self) -> bool:
        return self.variant_choice.variant.startswith("scalar")

    def _render_pinhole(self, t: float, seed: int, spp: int | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The pinhole image (Hr, Wr, 3) float32 at the current pose, with the sun dimmed
        by the cloud at time ``t`` [s], and the denoiser's guides (Hr, Wr, 6: albedo,
        normal; None without a denoiser)."""
        mi, p = self.mi, self.params
        spp = spp or self.render_cfg.spp
        sun = self.scenario.sun
        f = sun_cloud_factor(sun, t)
        if self._split_sun:
            p["sun.sun_scale"], p["sun.sky_scale"] = sun.sun_scale, 0.0
            p.update()
            a = np.array(mi.render(self.scene, seed=int(seed) & 0xFFFFFFFF, spp=spp), dtype=np.float32)[..., :3]
            p["sun.sun_scale"], p["sun.sky_scale"] = 0.0, sun.sky_scale
            p.update()
            b = np.array(mi.render(self.scene, seed=(int(seed) ^ _SKY_PASS_SEED) & 0xFFFFFFFF, spp=spp),
                         dtype=np.float32)[..., :3]
            return (np.float32(f) * a + b).astype(np.float32), self._guides(seed, spp)
        if self._sun_key is not None and f != self._sun_factor:
            p[self._sun_key] = self._sun_value0 * f
            p.update()
            self._sun_factor = f
        img = mi.render(self.scene, seed=int(seed) & 0xFFFFFFFF, spp=spp)
        return np.array(img, dtype=np.float32)[..., :3], self._guides(seed, spp)

    def _guides(self, seed: int, spp: int) -> np.ndarray | None:
        """The denoiser's albedo and shading-normal guides (Hr, Wr, 6) at the current pose,
        from a separate ``aov`` render at the colour render's spp (primary hits only, ~2 ms
        at 320x240; wrapping the path integrator in ``aov`` doubled the frame's cost);
        None without a denoiser."""
        if self._aov is None:
            return None
        g = self.mi.render(self.scene, integrator=self._aov, seed=(int(seed) ^ _GUIDE_SEED) & 0xFFFFFFFF, spp=spp)
        return np.array(g, dtype=np.float32)[..., -6:]

    def _finish(self, color: np.ndarray, guides: np.ndarray | None) -> np.ndarray:
        """Denoise (if configured), then the lens."""
        return self._lens(self._denoised(color, guides))

    def _denoised(self, color: np.ndarray, guides: np.ndarray | None) -> np.ndarray:
        """``color`` through the denoiser with its ``guides`` (albedo, normal), or as it is
        without guides (no denoiser configured)."""
        if guides is None:
            return color
        from .denoise import denoise

        return denoise(color, guides[..., :3], guides[..., 3:], self.render_cfg.denoise_quality)

    def _lens(self, img: np.ndarray) -> np.ndarray:
        return img if self.lens is None else self.lens.apply(img)

    def render(self, st: WorldState, seed: int, spp: int | None = None) -> np.ndarray:
        """Linear radiance (H, W, 3) float32 of the frame ``st`` with Mitsuba ``seed``, as
        it reaches the sensor (denoised if ``render.denoise`` says so, then after the lens,
        if the camera has one). RGB camera: linear RGB; spectral camera: the channels R, G,
        B of its sensitivities."""
        self.set_state(st)
        return self._finish(*self._render_pinhole(st.t, seed, spp))

    def render_exposure(self, st: WorldState, sub_states, seed: int, spp: int | None = None) -> np.ndarray:
        """Motion blur: the mean of the renders at ``sub_states`` (poses spread over the
        exposure), each with its own seed derived from ``seed``; the scene is left at ``st``
        (the frame's mid-exposure pose, for the ground truth). Costs len(sub_states) renders
        (and one denoise of their mean, with the mean of their guides)."""
        color, guides = self._mean_render(sub_states, seed, spp)
        self.set_state(st)
        return self._finish(color, guides)

    def _mean_render(self, sub_states, seed: int, spp: int | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The mean pinhole render (and guides) over ``sub_states``, one seed each."""
        acc = gacc = None
        for j, sub in enumerate(sub_states):
            self.set_state(sub)
            img, g = self._render_pinhole(sub.t, (int(seed) + j * _SUBFRAME_SEED) & 0xFFFFFFFF, spp)
            acc = img.astype(np.float64) if acc is None else acc + img
            if g is not None:
                gacc = g.astype(np.float64) if gacc is None else gacc + g
        n = len(sub_states)
        return (acc / n).astype(np.float32), None if gacc is None else (gacc / n).astype(np.float32)

    def render_rolling(self, st: WorldState, band_states, seed: int, spp: int | None = None) -> np.ndarray:
        """Rolling shutter (render/shutter.py): ``band_states`` pairs each
        :class:`~alight.render.shutter.RowBand` with the states it is rendered at (its
        row's capture instant, or the sub-frames of its row's exposure). Each band renders
        the film rows it needs (a Mitsuba crop) with its own seed, is denoised alone (if
        configured, with its context rows) and goes through the lens alone; the scene is
        left at ``st`` with the full film. Linear radiance (H, W, 3) float32."""
        W, H = self.camera.width_px, self.camera.height_px
        Wr, Hr = self.render_size
        out = np.zeros((H, W, 3), dtype=np.float32)
        try:
            for i, (band, subs) in enumerate(band_states):
                pa, pb = band.render_rows
                self._set_crop(pa, pb)
                color = self._denoised(*self._mean_render(subs, (int(seed) + (i + 1) * _BAND_SEED) & 0xFFFFFFFF, spp))
                a, b = band.rows
                if self.lens is None:
                    out[a:b] = color[a - pa:b - pa]
                else:
                    buf = np.zeros((Hr, Wr, color.shape[2]), dtype=np.float32)
                    buf[pa:pb] = color
                    out[a:b] = self.lens.apply(buf, rows=(a, b))
        finally:
            self._set_crop(0, Hr)
            self.set_state(st)
        return out

    @property
    def render_size(self) -> tuple[int, int]:
        """(Wr, Hr) [px]: the pinhole image Mitsuba renders (with a distorting lens's margin)."""
        if self.lens is not None and self.lens.distorts:
            return self.lens.render_size
        return self.camera.width_px, self.camera.height_px

    def _set_crop(self, row0: int, row1: int) -> None:
        """Render only film rows [row0, row1) (every column) from now on."""
        mi, p = self.mi, self.params
        Wr, _ = self.render_size
        p["sensor.film.crop_size"] = mi.ScalarVector2u(Wr, row1 - row0)
        p["sensor.film.crop_offset"] = mi.ScalarPoint2u(0, row0)
        p.update()

    # ------------------------------------------------------------ exposure
    def metering_exposure(self) -> float:
        """Exposure that maps lit white paper (this print's light ink under the full sun
        and sky) to ``EXPOSURE_KEY_WHITE``: metered by rendering a small white
        horizontal plane lit by this scenario's emitters alone."""
        return self.metering().exposure

    def metering(self) -> Metering:
        """Meter the scene's light once (cached): see :class:`Metering`. The RGB camera
        renders a white plane and scales by the ink's RGB reflectance (its exposure is
        what alight always used); the spectral camera renders a white plane and the
        light ink itself, through its own channel curves."""
        if self._metering is None:
            self._activate()
            self._metering = self._meter_spectral() if self.spectral else self._meter_rgb()
        return self._metering

    def _meter_rgb(self) -> Metering:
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
        white_linear = img.reshape(-1, 3).mean(axis=0)
        return Metering(EXPOSURE_KEY_WHITE / (lum * white), white_linear,
                        white_linear * np.asarray(self.ink_rgb["light"]), np.ones(3))

    def _meter_spectral(self) -> Metering:
        """White plane, then the same plane with the light ink's spectrum (one scene, the
        reflectance updated in place: one kernel)."""
        mi = self.mi
        sp = reflectance_spectrum(self.inks["light"])
        scene = mi.load_dict({
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 2},
            "sensor": {"type": "perspective", "fov": 20.0,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 2], target=[0, 0, 0], up=[0, 1, 0]),
                       "film": self._film(8, 8),
                       "sampler": {"type": "multijitter", "sample_count": 256}},
            "plane": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([50.0, 50.0, 1.0]),
                      "bsdf": {"type": "diffuse", "reflectance": irregular(sp.wavelengths_nm, np.ones(len(sp.values)))}},
            **self._emitters(),
        })
        white = np.array(mi.render(scene, seed=0), dtype=np.float64)[..., :3].reshape(-1, 3).mean(axis=0)
        p = mi.traverse(scene)
        key = "plane.bsdf.reflectance.values"
        p[key] = type(p[key])(np.asarray(sp.values, dtype=np.float32))
        p.update()
        ink = np.array(mi.render(scene, seed=0), dtype=np.float64)[..., :3].reshape(-1, 3).mean(axis=0)
        if not (np.all(white > 0) and np.all(np.isfinite(white)) and float(ink @ _LUMA) > 0):
            raise RuntimeError(f"metering render returned no light in some channel (white {white}): "
                               "check the sun and sky settings and the camera's sensitivities")
        wb = white[1] / white
        # The brightest white-balanced channel of the lit ink at the key, not its
        # luminance: a saturated ink metered on luminance clips its main channel.
        return Metering(EXPOSURE_KEY_WHITE / float(np.max(wb * ink)), white, ink, wb)

    # ------------------------------------------------------------ rays
    def _ray_test(self, o: np.ndarray, d: np.ndarray, maxt: np.ndarray | float | None = None) -> np.ndarray:
        """Occlusion test for rays (N, 3) origins/directions; returns bool (N,)."""
        self._activate()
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
        """Fraction of a 6 x 6 grid of points on the tag with a clear line of sight to the camera."""
        pts = self.tag_grid_W(st.T_WF, spec, 6)
        c = st.T_WC[:3, 3]
        v = pts - c
        dist = np.linalg.norm(v, axis=1)
        hit = self._ray_test(np.repeat(c[None], len(pts), axis=0), v / dist[:, None], dist * (1 - 1e-4) - 1e-3)
        return float(1.0 - hit.mean())
