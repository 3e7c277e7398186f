"""Triangle meshes as plain numpy data (no Mitsuba): boxes, prisms, spheres, quads, leaf clouds.

Faces are counter-clockwise seen from outside (outward normals). Vertices of a box are
not shared between faces, so flat shading comes out right without vertex normals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class TriMesh:
    """``vertices`` (N, 3) [m] in the mesh's own frame, ``faces`` (M, 3) int,
    optional ``uv`` (N, 2) texture coordinates in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None

    def transformed(self, T: np.ndarray) -> "TriMesh":
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        return TriMesh(v, self.faces, self.uv)


def merge(meshes: list[TriMesh]) -> TriMesh:
    vs, fs, off = [], [], 0
    for m in meshes:
        vs.append(m.vertices)
        fs.append(m.faces + off)
        off += len(m.vertices)
    return TriMesh(np.concatenate(vs), np.concatenate(fs))


def box(size: tuple[float, float, float], center=(0.0, 0.0, 0.0)) -> TriMesh:
    """Axis-aligned box of edge lengths ``size`` (3,) [m] centred at ``center``."""
    sx, sy, sz = (0.5 * s for s in size)
    c = np.asarray(center, dtype=float)
    verts, faces = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            # Quad on the face x_axis = sign*s, with in-plane axes a, b chosen so
            # that (a, b, n) is right-handed (outward normal).
            n = np.zeros(3)
            n[axis] = sign
            a = np.zeros(3)
            a[(axis + 1) % 3] = 1.0
            b = np.cross(n, a)
            half = np.array([sx, sy, sz])
            corners = []
            for da, db in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = n * half + da * a * half + db * b * half
                corners.append(p)
            base = len(verts)
            verts.extend(corners)
            faces.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]])
    return TriMesh(np.array(verts) + c, np.array(faces, dtype=np.int64))


def prism(radius: float, height: float, sides: int = 16, center=(0.0, 0.0, 0.0)) -> TriMesh:
    """Closed regular ``sides``-gon prism approximating a z-axis cylinder [m]."""
    c = np.asarray(center, dtype=float)
    ang = 2.0 * math.pi * np.arange(sides) / sides
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(sides)], axis=1)
    bot = ring + [0, 0, -height / 2]
    top = ring + [0, 0, height / 2]
    verts = np.concatenate([bot, top, [[0, 0, -height / 2]], [[0, 0, height / 2]]])
    cb, ct = 2 * sides, 2 * sides + 1
    faces = []
    for i in range(sides):
        j = (i + 1) % sides
        faces += [[i, j, sides + j], [i, sides + j, sides + i]]  # side, outward
        faces += [[cb, j, i]]  # bottom, facing -z
        faces += [[ct, sides + i, sides + j]]  # top, facing +z
    return TriMesh(verts + c, np.array(faces, dtype=np.int64))


def sphere(radius: float, n_lat: int = 8, n_lon: int = 12, center=(0.0, 0.0, 0.0)) -> TriMesh:
    """UV sphere [m]."""
    c = np.asarray(center, dtype=float)
    verts = [[0, 0, radius]]
    for i in range(1, n_lat):
        th = math.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * math.pi * j / n_lon
            verts.append([radius * math.sin(th) * math.cos(ph), radius * math.sin(th) * math.sin(ph), radius * math.cos(th)])
    verts.append([0, 0, -radius])
    faces = []
    for j in range(n_lon):
        faces.append([0, 1 + j, 1 + (j + 1) % n_lon])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a = 1 + i * n_lon + j
            b = 1 + i * n_lon + (j + 1) % n_lon
            cc = a + n_lon
            d = b + n_lon
            faces += [[a, cc, d], [a, d, b]]
    last = len(verts) - 1
    base = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        faces.append([last, base + (j + 1) % n_lon, base + j])
    return TriMesh(np.array(verts, dtype=float) + c, np.array(faces, dtype=np.int64))


def quad(half_x: float, half_y: float, z: float = 0.0) -> TriMesh:
    """Rectangle in the plane z = ``z`` facing +z, with UVs: u along +x, v along +y, in [0, 1]."""
    v = np.array([[-half_x, -half_y, z], [half_x, -half_y, z], [half_x, half_y, z], [-half_x, half_y, z]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    return TriMesh(v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64), uv)


def leaf_cloud(radius: float, n: int, size: float, rng: np.random.Generator, center=(0.0, 0.0, 0.0)) -> TriMesh:
    """``n`` square leaves of edge ``size`` [m], their centres uniform in a ball of
    ``radius`` [m] about ``center``, each facing a uniformly random direction and turned
    by a random angle about it (two triangles a leaf; render them two-sided)."""
    c = np.asarray(center, dtype=float)
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos = c + u * radius * rng.random((n, 1)) ** (1.0 / 3.0)
    nrm = rng.standard_normal((n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(nrm, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(nrm, e1)
    phi = rng.uniform(0.0, 2.0 * math.pi, (n, 1))
    a = (np.cos(phi) * e1 + np.sin(phi) * e2) * (0.5 * size)
    b = (-np.sin(phi) * e1 + np.cos(phi) * e2) * (0.5 * size)
    verts = np.stack([pos - a - b, pos + a - b, pos + a + b, pos - a + b], axis=1).reshape(-1, 3)
    k = 4 * np.arange(n)[:, None]
    faces = np.concatenate([k + [0, 1, 2], k + [0, 2, 3]], axis=0)
    return TriMesh(verts, faces.astype(np.int64))
