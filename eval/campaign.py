"""``alight campaign``: many seeded closed-loop landings over a design of axes, on the executor.

A campaign (:class:`CampaignConfig`, TOML) is a base scenario (any ``alight land``
config: a built-in scenario, a land TOML and/or inline overrides) plus axes over dotted
keys of :class:`~alight.eval.loop.LandConfig`. An axis is a list (``values``: a grid),
named cases (``cases``: each a bundle of overrides), or a range (``range``: sampled by
a seeded Latin hypercube, ``samples`` points shared by every grid cell, so the cells of
a grid axis such as the detector are compared at the same sampled points). A
``per_seed`` axis ([low, high]) is no cell: each flight seed draws its own value
(:func:`per_seed_value`; the same seed the same value in every cell), a covariate the
trials average over (a stop-and-go platform's phase at t = 0). ``[[part]]``
tables split the design into sub-designs with their own fixed overrides and axes (a
straight road at 2-30 m/s beside a circle at 2-12 m/s); every cell runs
``trials_per_cell`` seeds (``first_seed``, ``first_seed + 1``, ...: the same seeds in
every cell, common random numbers, so cells differ by their axes and not by their luck).

The pseudo-key ``casters`` takes named shadow layouts (:func:`caster_layout`): ``none``
(no static caster, no own shadow), ``own-shadow-only``, ``tree`` (a tree whose crown's
shadow falls on the platform's path where the platform is at ``casters.tree_at_s``: while
tracking), ``building`` (a building whose shadow's edge crosses the path at
``casters.building_at_s``: during the final descent), ``base`` (the base scenario's own).
Each layout is computed for the trial's own sun and motion, checked to keep clear of the
path, and written into the trial's config as plain casters.

Every trial is a pure function of its config (seed included) and the code version
(:func:`code_version`: alight's version, a hash of its Python sources and the versions of
the libraries that shape a flight); its key is a content hash of those. A trial
(:func:`run_trial`, run on the executor, :mod:`alight.runtime.executor`) writes its folder
``trials/<key>/``: ``config.toml`` (the re-fly config: ``alight land --config
trials/<key>/config.toml --seed N`` flies exactly this trial), ``run.json`` (wall times,
worker; not part of the result), optionally ``trajectory.csv`` and ``detections.jsonl``,
and last ``metrics.json`` (the flight's metrics, byte-identical for a given key on any
worker) or ``error.json`` (the trial raised: error and traceback). A rerun of the same
campaign skips every trial whose folder holds either; a trial lost with its worker is
retried then. ``trials.csv`` / ``trials.parquet`` (one row per trial, :func:`trial_row`)
are rewritten after every batch of outcomes and at the end, from the trial folders, in
design order, so they are the same after any resume; only the columns in
:data:`TIMING_COLUMNS` (wall times, worker) depend on where and when a trial ran.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import config as _config
from ..config import ConfigError, configclass, param
from ..runtime import atomic_write_text, is_interrupt, remove_stale_temps
from ..scenes import motion as _motion
from ..scenes.casters import CasterConfig
from ..scenes.sun import direction_to_sun_W, sun_angles_deg
from .loop import LandConfig

__all__ = ["AxisConfig", "PartConfig", "BaseConfig", "CasterLayoutConfig", "CampaignConfig", "Trial",
           "TIMING_COLUMNS", "CASTER_LAYOUTS", "load_campaign", "list_presets", "expand", "caster_layout",
           "code_version", "run_trial", "trial_row", "run_campaign", "write_tables",
           "format_summary"]

PRESET_PREFIX = "campaign-"
CASTER_LAYOUTS = ("none", "own-shadow-only", "tree", "building", "base")
#: Columns of the tables that depend on where and when a trial ran (not on its key).
TIMING_COLUMNS = ("wall_s", "flight_wall_s", "real_time_factor", "render_ms_median", "detect_ms_median",
                  "plan_solve_ms_median", "worker")
#: metrics of ``alight land`` that are wall-clock measurements: kept in run.json, not in metrics.json.
TIMING_METRICS = ("wall_time_s", "real_time_factor", "real_time_factor_after_first_frame", "detect_ms_median",
                  "render_ms_median", "plan_solve_ms_median")
#: shadow-fraction bins of the tag-in-view summary: exactly lit, four partial ranges, fully shadowed.
SHADOW_BINS = ("0", "(0,0.25]", "(0.25,0.5]", "(0.5,0.75]", "(0.75,1)", "1")


# ------------------------------------------------------------------ config


@configclass
class AxisConfig:
    key: str = param("", doc="dotted key of the land config (e.g. 'scenario.platform.motion.speed'), or "
                             "'casters' (named shadow layouts: none, own-shadow-only, tree, building, base)")
    name: str = param("", doc="column name in the tables (default: the key; required for 'cases')")
    values: tuple[Any, ...] = param((), doc="a grid: every value is run")
    range: tuple[float, ...] = param((), doc="[low, high]: sampled by the campaign's Latin hypercube")
    per_seed: tuple[float, ...] = param((), doc="[low, high]: drawn uniformly for each flight seed (the same seed "
                                                "draws the same value in every cell): a covariate of the trials, "
                                                "not a cell of the design")
    cases: Any = param(None, doc="named cases, a table NAME -> {dotted key = value, ...}: every case is run")

    def __post_init__(self):
        kinds = [k for k, v in (("values", self.values), ("range", self.range), ("per_seed", self.per_seed),
                                ("cases", self.cases)) if v]
        if len(kinds) != 1:
            raise ValueError(f"values, range, per_seed or cases: give exactly one (got {', '.join(kinds) or 'none'})")
        if self.cases is not None and (not isinstance(self.cases, dict) or not self.name):
            raise ValueError("cases must be a table of named cases, and the axis needs a name")
        for kind, r in (("range", self.range), ("per_seed", self.per_seed)):
            if r and (len(r) != 2 or not r[0] < r[1]):
                raise ValueError(f"{kind} must be [low, high] with low < high, got {list(r)}")
        if not self.cases and not self.key:
            raise ValueError("key: required (a dotted key of the land config, or 'casters')")
        if self.key == "casters" and (self.range or self.per_seed or any(v not in CASTER_LAYOUTS for v in self.values)):
            raise ValueError(f"key 'casters' takes values among {list(CASTER_LAYOUTS)}")

    @property
    def column(self) -> str:
        return self.name or self.key


@configclass
class PartConfig:
    name: str = param("", doc="name of this sub-design (the 'part' column)")
    overrides: Any = param(None, doc="dotted keys of the land config -> values, fixed in this part")
    axis: tuple[AxisConfig, ...] = param((), doc="axes of this part only (besides the campaign's)")
    trials_per_cell: int = param(0, ge=0, le=100000, doc="seeds per cell here (0: the campaign's)")
    samples: int = param(0, ge=0, le=100000, doc="Latin-hypercube points here (0: the campaign's)")

    def __post_init__(self):
        if not self.name:
            raise ValueError("name: every part needs a name")


@configclass
class BaseConfig:
    scenario: str = param("", doc="built-in `alight land` scenario (presets/land-NAME.toml); default 'default'")
    config: str = param("", doc="a land TOML file instead (relative to the campaign file)")
    overrides: Any = param(None, doc="dotted keys of the land config -> values, applied on top")

    def __post_init__(self):
        if self.scenario and self.config:
            raise ValueError("scenario and config: give one of them")


@configclass
class CasterLayoutConfig:
    tree_at_s: float = param(5.0, ge=0.0, doc="'tree': its crown's shadow falls where the platform is at this time "
                                              "[s] (the mission tracks from 1 s to 6 s)")
    building_at_s: float = param(7.0, ge=0.0, doc="'building': its shadow's edge crosses the path where the "
                                                  "platform is at this time [s] (the final descent starts near 6 s)")
    clearance_m: float = param(4.0, gt=0.0, le=100.0, doc="horizontal gap kept between a caster and the path [m]")
    tree_height: float = param(9.0, gt=0.0, le=100.0, doc="tree height [m] (raised where a high sun needs it)")
    crown_radius: float = param(3.0, gt=0.0, le=20.0, doc="tree crown radius [m]")
    building_footprint: tuple[float, float] = param((16.0, 16.0), gt=0.0, le=500.0, doc="building footprint [m]")
    building_height: float = param(12.0, gt=0.0, le=400.0, doc="least building height [m] (raised so the "
                                                                "shadow reaches across the path)")


@configclass
class CampaignConfig:
    name: str = param("campaign", doc="campaign name")
    seed: int = param(0, ge=0, lt=2**63, doc="seed of the Latin-hypercube sampling")
    first_seed: int = param(0, ge=0, lt=2**62, doc="flight seed of each cell's first trial")
    trials_per_cell: int = param(1, ge=1, le=100000, doc="seeds per cell")
    samples: int = param(8, ge=1, le=100000, doc="Latin-hypercube points of the range axes (per part)")
    trajectory: bool = param(False, doc="also write each trial's trajectory.csv and detections.jsonl")
    tag_view: bool = param(True, doc="rendered trials: record per frame whether the tag is visible, its shadow "
                                     "fraction (from the scene's geometry) and whether it was detected")
    render_threads: int = param(1, ge=1, le=256, doc="Dr.Jit threads per trial (1: bit-reproducible renders "
                                                     "and no oversubscription: parallelism comes from workers)")
    base: BaseConfig = field(default_factory=BaseConfig)
    axis: tuple[AxisConfig, ...] = param((), doc="axes of every part")
    part: tuple[PartConfig, ...] = param((), doc="sub-designs (none: one design from the base)")
    casters: CasterLayoutConfig = field(default_factory=CasterLayoutConfig)

    def __post_init__(self):
        names = [p.name for p in self.part]
        if len(set(names)) != len(names):
            raise ValueError(f"part: part names must differ, got {names}")


def list_presets() -> list[str]:
    from ..render.dataset import PRESET_DIR

    return sorted(p.stem[len(PRESET_PREFIX):] for p in PRESET_DIR.glob(f"{PRESET_PREFIX}*.toml"))


def load_campaign(preset: str | None = None, config_file: str | None = None) -> tuple[CampaignConfig, Path]:
    """A built-in preset (``presets/campaign-<name>.toml``) or a campaign TOML, validated;
    with the file it came from (relative base paths are read from its folder)."""
    from ..render.dataset import PRESET_DIR

    if config_file is not None:
        path = Path(config_file)
    else:
        name = (preset or "smoke").removeprefix(PRESET_PREFIX)
        path = PRESET_DIR / f"{PRESET_PREFIX}{name}.toml"
        if not path.is_file():
            raise ConfigError("--preset", f"unknown campaign preset {preset!r}; built-in: {', '.join(list_presets())}")
    return _config.load_toml(CampaignConfig, path), path


# ------------------------------------------------------------------ the design


@dataclass(frozen=True)
class Trial:
    """One flight of the design: ``index`` in design order, ``key`` its content hash,
    ``part``, ``values`` ((column, value) of every axis), ``seed`` and the full land
    ``config`` (its seed is ``seed``)."""

    index: int
    key: str
    part: str
    values: tuple[tuple[str, Any], ...]
    seed: int
    config: LandConfig


def _flatten(table, prefix: str = "") -> dict:
    """{"a": {"b": 1}, "c.d": 2} -> {"a.b": 1, "c.d": 2}: TOML's dotted keys are nested tables."""
    out = {}
    for k, v in (table or {}).items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def _override(cfg: LandConfig, overrides, where: str, source) -> LandConfig:
    """``cfg`` with the dotted ``overrides`` applied (validated); errors name ``where`` and the file."""
    for key, value in _flatten(overrides).items():
        try:
            cfg = _config.replace_path(cfg, key, value)
        except (ConfigError, ValueError) as e:
            raise ConfigError(f"{where}.{key}", f"{source}: {str(e).split(': ', 1)[-1]}") from e
    return cfg


def base_config(cfg: CampaignConfig, source) -> LandConfig:
    """The campaign's base land config: scenario or file, then overrides, then the
    campaign's render threads."""
    from .land import load_scenario

    b = cfg.base
    if b.config:
        p = Path(b.config)
        land = load_scenario(config_file=str(p if p.is_absolute() else Path(source).parent / p))
    else:
        try:
            land = load_scenario(b.scenario or "default")
        except ConfigError as e:
            raise ConfigError("base.scenario", f"{source}: {str(e).split(': ', 1)[-1]}") from e
    land = _override(land, b.overrides, "base.overrides", source)
    return dataclasses.replace(land, render_threads=cfg.render_threads)


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """(n, d) points in [0, 1): in every column each of the n strata [i/n, (i+1)/n)
    holds exactly one point, at a uniform position inside it, the strata of the columns
    permuted independently (McKay, Beckman, Conover 1979)."""
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def _apply_axis(cfg: LandConfig, ax: AxisConfig, value, lay: CasterLayoutConfig, where: str, source) -> LandConfig:
    if ax.cases is not None:
        return _override(cfg, ax.cases[value], f"{where}.cases.{value}", source)
    if ax.key == "casters":
        try:
            return caster_layout(value, cfg, lay)
        except ConfigError as e:
            m = cfg.scenario.platform.motion
            el, az = sun_angles_deg(cfg.scenario.sun)
            raise ConfigError(f"{where}.values", f"{source}: {str(e).split(': ', 1)[-1]} ({m.profile} at {m.speed:g} "
                                                 f"m/s, sun at {el:.1f} deg elevation, {az:.0f} deg azimuth)") from e
    return _override(cfg, {ax.key: value}, where, source)


def _axes(cfg: CampaignConfig, pi: int, part: PartConfig | None, per_seed: bool) -> list[tuple[AxisConfig, str]]:
    """The campaign's and the part's axes with their 'where' names: the per-seed ones, or the others."""
    axes = [(a, f"axis[{i}]") for i, a in enumerate(cfg.axis)]
    if part is not None:
        axes += [(a, f"part[{pi}].axis[{i}]") for i, a in enumerate(part.axis)]
    return [(a, w) for a, w in axes if bool(a.per_seed) == per_seed]


def per_seed_value(cfg: CampaignConfig, ax: AxisConfig, seed: int) -> float:
    """The value of a ``per_seed`` axis for flight ``seed``: uniform in [low, high), from
    the campaign's seed, the flight seed and the axis's column name, so the same seed draws
    the same value in every cell and part (common random numbers)."""
    tag = int.from_bytes(hashlib.sha256(ax.column.encode()).digest()[:8], "little")
    u = np.random.default_rng(np.random.SeedSequence([cfg.seed, seed, tag])).random()
    return float(ax.per_seed[0] + u * (ax.per_seed[1] - ax.per_seed[0]))


def _part_cells(cfg: CampaignConfig, pi: int, part: PartConfig | None):
    """(the design's axes with their 'where' names, list of cells), a cell being one value
    per axis in axis order: Latin-hypercube point outermost, then the grid axes' product.
    The ``per_seed`` axes are not cells (:func:`expand` draws them per trial)."""
    axes = _axes(cfg, pi, part, per_seed=False)
    ranged = [a for a, _ in axes if a.range]
    n = ((part.samples if part is not None and part.samples else cfg.samples) if ranged else 1)
    u = latin_hypercube(n, len(ranged), np.random.default_rng(np.random.SeedSequence([cfg.seed, pi])))
    grid = [list(a.values) if a.values else list(a.cases) for a, _ in axes if not a.range]
    cells = []
    for s in range(n):
        drawn = [float(a.range[0] + u[s, j] * (a.range[1] - a.range[0])) for j, a in enumerate(ranged)]
        for combo in itertools.product(*grid):
            it, dr = iter(combo), iter(drawn)
            cells.append([next(dr) if a.range else next(it) for a, _ in axes])
    return axes, cells


def expand(cfg: CampaignConfig, source) -> list[Trial]:
    """Every trial of the campaign in design order: part, then Latin-hypercube point,
    then the grid (axes in the order given), then the seeds (innermost, so the trials
    that share a scene are neighbours). Every value is validated against the land
    config; errors name the axis and the campaign file."""
    base = base_config(cfg, source)
    parts = list(enumerate(cfg.part)) or [(0, None)]
    reserved = set(trial_row(Trial(0, "", "", (), 0, base), None, {}, {"error": ""}))
    for a in [*cfg.axis, *(a for p in cfg.part for a in p.axis)]:
        if a.column in reserved:
            raise ConfigError("axis", f"{source}: the column name {a.column!r} is one of the table's own columns; "
                                      f"give the axis another name")
    out, seen = [], {}
    for pi, part in parts:
        pbase = base if part is None else _override(base, part.overrides, f"part[{pi}].overrides", source)
        axes, cells = _part_cells(cfg, pi, part)
        drawn = _axes(cfg, pi, part, per_seed=True)
        for (a, where), end in itertools.product(drawn, (0, 1)):   # both ends valid: every draw is
            _apply_axis(pbase, a, a.per_seed[end], cfg.casters, where, source)
        n_seeds = part.trials_per_cell if part is not None and part.trials_per_cell else cfg.trials_per_cell
        for cell in cells:
            fixed = None if drawn else _trial_config(pbase, zip(axes, cell), cfg, source)   # the same for every seed
            for j in range(n_seeds):
                seed = cfg.first_seed + j
                values = [*zip(axes, cell), *(((a, w), per_seed_value(cfg, a, seed)) for a, w in drawn)]
                trial = fixed if fixed is not None else _trial_config(pbase, values, cfg, source)
                land = dataclasses.replace(trial, seed=seed)
                values = tuple((a.column, _cell_value(v)) for (a, _), v in values)
                key = trial_key(land, cfg)
                if key in seen:
                    raise ConfigError("axis", f"{source}: trials {seen[key]} and {len(out)} are the same flight "
                                              f"(same config and seed): an axis repeats a value")
                seen[key] = len(out)
                out.append(Trial(len(out), key, part.name if part is not None else "", values, seed, land))
    return out


def _trial_config(base: LandConfig, values, cfg: CampaignConfig, source) -> LandConfig:
    """``base`` with every ((axis, where), value) applied, the shadow layouts last (they read
    the trial's final sun and motion)."""
    c = base
    for (a, where), v in sorted(values, key=lambda av: av[0][0].key == "casters"):
        c = _apply_axis(c, a, v, cfg.casters, where, source)
    return c


def _cell_value(v):
    """A table cell for an axis value: numbers, strings and booleans as they are, lists as JSON."""
    return json.dumps(v) if isinstance(v, (list, tuple, dict)) else v


# ------------------------------------------------------------------ shadow layouts


def caster_layout(name: str, cfg: LandConfig, lay: CasterLayoutConfig) -> LandConfig:
    """``cfg`` with the named shadow layout (module doc) as its casters; the quadrotor
    casts its own shadow except with ``none``. Raises ConfigError when the layout cannot
    be placed clear of the platform's path (the sun shining along it)."""
    sc = cfg.scenario
    if name == "base":
        return cfg
    casters: tuple[CasterConfig, ...] = ()
    if name in ("tree", "building"):
        casters = (_tree(cfg, lay),) if name == "tree" else (_building(cfg, lay),)
    quad = dataclasses.replace(sc.quadrotor, cast_shadow=name != "none")
    return dataclasses.replace(cfg, scenario=dataclasses.replace(sc, casters=casters, quadrotor=quad))


@dataclass(frozen=True, eq=False)
class _Site:
    """Where a shadow is placed: the platform's position ``q`` (2,) [m], heading ``h`` (2,)
    and left normal ``n`` (2,) at the placement time, its ``path`` (K, 2) [m] over the whole
    flight, the unit vector towards the sun ``d_sun`` (3,), its horizontal direction
    ``d_h`` (2,) and tan(elevation)."""

    q: np.ndarray
    h: np.ndarray
    n: np.ndarray
    path: np.ndarray
    d_sun: np.ndarray
    d_h: np.ndarray
    tan_el: float

    @property
    def lateral(self) -> float:
        """How much the sun shines across the path (d_h . n; 0: along it)."""
        return float(self.d_h @ self.n)


def _site(cfg: LandConfig, t: float, what: str) -> _Site:
    m = cfg.scenario.platform.motion
    ps = _motion.trajectory(m, np.array([t]), substep=0.01)[0]   # exact arcs for constant inputs
    path = np.array([(s.x, s.y) for s in _motion.trajectory(m, np.arange(0.0, cfg.max_time_s + 1e-9, 0.25),
                                                             substep=0.01)])
    h = np.array([math.cos(ps.theta), math.sin(ps.theta)])
    el, az = sun_angles_deg(cfg.scenario.sun)
    if el >= 89.0:
        raise ConfigError("casters", f"{what}: the sun is overhead ({el:.1f} deg): no shadow to place beside the path")
    d = direction_to_sun_W(el, az)
    site = _Site(np.array([ps.x, ps.y]), h, np.array([-h[1], h[0]]), path, d, d[:2] / np.linalg.norm(d[:2]),
                 math.tan(math.radians(el)))
    if abs(site.lateral) < 0.2:
        raise ConfigError("casters", f"{what}: the sun (azimuth {az:.0f} deg) shines along the platform's path at "
                                     f"t = {t} s; a caster beside the path cannot shade it (choose another azimuth)")
    return site


def _clear(box_min, box_max, path, margin: float) -> bool:
    """Does the axis-aligned footprint [box_min, box_max] (2,) stay ``margin`` [m] from every path point?"""
    gap = np.maximum(np.maximum(box_min - path, path - box_max), 0.0)
    return bool(np.min(np.linalg.norm(gap, axis=1)) >= margin)


def _tree(cfg: LandConfig, lay: CasterLayoutConfig) -> CasterConfig:
    """A tree beside the path whose crown centre's shadow falls on the path at ``tree_at_s``;
    tall enough that the crown keeps ``clearance_m`` from the path there."""
    st = _site(cfg, lay.tree_at_s, "tree")
    r = lay.crown_radius
    height = max(lay.tree_height, r + (r + lay.clearance_m) * st.tan_el / abs(st.lateral))
    foot = st.q + st.d_h * (height - r) / st.tan_el
    if not _clear(foot - r, foot + r, st.path, 1.0):
        raise ConfigError("casters", f"tree: at {foot.round(1).tolist()} its crown would reach over the platform's "
                                     f"path elsewhere on the route")
    return CasterConfig(kind="tree", xy=(float(foot[0]), float(foot[1])), height=float(height), radius=0.25,
                        crown_radius=r)


def _in_box_shadow(p, box_min, box_max, height: float, d_sun) -> bool:
    """Is ground point ``p`` (2,) in the shadow of the box [box_min, box_max] x [0, height]
    for the sun direction ``d_sun`` (3,)? (the ray towards the sun against the box's slabs)"""
    o = np.array([p[0], p[1], 0.0])
    lo, hi = np.array([*box_min, 0.0]), np.array([*box_max, height])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d_sun, (hi - o) / d_sun
    t1 = np.where(np.isnan(t1), -np.inf, t1)
    t2 = np.where(np.isnan(t2), np.inf, t2)
    return bool(np.min(np.maximum(t1, t2)) >= max(np.max(np.minimum(t1, t2)), 0.0))


def _building(cfg: LandConfig, lay: CasterLayoutConfig) -> CasterConfig:
    """A building beside the path, on the sun's side, whose shadow's edge crosses the
    path at ``building_at_s``: the platform is lit a quarter of a second before and
    shadowed a quarter of a second after (or, where no footprint fits that way round,
    the reverse). Its corner nearest the path stands ``clearance_m`` beside it, where the
    shadow of that corner's vertical edge runs through the crossing point; of the
    footprint's four quadrants around the corner, one that clears the path and gives the
    crossing is used."""
    st = _site(cfg, lay.building_at_s, "building")
    mu = lay.clearance_m / abs(st.lateral)
    corner = st.q + st.d_h * mu
    height = min(max(lay.building_height, 2.5 * mu * st.tan_el), 400.0)   # the shadow reaches well across
    step = st.h * 0.25 * max(cfg.scenario.platform.motion.speed, 0.5)
    away = st.h + st.n * math.copysign(1.0, st.lateral)   # ahead, and away from the path
    found = []
    for sx, sy in itertools.product((1, -1), (1, -1)):
        lo = np.minimum(corner, corner + [sx * lay.building_footprint[0], sy * lay.building_footprint[1]])
        hi = lo + lay.building_footprint
        after = _in_box_shadow(st.q + step, lo, hi, height, st.d_sun)
        if _clear(lo, hi, st.path, lay.clearance_m - 0.5) and after != _in_box_shadow(st.q - step, lo, hi, height,
                                                                                     st.d_sun):
            found.append((not after, -(sx * away[0] + sy * away[1]), tuple((lo + hi) / 2)))
    if not found:
        raise ConfigError("casters", f"building: no placement beside the path at t = {lay.building_at_s} s keeps clear "
                                     f"of the route and puts the shadow's edge across it")
    c = min(found)[2]
    return CasterConfig(kind="building", xy=(float(c[0]), float(c[1])), height=float(height),
                        footprint=tuple(float(f) for f in lay.building_footprint))


# ------------------------------------------------------------------ identity


@lru_cache(maxsize=1)
def code_version() -> dict:
    """What a trial's result depends on besides its config: alight's version, a hash of
    the package's Python sources (tests and benchmarks excluded) and the versions of
    the libraries in the loop. Computed once per process."""
    from importlib import metadata

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root)
        if rel.parts[0] in ("tests", "bench", "build") or any(s.startswith(".") for s in rel.parts):
            continue
        h.update(str(rel).encode() + b"\0" + p.read_bytes() + b"\0")
    libs = {}
    for name in ("alight", "mitsuba", "drjit", "numpy", "casadi", "opencv-contrib-python-headless", "pupil-apriltags"):
        try:
            libs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            libs[name] = None
    return {"alight": libs.pop("alight"), "source_sha256": h.hexdigest()[:16], "libraries": libs}


def _outputs(cfg: CampaignConfig) -> dict:
    """The campaign settings that change a trial's files (part of its key)."""
    return {"trajectory": cfg.trajectory, "tag_view": cfg.tag_view}


def trial_key(land: LandConfig, cfg: CampaignConfig) -> str:
    """Content hash of (trial config with its seed, code version, output settings)."""
    blob = json.dumps({"config": _config.to_dict(land), "code": code_version(), "outputs": _outputs(cfg)},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


# ------------------------------------------------------------------ one trial (in a worker)


class TagViewTap:
    """A loop camera that passes every frame through and records, from the renderer's
    scene posed at the frame (ground truth, :func:`alight.render.dataset.tag_truths`),
    whether the pad's outer tag is visible (in frame, line of sight clear) and its shadow
    fraction, beside whether the frame's target tag was detected."""

    def __init__(self, inner, renderer):
        self.inner, self.renderer = inner, renderer
        self.label, self.rendered = inner.label, inner.rendered
        self.records: list[tuple[bool, float, bool]] = []

    def capture(self, world, seed: int, states_at=None):
        from ..render.dataset import tag_truths

        frame = self.inner.capture(world, seed, states_at=states_at)
        outer = tag_truths(self.renderer, world, per_row=False)[0]   # at the frame's time (the flown pose)
        d = frame.detections.chosen
        self.records.append((outer.visible, float(outer.shadow_fraction), d is not None and d.T_CF is not None))
        return frame

    def summary(self) -> dict:
        """Counts over frames with the tag visible: ``frames``, ``visible_frames``,
        ``detected_visible``, ``shadow_fraction_mean`` and per shadow bin (:data:`SHADOW_BINS`)
        ``bin_visible`` / ``bin_detected``."""
        vis = [(s, det) for v, s, det in self.records if v]
        bins = [_shadow_bin(s) for s, _ in vis]
        return {"frames": len(self.records), "visible_frames": len(vis),
                "detected_visible": sum(det for _, det in vis),
                "shadow_fraction_mean": float(np.mean([s for s, _ in vis])) if vis else None,
                "shadow_bins": list(SHADOW_BINS),
                "bin_visible": [bins.count(i) for i in range(len(SHADOW_BINS))],
                "bin_detected": [sum(1 for b, (_, det) in zip(bins, vis) if b == i and det)
                                 for i in range(len(SHADOW_BINS))]}


def _shadow_bin(s: float) -> int:
    if s <= 0.0:
        return 0
    if s >= 1.0:
        return len(SHADOW_BINS) - 1
    return 1 + min(int(s / 0.25 - 1e-12), 3)


def _cached(cache: dict, key, build: Callable, keep: int):
    """``cache[key]``, built by ``build()`` when missing; at most ``keep`` entries of this
    kind (the oldest used are dropped)."""
    kind = cache.setdefault(("alight.eval.campaign", key[0]), {})
    if key in kind:
        kind[key] = kind.pop(key)   # most recently used last
        return kind[key]
    while len(kind) >= keep:
        kind.pop(next(iter(kind)))
    kind[key] = build()
    return kind[key]


def _fly(land: LandConfig, tag_view: bool, cache: dict):
    """Build the loop (renderer and planner from the worker's cache) and fly it:
    (LoopResult, camera label, tag-view summary or None)."""
    from ..control import Planner
    from .cameras import scene_layout
    from .loop import ClosedLoop

    renderer = None
    if land.camera_mode == "rendered":
        from ..render.scene import SceneRenderer

        threads = land.render_threads or None
        key = ("renderer", scene_layout(land.scenario, land.camera), land.camera, land.render, threads)
        renderer = _cached(cache, key, lambda: SceneRenderer(land.scenario, land.camera, land.render, threads=threads), 4)
    planner = _cached(cache, ("planner", land.planner), lambda: Planner(land.planner), 8)
    loop = ClosedLoop(land, renderer=renderer, planner=planner)
    tap = None
    if renderer is not None and tag_view:
        tap = loop.camera = TagViewTap(loop.camera, renderer)
    res = loop.run()
    if res.status == "interrupted":
        raise KeyboardInterrupt
    return res, loop.camera.label, None if tap is None else tap.summary()


def run_trial(trial: Trial, out_root: str, outputs: dict, code_sha256: str | None = None) -> dict:
    """Fly one trial and write its folder (module doc); return its table row. A trial
    that raises is recorded (``error.json``: error and traceback) and its row returned:
    one bad trial never stops a campaign. Ctrl-C is not caught. ``code_sha256``: the
    source hash the trial was keyed with; a worker running other sources refuses it (an
    infrastructure failure, retried by the next run) rather than file a result under a
    key it does not belong to."""
    import traceback

    from ..runtime.executor import worker_cache
    from .land import landing_metrics

    if code_sha256 is not None and code_sha256 != code_version()["source_sha256"]:
        raise RuntimeError(f"this worker runs alight sources {code_version()['source_sha256']}, the campaign was "
                           f"keyed with {code_sha256}: start the workers from the same checkout")
    folder = Path(out_root) / "trials" / trial.key
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(folder)
    (folder / "failed.json").unlink(missing_ok=True)
    atomic_write_text(folder / "config.toml", _config.dumps_toml(trial.config))
    run = {"key": trial.key, "host": socket.gethostname(), "pid": os.getpid(), "started_unix": time.time(),
           "code": code_version()}
    t0 = time.perf_counter()
    try:
        res, label, view = _fly(trial.config, outputs.get("tag_view", True), worker_cache())
        metrics = landing_metrics(trial.config, res, label)
    except Exception as e:  # noqa: BLE001 - recorded as the trial's outcome
        if is_interrupt(e):
            raise
        run["wall_s"] = time.perf_counter() - t0
        atomic_write_text(folder / "run.json", json.dumps(run, indent=2) + "\n")
        err = {"kind": "trial", "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
        atomic_write_text(folder / "error.json", json.dumps(err, indent=2) + "\n")
        return trial_row(trial, None, run, err)
    run["timing"] = {k: metrics.pop(k) for k in TIMING_METRICS if k in metrics}
    metrics["tag_view"] = view
    if outputs.get("trajectory"):
        _write_trajectory(folder, res)
    run["wall_s"] = time.perf_counter() - t0
    atomic_write_text(folder / "run.json", json.dumps(run, indent=2) + "\n")
    (folder / "error.json").unlink(missing_ok=True)
    text = json.dumps(metrics, indent=2) + "\n"
    atomic_write_text(folder / "metrics.json", text)   # last: the trial is done
    return trial_row(trial, json.loads(text), json.loads(json.dumps(run)), None)


def _write_trajectory(folder: Path, res) -> None:
    """trajectory.csv and detections.jsonl, in ``alight land``'s formats."""
    buf = io.StringIO()
    w = csv.writer(buf)
    if res.rows:
        w.writerow(list(res.rows[0].as_dict()))
        w.writerows(dataclasses.astuple(r) for r in res.rows)
    atomic_write_text(folder / "trajectory.csv", buf.getvalue())
    atomic_write_text(folder / "detections.jsonl", "".join(json.dumps(f.to_json()) + "\n" for f in res.frames))


# ------------------------------------------------------------------ table rows


def _failure_mode(m: dict | None, err: dict | None) -> str:
    """A short label of the outcome: landed, error, never-detected, lost-target, timeout,
    or how a touchdown failed (scenes.contact: missed-the-deck, too-hard, too-fast-sideways,
    tipped-over, off-the-edge, bounced-off, did-not-settle)."""
    if err is not None:   # the trial raised, or (infrastructure) its task was lost with its worker
        return "lost-worker" if err.get("kind") == "infrastructure" else "error"
    if m["landed"]:
        return "landed"
    if m["status"] == "touchdown":
        mode = m["touchdown"].get("failure_mode")
        return mode.replace(" ", "-") if mode else "touchdown-failed"
    if m["detections"] == 0:
        return "never-detected"
    return "lost-target" if m["lost_target_count"] > 0 else m["status"]


def _describe(land: LandConfig) -> dict:
    """The columns every row has, whatever the axes: what was flown."""
    sc = land.scenario
    mo = sc.platform.motion
    el, az = sun_angles_deg(sc.sun)
    kinds = "+".join(c.kind for c in sc.casters)
    return {"motion_profile": mo.profile, "platform_speed_mps": mo.speed,
            "turn_radius_m": mo.turn_radius if mo.profile in ("circle", "figure-eight") else None,
            "sun_model": sc.sun.model, "sun_elevation_deg": el, "sun_azimuth_deg": az,
            "cloud_transmittance": sc.sun.cloud.transmittance,
            "shadow_casters": kinds or ("own-shadow-only" if sc.quadrotor.cast_shadow else "none"),
            "own_shadow": sc.quadrotor.cast_shadow, "camera_mode": land.camera_mode,
            "detector_variant": land.variant if land.camera_mode == "rendered" else "geometric",
            "tag_pad": sc.tag.pad, "tag_print": sc.tag.print, "sensor_model": land.camera.sensor.model,
            "navigation": land.navigation.preset, "wind_mean_mps": float(np.linalg.norm(land.wind.mean_W)),
            "target_estimate": land.target_estimate, "faults": "+".join(land.faults.enabled_names) or "none",
            "platform_link": "cooperative" if land.platform_link.enabled else "none",
            "gimbal_pointing": land.gimbal.pointing, "wind_estimate": "on" if land.wind_estimate.enabled else "off"}


#: The fault counts of metrics.json (eval/land.py) that the tables carry (zero with faults off).
FAULT_METRICS = ("frames_dropped", "frames_frozen", "latency_spikes", "latency_mean_s", "false_detections_injected",
                 "false_detections_accepted", "measurements_too_old", "gnss_outage_s",
                 "own_position_error_max_in_outage_m", "gusts")


def _metric_columns(m: dict | None) -> dict:
    m = m or {}
    td = m.get("touchdown") or {}
    tv = m.get("tag_view") or {}
    v_rel = td.get("relative_velocity_W")
    vis = tv.get("visible_frames")
    return {"touchdown_offset_m": td.get("offset_from_tag_m"),
            "relative_speed_mps": float(np.linalg.norm(v_rel)) if v_rel else None,
            "descent_speed_mps": td.get("descent_speed_mps"), "horizontal_speed_mps": td.get("horizontal_speed_mps"),
            "tilt_deg": td.get("tilt_deg"), "settle_time_s": td.get("settle_time_s"),
            "peak_contact_force_n": td.get("peak_contact_force_n"), "time_to_land_s": m.get("time_to_land_s"), "sim_time_s": m.get("sim_time_s"),
            "camera_frames": m.get("camera_frames"), "detection_rate": m.get("detection_rate"),
            "tag_visible_frames": vis,
            "detection_rate_visible": tv["detected_visible"] / vis if vis else None,
            "shadow_fraction_mean": tv.get("shadow_fraction_mean"),
            "lost_target_count": m.get("lost_target_count"), "go_arounds": m.get("go_arounds"),
            "landing_attempts": m.get("landing_attempts"), "ekf_resets": m.get("ekf_resets"),
            "estimator_position_rmse_m": m.get("estimator_position_rmse_m"),
            "relative_position_rmse_m": m.get("relative_position_rmse_m"),
            "estimator_speed_rmse_mps": m.get("estimator_speed_rmse_mps"),
            "own_position_rmse_m": m.get("own_position_rmse_m"),
            "wind_estimate_rmse_mps": m.get("wind_estimate_rmse_mps"),
            "nees_mean": m.get("nees_mean"), "nees_pos_mean": m.get("nees_pos_mean"), "nis_mean": m.get("nis_mean"),
            "plans": m.get("plans"), "plans_failed": m.get("plans_failed"),
            **{k: m.get(k) for k in FAULT_METRICS}}


def trial_row(trial: Trial, metrics: dict | None, run: dict, error: dict | None) -> dict:
    """One row of the tables: identity, every axis value, what was flown, the outcome,
    the metrics, the timing columns (:data:`TIMING_COLUMNS`) and the software versions."""
    t = run.get("timing") or {}
    code = run.get("code") or code_version()
    row = {"trial": trial.index, "key": trial.key, "part": trial.part, **dict(trial.values), "seed": trial.seed,
           **_describe(trial.config),
           "landed": bool(metrics["landed"]) if metrics else False,
           "status": metrics["status"] if metrics else ("lost" if error.get("kind") == "infrastructure" else "error"),
           "failure_mode": _failure_mode(metrics, error),
           "reason": metrics["reason"] if metrics else error["error"],
           "error": None if error is None else error["error"],
           **_metric_columns(metrics),
           "wall_s": run.get("wall_s"), "flight_wall_s": t.get("wall_time_s"), "real_time_factor": t.get("real_time_factor"),
           "render_ms_median": t.get("render_ms_median"), "detect_ms_median": t.get("detect_ms_median"),
           "plan_solve_ms_median": t.get("plan_solve_ms_median"),
           "worker": f"{run.get('host')}:{run.get('pid')}" if run.get("host") else None,
           "alight_version": code["alight"], "source_sha256": code["source_sha256"],
           **{f"{k}_version": v for k, v in code["libraries"].items()}}
    return row


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def read_row(trial: Trial, out: Path, retry_failed: bool = False) -> dict | None:
    """The row of a finished trial from its folder, or None when it has to run (no
    metrics.json, or an error.json that is not a trial's own error, or any error with
    ``retry_failed``)."""
    folder = out / "trials" / trial.key
    m = _read_json(folder / "metrics.json")
    run = _read_json(folder / "run.json") or {}
    if m is not None:
        return trial_row(trial, m, run, None)
    err = _read_json(folder / "error.json")
    if err is not None and err.get("kind") == "trial" and not retry_failed:
        return trial_row(trial, None, run, err)
    return None


def _columns(rows: list[dict]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    return list(cols)


def write_tables(out: Path, rows: list[dict]) -> None:
    """``trials.csv`` and ``trials.parquet`` (atomically), rows in design order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..runtime import atomic_path

    rows = sorted(rows, key=lambda r: r["trial"])
    cols = _columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    w.writerows(["" if r.get(c) is None else r.get(c) for c in cols] for r in rows)
    atomic_write_text(out / "trials.csv", buf.getvalue())
    data = {c: [r.get(c) for r in rows] for c in cols}
    for c, v in data.items():   # one type per column: an axis mixing strings and numbers becomes text
        kinds = {type(x) for x in v if x is not None}
        if len(kinds) > 1 and not kinds <= {int, float}:
            data[c] = [None if x is None else str(x) for x in v]
        elif kinds == {int, float}:
            data[c] = [None if x is None else float(x) for x in v]
    with atomic_path(out / "trials.parquet", ".parquet") as tmp:
        pq.write_table(pa.table(data), tmp)


# ------------------------------------------------------------------ the client


def _prepare(cfg: CampaignConfig, source, out: Path, overwrite: bool) -> list[Trial]:
    """Expand the design and write the resolved campaign beside the results; refuse a
    folder that holds another campaign unless ``overwrite`` (nothing is deleted)."""
    trials = expand(cfg, source)
    text = _config.dumps_toml(cfg)
    old = out / "campaign.toml"
    if old.is_file() and old.read_text() != text and not overwrite:
        raise ConfigError("--out", f"{out} holds another campaign (its campaign.toml differs); choose another "
                                   f"--out or pass --overwrite (finished trials of the same key are reused)")
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(out)
    atomic_write_text(old, text)
    atomic_write_text(out / "base.toml", _config.dumps_toml(base_config(cfg, source)))
    design = [{"trial": t.index, "key": t.key, "part": t.part, "values": dict(t.values), "seed": t.seed}
              for t in trials]
    atomic_write_text(out / "design.json", json.dumps({"campaign": cfg.name, "code": code_version(),
                                                       "trials": design}, indent=1) + "\n")
    return trials


class _Progress:
    """done/total, success so far and the ETA on a tqdm bar (stderr)."""

    def __init__(self, total: int, done: int, landed: int, enabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=done, unit="trial", disable=not enabled, file=sys.stderr,
                        dynamic_ncols=True, desc="campaign")
        self.done, self.landed = done, landed
        self._show()

    def _show(self) -> None:
        rate = f"{100 * self.landed / self.done:.0f}%" if self.done else "-"
        self.bar.set_postfix_str(f"landed {self.landed}/{self.done} ({rate})", refresh=False)

    def add(self, landed: bool) -> None:
        self.done += 1
        self.landed += bool(landed)
        self._show()
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def _infra_failure(trial: Trial, out: Path, outcome) -> dict:
    """A trial whose task failed outside the trial (its worker died, the scheduler
    cancelled it): recorded as ``failed.json`` and retried by the next run."""
    err = {"kind": "infrastructure", "error": outcome.error, "traceback": outcome.traceback}
    folder = out / "trials" / trial.key
    atomic_write_text(folder / "failed.json", json.dumps(err, indent=2) + "\n")
    return trial_row(trial, None, {"wall_s": outcome.wall_s}, err)


def run_campaign(cfg: CampaignConfig, out_dir, executor=None, source=None, progress: bool = True,
                 overwrite: bool = False, retry_failed: bool = False, report: bool = True,
                 table_every: int = 10) -> dict:
    """Run (or resume) the campaign into ``out_dir`` on ``executor``
    (:class:`~alight.runtime.executor.ExecutorConfig`; default: a LocalCluster with one
    worker per core); write the tables and, with ``report``, the report; return the
    summary (also ``campaign.json``)."""
    from ..runtime.executor import ExecutorConfig, Task, run_tasks

    out = Path(out_dir)
    executor = executor or ExecutorConfig()
    t0 = time.perf_counter()
    trials = _prepare(cfg, source or "<campaign>", out, overwrite)
    rows = {t.key: r for t in trials if (r := read_row(t, out, retry_failed)) is not None}
    todo = [t for t in trials if t.key not in rows]
    by_key = {t.key: t for t in todo}
    bar = _Progress(len(trials), len(rows), sum(r["landed"] for r in rows.values()), progress)
    pending = [0]

    def on_outcome(o) -> None:
        row = o.result if o.ok else _infra_failure(by_key[o.key], out, o)
        rows[o.key] = row
        bar.add(row["landed"])
        pending[0] += 1
        if pending[0] >= table_every:
            write_tables(out, list(rows.values()))
            pending[0] = 0

    # Rendered trials first: the long ones should not be the last to start (the results
    # do not depend on the order; the tables are in design order).
    todo.sort(key=lambda t: t.config.camera_mode != "rendered")
    where, code = str(out.resolve()), code_version()["source_sha256"]   # absolute: workers may start elsewhere
    tasks = [Task(t.key, run_trial, (t, where, _outputs(cfg), code)) for t in todo]
    try:
        run_tasks(tasks, executor, on_outcome)
    finally:
        bar.close()
        if rows:
            write_tables(out, list(rows.values()))
    summary = _summary(cfg, trials, rows, len(todo), time.perf_counter() - t0)
    atomic_write_text(out / "campaign.json", json.dumps(summary, indent=2) + "\n")
    if report:
        from .report import write_report

        summary["report"] = str(write_report(out)["html"])
    return summary


def _summary(cfg: CampaignConfig, trials: list[Trial], rows: dict, ran: int, wall_s: float) -> dict:
    rs = list(rows.values())
    lost = sum(r["status"] == "lost" for r in rs)
    return {"campaign": cfg.name, "trials": len(trials), "ran": ran, "reused": len(trials) - ran,
            "finished": len(trials) - lost, "landed": sum(r["landed"] for r in rs),
            "errors": sum(r["status"] == "error" for r in rs), "lost": lost,
            "wall_s": wall_s, "code": code_version()}


def format_summary(s: dict, out) -> str:
    n = s["trials"]
    lines = [f"campaign {s['campaign']}: {n} trials ({s['ran']} flown now, {s['reused']} already done) in "
             f"{s['wall_s']:.1f} s",
             f"  landed {s['landed']}/{n} ({100 * s['landed'] / max(n, 1):.0f}%), errors {s['errors']}",
             f"  wrote {out}/trials.csv, trials.parquet, trials/<key>/" +
             (f", {s['report']}" if s.get("report") else "")]
    return "\n".join(lines)
