"""Lines of sight through the kit and the drummer: which of a shot's points a camera would see.

The kit's own meshes (kit_meshes.py, at a low detail, moving parts at rest) and the drummer's limbs
(capsules between the joints' median places over the song) are rasterised once into a grid of
``VOXEL`` cubes; a segment is blocked when a point along it falls in an occupied cube. Cheap enough to
try hundreds of cameras per rig (camera.py: the default shot finds a side and height from which the face
is clear of stands and cymbals, ``kick-cam`` one that sees the pedal); the rendered picture itself is
checked with Mitsuba's rays (framing.head_visible).
"""

from __future__ import annotations

import functools

import numpy as np

from mvrender.animation.kit import Kit

VOXEL = 0.02                # metres: a cube of the grid
STEP = 0.01                 # metres between the points tested along a segment
DETAIL = 0.3                # tessellation of the kit's meshes for the grid
LIMBS = (("pelvis", "neck", 0.13, 0.14), ("hip.L", "knee.L", 0.08, 0.0), ("hip.R", "knee.R", 0.08, 0.0),
         ("knee.L", "ankle.L", 0.055, 0.0), ("knee.R", "ankle.R", 0.055, 0.0),
         ("shoulder.L", "elbow.L", 0.05, 0.0), ("shoulder.R", "elbow.R", 0.05, 0.0),
         ("elbow.L", "wrist.L", 0.042, 0.0), ("elbow.R", "wrist.R", 0.042, 0.0))
"""The drummer's solid parts: (joint, joint, radius, metres short of the second joint) — the torso stops
below the neck, so that it does not hide the chin."""


class Sightlines:
    """An occupancy grid of the kit and the drummer: ``lo`` (3,) the grid's corner, ``grid`` (X, Y, Z)
    bool, one cube of VOXEL metres per cell."""

    def __init__(self, kit: Kit, joints: dict[str, np.ndarray]):
        from mvrender.scene.kit_meshes import kit_meshes

        rest = kit.rest_parts()
        vertices, faces, base = [], [], 0
        for part in kit_meshes(kit, DETAIL):
            v = np.asarray(part.mesh.vertices, dtype=np.float64)
            if part.attach is not None:
                m = rest[part.attach.split(":", 1)[1]]
                v = v @ m[:3, :3].T + m[:3, 3]
            vertices.append(v)
            faces.append(np.asarray(part.mesh.faces, dtype=np.int64) + base)
            base += len(v)
        pts = [surface_points(np.concatenate(vertices), np.concatenate(faces), 0.75 * VOXEL)]
        solid = [_capsule_points(np.asarray(joints[a], float), np.asarray(joints[b], float), r, short)
                 for a, b, r, short in LIMBS if a in joints and b in joints]
        everything = np.concatenate(pts + solid)
        self.lo = everything.min(axis=0) - 2 * VOXEL
        shape = np.ceil((everything.max(axis=0) + 2 * VOXEL - self.lo) / VOXEL).astype(int)
        self.grid = np.zeros(shape, dtype=bool)
        idx = np.floor((everything - self.lo) / VOXEL).astype(int)
        self.grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True

    def occupied(self, points: np.ndarray) -> np.ndarray:
        """(...) bool: the points (..., 3) lie in an occupied cube (outside the grid: free)."""
        idx = np.floor((np.asarray(points, dtype=np.float64) - self.lo) / VOXEL).astype(int)
        inside = np.all((idx >= 0) & (idx < self.grid.shape), axis=-1)
        idx = np.where(inside[..., None], idx, 0)
        return inside & self.grid[idx[..., 0], idx[..., 1], idx[..., 2]]

    def blocked(self, origin: np.ndarray, points: np.ndarray, spare: float = 0.04) -> np.ndarray:
        """(N,) bool: the segment from ``origin`` (3,) to each point (N, 3), less its last ``spare``
        metres (the point's own surface), passes through the kit or the drummer."""
        o = np.asarray(origin, dtype=np.float64)
        d = np.asarray(points, dtype=np.float64) - o
        length = np.linalg.norm(d, axis=1)
        # only the stretch inside the grid can be blocked: clip each segment to the grid's box
        hi = self.lo + np.array(self.grid.shape) * VOXEL
        with np.errstate(divide="ignore", invalid="ignore"):
            t0, t1 = (self.lo - o) / d, (hi - o) / d
        enter = np.clip(np.nanmax(np.minimum(t0, t1), axis=1), 0.0, 1.0)
        stop = 1.0 - spare / np.maximum(length, 1e-9)
        leave = np.clip(np.minimum(np.nanmin(np.maximum(t0, t1), axis=1), stop), 0.0, 1.0)
        n = int(np.ceil(float(np.max((leave - enter) * length, initial=0.0)) / STEP)) + 1
        u = np.linspace(0.0, 1.0, n)
        t = enter[:, None] + u[None] * np.maximum(leave - enter, 0.0)[:, None]
        return np.any(self.occupied(o + t[..., None] * d[:, None]), axis=1) & (leave > enter)

    def clear_around(self, p: np.ndarray, radius: float) -> bool:
        """Nothing of the kit or the drummer within ``radius`` metres of the point ``p`` (3,)."""
        return not bool(np.any(self.occupied(np.asarray(p, dtype=np.float64) + _ball(radius))))


@functools.lru_cache(maxsize=4)
def _ball(radius: float) -> np.ndarray:
    """(N, 3) offsets of the grid's cube centres within ``radius`` metres of a point."""
    k = int(np.ceil(radius / VOXEL))
    g = np.arange(-k, k + 1) * VOXEL
    cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return cube[np.linalg.norm(cube, axis=1) <= radius]


def surface_points(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """(N, 3) points on every triangle no farther than ``spacing`` apart (a barycentric lattice per
    triangle, as fine as its longest edge needs)."""
    tri = vertices[faces]                                                     # (F, 3, 3)
    sides = tri - tri[:, [1, 2, 0]]
    edge = np.sqrt(np.max(np.einsum("fkj,fkj->fk", sides, sides), axis=1))
    m = np.maximum(np.ceil(edge / spacing).astype(int), 1)
    out = [vertices]
    for k in np.unique(m):
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        a, b = i[keep] / k, j[keep] / k
        w = np.stack([1 - a - b, a, b], axis=1)                               # (S, 3)
        out.append(np.einsum("sk,fkj->fsj", w, tri[m == k]).reshape(-1, 3))
    return np.concatenate(out)


def _capsule_points(a: np.ndarray, b: np.ndarray, r: float, short: float) -> np.ndarray:
    """(N, 3) the centres of the grid-sized cubes inside a capsule (filled, so that no line of sight
    slips through it)."""
    ab = b - a
    length = float(np.linalg.norm(ab))
    if short > 0 and length > short:
        b = a + ab * (1.0 - short / length)
    lo, hi = np.minimum(a, b) - r, np.maximum(a, b) + r
    axes = [np.arange(lo[i], hi[i] + 1e-9, 0.5 * VOXEL) for i in range(3)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ab = b - a
    t = np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return p[np.linalg.norm(p - (a + t[:, None] * ab), axis=1) <= r]
