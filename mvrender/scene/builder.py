"""Build the Mitsuba scene once: kit, drummer, stage, lights, camera.

Meshes are grouped by material and by what moves them: all static geometry of one material becomes
one Mitsuba mesh; every moving group (one material, possibly many rigid pieces that follow different
joints or kit parts) becomes one mesh whose vertex positions are written per frame (see update.py).
The scene is loaded with ``optimize=False`` so the meshes keep their own ``vertex_positions`` keys.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mvrender.animation.kit import Kit
from mvrender.animation.skeleton import Skeleton
from mvrender.scene.body_meshes import body_meshes, stick_meshes
from mvrender.scene.human import SkinnedGroup, human_groups
from mvrender.scene.kit_meshes import kit_meshes
from mvrender.scene.materials import MATERIALS
from mvrender.scene.shapes import MeshPart, render_arrays
from mvrender.scene.stage import Stage, stage_meshes


@dataclass
class MovingGroup:
    """One Mitsuba mesh made of rigid pieces that follow different transforms."""

    name: str
    material: str
    attach: list[str]                  # per piece: "part:<name>" or "joint:<name>"
    local_vertices: list[np.ndarray]   # per piece (V_i, 3) in the attach frame
    local_normals: list[np.ndarray]    # per piece (V_i, 3)
    faces: np.ndarray                  # (F, 3) uint32 over the concatenated vertices
    uv: np.ndarray | None = None       # (V, 2) texture coordinates of the concatenated vertices, or none


@dataclass
class SceneParts:
    static: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    """mesh name → (world vertices (V, 3), normals (V, 3), faces (F, 3))"""
    static_material: dict[str, str] = field(default_factory=dict)
    static_uv: dict[str, np.ndarray | None] = field(default_factory=dict)
    """mesh name → (V, 2) texture coordinates, or None (no part of that mesh has a UV map)"""
    moving: dict[str, MovingGroup] = field(default_factory=dict)
    skinned: dict[str, SkinnedGroup] = field(default_factory=dict)
    """mesh name → a region of the human drummer, skinned per frame (human.py)"""

    @property
    def triangle_count(self) -> int:
        return int(sum(len(m[2]) for m in self.static.values())
                   + sum(len(g.faces) for g in self.moving.values())
                   + sum(len(g.faces) for g in self.skinned.values()))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name)


def collect_parts(kit: Kit, skeleton: Skeleton, stage: Stage, detail: float = 1.0,
                  rest_parts: dict[str, np.ndarray] | None = None, body: str = "mannequin",
                  looks=None) -> SceneParts:
    """Group every mesh of the kit, the drummer, the sticks and the stage by material and motion.

    body: "mannequin" (rigid pieces on the joints) or "human" (a skinned body dressed in ``looks``, a
    profile's Looks)."""
    mannequin = body_meshes(skeleton, detail) if body == "mannequin" else []
    pieces: list[MeshPart] = (kit_meshes(kit, detail) + mannequin
                              + stick_meshes(skeleton.proportions, detail) + stage_meshes(stage))
    out = SceneParts()
    if body == "human":
        out.skinned = {g.name: g for g in human_groups(skeleton, looks, detail)}
    static: dict[str, list[tuple]] = {}
    moving: dict[str, list[tuple[MeshPart, tuple]]] = {}
    uvs: dict[tuple[bool, str], list] = {}
    for p in pieces:
        if p.material not in MATERIALS:
            raise KeyError(f"mesh {p.name!r} uses unknown material {p.material!r}")
        *arrays, uv = render_arrays(p)   # crease-aware normals: crisp caps, smooth curves
        arrays = tuple(arrays)
        uvs.setdefault((p.attach is None, p.material), []).append((len(arrays[0]), uv))
        if p.attach is None:
            static.setdefault(p.material, []).append(arrays)
        else:
            moving.setdefault(p.material, []).append((p, arrays))
    for mat, arrays in static.items():
        name = f"static_{_safe(mat)}"
        out.static[name] = _concat(arrays)
        out.static_material[name] = mat
        out.static_uv[name] = _concat_uv(uvs[(True, mat)])
    for mat, items in moving.items():
        name = f"moving_{_safe(mat)}"
        _, _, faces = _concat([a for _, a in items])
        out.moving[name] = MovingGroup(name, mat, [p.attach for p, _ in items],
                                       [a[0].astype(np.float64) for _, a in items],
                                       [a[1].astype(np.float64) for _, a in items], faces,
                                       _concat_uv(uvs[(False, mat)]))
    return out


def _concat_uv(uvs: list[tuple[int, np.ndarray | None]]) -> np.ndarray | None:
    """The texture coordinates of concatenated parts ((vertex count, uv or None) each), zeros where a
    part has none; None when none has any."""
    if all(uv is None for _, uv in uvs):
        return None
    return np.concatenate([uv if uv is not None else np.zeros((n, 2), np.float32) for n, uv in uvs])


def _concat(arrays: list[tuple[np.ndarray, np.ndarray, np.ndarray]]):
    """Concatenate (vertices, normals, faces) triples into one mesh's arrays."""
    base = np.cumsum([0] + [len(v) for v, _, _ in arrays[:-1]])
    return (np.concatenate([v for v, _, _ in arrays]), np.concatenate([n for _, n, _ in arrays]),
            np.concatenate([f.astype(np.int64) + b for (_, _, f), b in zip(arrays, base)]).astype(np.uint32))


def mitsuba_mesh(name: str, vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray, bsdf,
                 uv: np.ndarray | None = None):
    """A Mitsuba mesh filled from numpy arrays, with a BSDF object (and texture coordinates ``uv``)."""
    import mitsuba as mi

    props = mi.Properties()
    props["bsdf"] = bsdf
    mesh = mi.Mesh(name, len(vertices), len(faces), props=props, has_vertex_normals=True,
                   has_vertex_texcoords=uv is not None)
    params = mi.traverse(mesh)
    arrays = {"vertex_positions": vertices, "vertex_normals": normals, "vertex_texcoords": uv}
    for key, arr in arrays.items():
        if arr is not None:   # the buffer's own type: mi.Float is a scalar in scalar_rgb, an array otherwise
            params[key] = type(params[key])(np.ascontiguousarray(arr, dtype=np.float32).ravel())
    params["faces"] = type(params["faces"])(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    params.update()
    return mesh


def scene_dict(parts: SceneParts, stage: Stage, sensor: dict, integrator: dict,
               initial_moving: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict:
    """The Mitsuba scene dictionary (BSDFs shared by id, meshes as objects)."""
    import mitsuba as mi

    bsdfs = {name: mi.load_dict(MATERIALS[name]) for name in
             set(parts.static_material.values()) | {g.material for g in parts.moving.values()}}
    d: dict = {"type": "scene", "integrator": integrator, "sensor": sensor}
    for name, (v, n, f) in parts.static.items():
        d[name] = mitsuba_mesh(name, v, n, f, bsdfs[parts.static_material[name]], parts.static_uv.get(name))
    for name, g in parts.moving.items():
        v, n = initial_moving[name]
        d[name] = mitsuba_mesh(name, v, n, g.faces, bsdfs[g.material], g.uv)
    for name, g in parts.skinned.items():
        v, n = initial_moving[name]
        d[name] = mitsuba_mesh(name, v, n, g.faces, mi.load_dict(g.bsdf))
    d.update(stage.emitters())
    return d
