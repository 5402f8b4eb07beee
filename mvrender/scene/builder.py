"""Build the Mitsuba scene once: kit, drummer, stage, lights, camera.

Meshes are grouped by material and by what moves them: all static geometry of one material becomes
one Mitsuba mesh; every moving group (one material, possibly many rigid pieces that follow different
joints or kit parts) becomes one mesh whose vertex positions are written per frame (see update.py).
The scene is loaded with ``optimize=False`` so the meshes keep their own ``vertex_positions`` keys.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from mvrender.animation.kit import Kit
from mvrender.animation.skeleton import Skeleton
from mvrender.scene.materials import MATERIALS
from mvrender.scene.meshes import MeshPart, body_meshes, kit_meshes, stick_meshes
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

    @property
    def vertex_count(self) -> int:
        return sum(len(v) for v in self.local_vertices)


@dataclass
class SceneParts:
    static: dict[str, trimesh.Trimesh] = field(default_factory=dict)    # mesh name → world mesh
    static_material: dict[str, str] = field(default_factory=dict)
    moving: dict[str, MovingGroup] = field(default_factory=dict)

    @property
    def triangle_count(self) -> int:
        return int(sum(len(m.faces) for m in self.static.values())
                   + sum(len(g.faces) for g in self.moving.values()))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name)


def collect_parts(kit: Kit, skeleton: Skeleton, stage: Stage, detail: float = 1.0,
                  rest_parts: dict[str, np.ndarray] | None = None) -> SceneParts:
    """Group every mesh of the kit, the drummer, the sticks and the stage by material and motion."""
    pieces: list[MeshPart] = (kit_meshes(kit, detail) + body_meshes(skeleton, detail)
                              + stick_meshes(skeleton.proportions, detail) + stage_meshes(stage))
    out = SceneParts()
    static: dict[str, list[trimesh.Trimesh]] = {}
    moving: dict[str, list[MeshPart]] = {}
    for p in pieces:
        if p.material not in MATERIALS:
            raise KeyError(f"mesh {p.name!r} uses unknown material {p.material!r}")
        if p.attach is None:
            static.setdefault(p.material, []).append(p.mesh)
        else:
            moving.setdefault(p.material, []).append(p)
    for mat, meshes in static.items():
        name = f"static_{_safe(mat)}"
        out.static[name] = trimesh.util.concatenate(meshes)
        out.static_material[name] = mat
    for mat, parts in moving.items():
        verts, norms, faces, attach = [], [], [], []
        base = 0
        for p in parts:
            m = p.mesh
            verts.append(np.asarray(m.vertices, dtype=np.float64))
            norms.append(np.asarray(m.vertex_normals, dtype=np.float64))
            faces.append(np.asarray(m.faces, dtype=np.int64) + base)
            base += len(m.vertices)
            attach.append(p.attach)
        name = f"moving_{_safe(mat)}"
        out.moving[name] = MovingGroup(name, mat, attach, verts, norms,
                                       np.concatenate(faces).astype(np.uint32))
    return out


def mitsuba_mesh(name: str, vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray, bsdf):
    """A Mitsuba mesh filled from numpy arrays, with a BSDF object."""
    import mitsuba as mi

    props = mi.Properties()
    props["bsdf"] = bsdf
    mesh = mi.Mesh(name, len(vertices), len(faces), props=props, has_vertex_normals=True)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    params["vertex_normals"] = mi.Float(np.ascontiguousarray(normals, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    params.update()
    return mesh


def scene_dict(parts: SceneParts, stage: Stage, sensor: dict, integrator: dict,
               initial_moving: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict:
    """The Mitsuba scene dictionary (BSDFs shared by id, meshes as objects)."""
    import mitsuba as mi

    bsdfs = {name: mi.load_dict(MATERIALS[name]) for name in
             set(parts.static_material.values()) | {g.material for g in parts.moving.values()}}
    d: dict = {"type": "scene", "integrator": integrator, "sensor": sensor}
    for name, mesh in parts.static.items():
        d[name] = mitsuba_mesh(name, mesh.vertices, mesh.vertex_normals, mesh.faces,
                               bsdfs[parts.static_material[name]])
    for name, g in parts.moving.items():
        v, n = initial_moving[name]
        d[name] = mitsuba_mesh(name, v, n, g.faces, bsdfs[g.material])
    d.update(stage.emitters())
    return d
