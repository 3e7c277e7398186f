"""Static shadow casters along the route: poles, trees, building edges (plain data).

Positions are in W [m] (ENU); every caster stands on the ground (z = 0).

A tree's crown is a solid sphere (``crown = "solid"``: a hard-edged shadow disc) or a
cloud of leaves (``crown = "leaves"``: dappled shade, flecks of sun between shadow
patches of a few cm, the hardest case for a detector). Leaves are squares of edge
``leaf_size`` placed uniformly in the crown's ball, randomly oriented, seeded by
``seed``; their number follows from ``gap_fraction``, the probability that a ray through
the crown's centre passes between them: with N leaves of area a in a ball of radius R,
randomly oriented (mean projection 1/2), the leaf area density is N a / (4/3 pi R^3) and
the gap probability along the diameter ``exp(-3 N a / (4 pi R^2))`` (Beer-Lambert, as
canopy models write it), so ``N = -ln(gap) 4 pi R^2 / (3 a)``.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import configclass, param
from . import meshes

MAX_LEAVES = 50_000


@configclass
class CasterConfig:
    kind: str = param("pole", choices=("pole", "tree", "building"), doc="caster type")
    xy: tuple[float, float] = param((0.0, 0.0), doc="pole/tree: foot position; building: centre of its footprint, W [m]")
    height: float = param(6.0, gt=0.0, le=500.0, doc="height [m]")
    radius: float = param(0.1, gt=0.0, doc="pole/trunk radius [m]; tree crown radius is crown_radius")
    crown_radius: float = param(2.0, gt=0.0, doc="tree crown radius [m]")
    footprint: tuple[float, float] = param((20.0, 20.0), doc="building footprint (x, y) edge lengths [m]")
    reflectance: str = param("neutral5", doc="surface ink/material name (scenes.materials.INKS)")
    crown: str = param("solid", choices=("solid", "leaves"),
                       doc="tree crown: 'solid' sphere (hard shadow) or 'leaves' (dappled shade; module doc)")
    gap_fraction: float = param(0.3, gt=0.0, lt=1.0,
                                doc="crown = 'leaves': probability that a ray through the crown's centre passes "
                                    "between the leaves (sets their number, module doc)")
    leaf_size: float = param(0.15, gt=0.0, le=2.0, doc="crown = 'leaves': leaf edge length [m]")
    seed: int = param(0, ge=0, lt=2**63, doc="crown = 'leaves': the leaves' placement seed")

    def __post_init__(self):
        if self.kind == "tree" and self.crown == "leaves" and leaf_count(self) > MAX_LEAVES:
            raise ValueError(f"crown_radius / leaf_size / gap_fraction: {leaf_count(self)} leaves (> {MAX_LEAVES}); "
                             f"use larger leaves or a larger gap_fraction")


def leaf_count(c: CasterConfig) -> int:
    """Leaves of a 'leaves' crown (module doc)."""
    return max(1, int(round(-math.log(c.gap_fraction) * 4.0 * math.pi * c.crown_radius ** 2 / (3.0 * c.leaf_size ** 2))))


def caster_mesh(c: CasterConfig) -> meshes.TriMesh:
    """World-frame mesh of one caster."""
    x, y = c.xy
    if c.kind == "pole":
        return meshes.prism(c.radius, c.height, 12, center=(x, y, c.height / 2))
    if c.kind == "tree":
        trunk_h = max(c.height - 1.6 * c.crown_radius, 0.2 * c.height)
        trunk = meshes.prism(c.radius, trunk_h, 10, center=(x, y, trunk_h / 2))
        centre = (x, y, c.height - c.crown_radius)
        if c.crown == "leaves":
            crown = meshes.leaf_cloud(c.crown_radius, leaf_count(c), c.leaf_size, np.random.default_rng(c.seed), centre)
        else:
            crown = meshes.sphere(c.crown_radius, 8, 14, center=centre)
        return meshes.merge([trunk, crown])
    if c.kind == "building":
        return meshes.box((c.footprint[0], c.footprint[1], c.height), center=(x, y, c.height / 2))
    raise ValueError(f"unknown caster kind {c.kind!r}")  # pragma: no cover
