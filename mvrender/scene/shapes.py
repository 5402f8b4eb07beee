"""Mesh building blocks: the MeshPart record, closed primitives (lathe, rod, tube, ellipsoid, capsule,
box, torus), frame helpers, a collector that merges meshes per part, and renderer arrays with
crease-aware normals. ``tess(base, detail)`` scales a tessellation count with ``detail`` (0.5 draft,
1.0 default). Used by :mod:`mvrender.scene.kit_meshes` and :mod:`mvrender.scene.body_meshes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from mvrender.errors import SceneError
from mvrender.scene.materials import MATERIALS


@dataclass(frozen=True, eq=False)
class UVMap:
    """Texture coordinates of a mesh computed from its vertex positions in the map's own frame
    (``frame`` (4, 4): map frame → the mesh's frame, e.g. a kit piece's frame):

    * ``polar``     u = r / size, v = θ / 2π about local +Y (a cymbal: u runs across the lathe grooves)
    * ``cylinder``  u = turns · θ / 2π, v = -y / size around local +Y (a drum shell)
    * ``planar``    u = 0.5 - x / (2 size), v = 0.5 + z / (2 size) (a drum head seen from local -Y)

    with θ = atan2(z, x). The angle wraps: faces that straddle θ = 0 get their own copies of the
    low-side vertices, one period on, so a texture repeats across the seam.
    """

    kind: Literal["polar", "cylinder", "planar"]
    frame: np.ndarray
    size: float
    turns: int = 1

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        """(V, 2) float32 texture coordinates of (V, 3) positions in the mesh's frame."""
        m = np.asarray(self.frame, dtype=np.float64)
        q = (np.asarray(positions, dtype=np.float64) - m[:3, 3]) @ m[:3, :3]
        theta = np.mod(np.arctan2(q[:, 2], q[:, 0]), 2.0 * np.pi) / (2.0 * np.pi)
        if self.kind == "polar":
            uv = np.stack([np.hypot(q[:, 0], q[:, 2]) / self.size, theta], axis=1)
        elif self.kind == "cylinder":
            uv = np.stack([theta * self.turns, -q[:, 1] / self.size], axis=1)
        else:
            uv = np.stack([0.5 - 0.5 * q[:, 0] / self.size, 0.5 + 0.5 * q[:, 2] / self.size], axis=1)
        return uv.astype(np.float32)

    def apply(self, pos: np.ndarray, nrm: np.ndarray, faces: np.ndarray):
        """Renderer arrays with texture coordinates: (pos, nrm, faces, uv), seam vertices split."""
        uv = self(pos)
        if self.kind == "planar":
            return pos, nrm, faces, uv
        k, period = (1, 1.0) if self.kind == "polar" else (0, float(self.turns))
        w = uv[faces, k]
        low = ((w.max(axis=1) - w.min(axis=1)) > 0.5 * period)[:, None] & (w < 0.5 * period)
        if not low.any():
            return pos, nrm, faces, uv
        src, inverse = np.unique(faces[low], return_inverse=True)
        faces = faces.copy()
        faces[low] = (len(pos) + inverse).astype(faces.dtype)
        extra = uv[src].copy()
        extra[:, k] += period
        return (np.concatenate([pos, pos[src]]), np.concatenate([nrm, nrm[src]]), faces,
                np.concatenate([uv, extra]))


@dataclass(frozen=True)
class MeshPart:
    name: str               # unique, e.g. "snare.shell", "body.forearm.L"
    mesh: trimesh.Trimesh   # vertices in the frame given by ``attach`` (world when attach is None)
    material: str           # key of materials.MATERIALS
    attach: str | None      # None | "part:<name>" | "joint:<joint name>"
    uv: UVMap | None = None  # texture coordinates (textured or anisotropic materials), else none


def triangle_count(parts: list[MeshPart]) -> int:
    return int(sum(len(p.mesh.faces) for p in parts))


# ================================================================================================
# primitives
# ================================================================================================
EPS = 1e-9
Y_AXIS = np.array([0.0, 1.0, 0.0])


def tess(base: float, detail: float, lo: int = 6, mult: int = 1) -> int:
    """Tessellation count ``base·detail``, at least ``lo``, rounded up to a multiple of ``mult``."""
    n = max(lo, int(round(base * detail)))
    return int(math.ceil(n / mult) * mult)


def lathe(profile, sections: int) -> trimesh.Trimesh:
    """Revolve a closed (r, y) profile loop about +Y into a closed solid with outward normals.

    Points with r = 0 become single pole vertices (no degenerate faces); consecutive points on the
    axis are not joined. Angle θ_k = 2πk/sections, x = r cos θ, z = r sin θ (θ = 90° is local +Z).
    """
    p = np.asarray(profile, dtype=np.float64).reshape(-1, 2)
    keep = [0]
    for i in range(1, len(p)):
        if np.linalg.norm(p[i] - p[keep[-1]]) > 1e-10:
            keep.append(i)
    if len(keep) > 1 and np.linalg.norm(p[keep[-1]] - p[keep[0]]) < 1e-10:
        keep.pop()
    p = p[keep]
    p[:, 0] = np.where(p[:, 0] < EPS, 0.0, p[:, 0])
    n = int(sections)
    th = 2.0 * np.pi * np.arange(n) / n
    c, s = np.cos(th), np.sin(th)
    verts, rings = [], []
    count = 0
    for r, y in p:
        if r == 0.0:
            verts.append(np.array([[0.0, y, 0.0]]))
            rings.append(np.full(n, count))
            count += 1
        else:
            verts.append(np.stack([r * c, np.full(n, y), r * s], axis=1))
            rings.append(np.arange(count, count + n))
            count += n
    faces = []
    P = len(p)
    for i in range(P):
        j = (i + 1) % P
        pa, pb = p[i, 0] == 0.0, p[j, 0] == 0.0
        if pa and pb:
            continue
        a, b = rings[i], rings[j]
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        if not pb:
            faces.append(np.stack([a, b, b1], axis=1))
        if not pa:
            faces.append(np.stack([a, b1, a1], axis=1))
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def basis_y(d: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) taking +Y to the unit vector ``d``."""
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d)
    if d[1] > 1.0 - 1e-12:
        return np.eye(3)
    if d[1] < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    return trimesh.geometry.align_vectors(Y_AXIS, d)[:3, :3]


def matrix4(rot: np.ndarray | None = None, t=None) -> np.ndarray:
    m = np.eye(4)
    if rot is not None:
        m[:3, :3] = rot
    if t is not None:
        m[:3, 3] = t
    return m


def transformed(mesh: trimesh.Trimesh, m: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(m)
    return out


def aligned_along(mesh: trimesh.Trimesh, a, b=None, direction=None) -> trimesh.Trimesh:
    """Move a mesh built along +Y from the origin so it starts at ``a`` pointing to ``b``."""
    d = (np.asarray(b, float) - np.asarray(a, float)) if direction is None else np.asarray(direction, float)
    return transformed(mesh, matrix4(basis_y(d), a))


def cylinder_profile(r: float, y0: float, y1: float) -> list:
    return [(0.0, y0), (r, y0), (r, y1), (0.0, y1)]


def rod(a, b, r: float, n: int) -> trimesh.Trimesh:
    """Solid cylinder from point a to point b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    L = float(np.linalg.norm(b - a))
    return aligned_along(lathe(cylinder_profile(r, 0.0, L), n), a, b)


def tube(a, b, r_in: float, r_out: float, n: int) -> trimesh.Trimesh:
    a, b = np.asarray(a, float), np.asarray(b, float)
    L = float(np.linalg.norm(b - a))
    return aligned_along(lathe([(r_in, 0.0), (r_out, 0.0), (r_out, L), (r_in, L)], n), a, b)


def ellipsoid(centre, semi, n: int, rot: np.ndarray | None = None) -> trimesh.Trimesh:
    """Ellipsoid with semi-axes (sx, sy, sz) in the frame ``rot`` (columns = axes)."""
    m = max(3, n // 2)
    a = np.linspace(-0.5 * np.pi, 0.5 * np.pi, m + 1)
    mesh = lathe(np.stack([np.cos(a), np.sin(a)], axis=1), n)
    v = mesh.vertices * np.asarray(semi, float)
    if rot is not None:
        v = v @ np.asarray(rot, float).T
    mesh.vertices = v + np.asarray(centre, float)
    return mesh


def sphere(centre, r: float, n: int) -> trimesh.Trimesh:
    return ellipsoid(centre, (r, r, r), n)


def capsule(a, b, r0: float, r1: float, n: int, m: int = 4, bulge: float = 0.0,
            body: int = 6) -> trimesh.Trimesh:
    """A tapered capsule from a (radius r0) to b (radius r1), optionally bulging in the middle."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    L = float(np.linalg.norm(b - a))
    prof = []
    for t in np.linspace(-0.5 * np.pi, 0.0, m + 1)[:-1]:
        prof.append((r0 * math.cos(t), r0 * math.sin(t)))
    for u in np.linspace(0.0, 1.0, body + 1):
        prof.append((r0 + (r1 - r0) * u + bulge * math.sin(math.pi * u), L * u))
    for t in np.linspace(0.0, 0.5 * np.pi, m + 1)[1:]:
        prof.append((r1 * math.cos(t), L + r1 * math.sin(t)))
    return aligned_along(lathe(prof, n), a, b)


def box(extents, centre=(0, 0, 0), rot: np.ndarray | None = None) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=np.asarray(extents, float), transform=matrix4(rot, centre))


def frame_from_axes(x_axis, y_axis) -> np.ndarray:
    """Rotation with columns (x, y, z) from a y axis and an approximate x axis."""
    y = np.asarray(y_axis, float)
    y = y / np.linalg.norm(y)
    x = np.asarray(x_axis, float)
    x = x - np.dot(x, y) * y
    x = x / np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def apply_point(m: np.ndarray, p) -> np.ndarray:
    return m[:3, :3] @ np.asarray(p, float) + m[:3, 3]


def radial(theta: float) -> np.ndarray:
    return np.array([math.cos(theta), 0.0, math.sin(theta)])


def rot_y_to(theta: float) -> np.ndarray:
    """Rotation about +Y taking +X to (cos θ, 0, sin θ) (and +Z to the tangent (-sin θ, 0, cos θ))."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


class PartCollector:
    """Collects meshes by part name, then concatenates them into MeshParts."""

    def __init__(self) -> None:
        self._d: dict[str, tuple[str, str | None, list[trimesh.Trimesh]]] = {}
        self._uv: dict[str, UVMap] = {}

    def add(self, name: str, material: str, attach: str | None, *meshes: trimesh.Trimesh,
            uv: UVMap | None = None) -> None:
        """Meshes of part ``name``; ``uv``: its texture coordinates (one map for all its meshes)."""
        if material not in MATERIALS:
            raise SceneError(f"unknown material {material!r} for {name}")
        if name in self._d:
            mat, att, lst = self._d[name]
            if (mat, att) != (material, attach) or uv is not self._uv.get(name):
                raise ValueError(f"part {name!r} added with two materials/attachments/uv maps")
            lst.extend(meshes)
        else:
            self._d[name] = (material, attach, list(meshes))
            if uv is not None:
                self._uv[name] = uv

    def parts(self) -> list[MeshPart]:
        out = []
        for name, (mat, att, lst) in self._d.items():
            if not lst:
                continue
            mesh = lst[0] if len(lst) == 1 else trimesh.util.concatenate(lst)
            mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
            area = mesh.area_faces
            if np.any(area < 1e-14):
                mesh.update_faces(area >= 1e-14)
                mesh.remove_unreferenced_vertices()
            out.append(MeshPart(name, mesh, mat, att, self._uv.get(name)))
        return out


def clip_floor(mesh: trimesh.Trimesh, y0: float = 0.0) -> trimesh.Trimesh:
    """Flatten the part of a closed mesh below y0 onto the floor plane (a flat rubber sole)."""
    v = mesh.vertices.copy()
    v[:, 1] = np.maximum(v[:, 1], y0)
    out = trimesh.Trimesh(v, mesh.faces, process=False)
    keep = out.area_faces > 1e-14
    if not keep.all():
        out.update_faces(keep)
    return out


# ================================================================================================
# export helper
# ================================================================================================
def render_arrays(part: MeshPart):
    """(positions, normals, faces, texture coordinates (V, 2) or None) of a part for the renderer."""
    pos, nrm, faces = mesh_arrays(part.mesh)
    if part.uv is None:
        return pos, nrm, faces, None
    return part.uv.apply(pos, nrm, faces)


def mesh_arrays(mesh: trimesh.Trimesh, crease_deg: float = 35.0):
    """(positions (V, 3) float32, normals (V, 3) float32, faces (F, 3) uint32) for a renderer.

    Vertex normals are smoothed across edges flatter than ``crease_deg``; vertices on sharper
    edges are split, so cylinders keep crisp caps and curved surfaces shade smoothly.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    fn_w = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])   # area-weighted face normals
    ln = np.linalg.norm(fn_w, axis=1, keepdims=True)
    fn = fn_w / np.maximum(ln, 1e-30)
    corners_v = f.ravel()
    corners_f = np.repeat(np.arange(len(f)), 3)
    # faces around each vertex (CSR)
    order = np.argsort(corners_v, kind="stable")
    sv, sf = corners_v[order], corners_f[order]
    starts = np.searchsorted(sv, np.arange(len(v)))
    counts = np.bincount(sv, minlength=len(v))
    cos_c = math.cos(math.radians(crease_deg))
    normals = np.zeros((len(corners_v), 3))
    maxval = int(counts.max()) if len(counts) else 0
    for k in range(maxval):
        has = counts[corners_v] > k
        idx = np.nonzero(has)[0]
        g = sf[starts[corners_v[idx]] + k]
        ok = np.einsum("ij,ij->i", fn[corners_f[idx]], fn[g]) >= cos_c
        np.add.at(normals, idx[ok], fn_w[g[ok]])
    nn = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(nn > 1e-30, normals / np.maximum(nn, 1e-30), fn[corners_f])
    key = np.concatenate([corners_v[:, None].astype(np.float64), np.round(normals, 4)], axis=1)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    first = np.zeros(len(uniq), dtype=np.int64)
    first[inverse[::-1]] = np.arange(len(inverse))[::-1]
    pos = v[corners_v[first]].astype(np.float32)
    nrm = normals[first].astype(np.float32)
    faces = inverse.reshape(-1, 3).astype(np.uint32)
    return pos, nrm, faces
