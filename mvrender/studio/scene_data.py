"""The renderer's meshes as the studio page draws them: one JSON manifest and one binary blob.

The groups are the ones ``scene.builder.collect_parts`` makes for Mitsuba (the same kit, sticks, body and
stage, at a lower ``detail``: fewer segments around the cylinders and cymbals): static groups in world
space; each rigid piece of a moving group as a mesh of its own in its attach frame; each region of the
human with its skin weights. Everything that moves follows *nodes*: the joints and kit parts the rigid
pieces are attached to (``joint:<name>``, ``part:<name>``) and the human's skin bones (``bone:<k>``, four
influences per vertex, the asset's weights). A frame is one (4, 4) matrix per node: the attach frame's
world transform, or the skin bone's skinning transform (world now times bind inverse), so the page's
vertex = Σ wᵢ·Mᵢ·v with the rest vertices sent here.

What differs from the path-traced frame: the page blends the human's skin bones linearly (in its script,
on the CPU: a software WebGL skins ~10x slower) where the renderer blends dual quaternions
(``scene.human.skin``), so a strongly twisted forearm thins a little on the page; materials are a base
colour, a metalness and a roughness read from each BSDF (``preview_material``), without the front heads'
printed logos; the stage's area lights are spot lights from the same places (in the page's software
quality: distant lights, every light summed at the vertices), without shadows or light bouncing; the
music-driven cue spots follow the intensities the render writes (``Studio.cue_chunk``); and the page
draws the larger meshes decimated and the large flat panels cut finer (``_lighter``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from mvrender.animation.motion import Motion
from mvrender.export.pbr import pbr_of
from mvrender.scene.builder import SceneParts
from mvrender.scene.human import vertex_normals
from mvrender.scene.materials import MATERIALS

PAGE_MIN_FACES = 400       # meshes with fewer triangles are not decimated for the page
PAGE_MAX_EDGE = 1.0        # metres: the longest edge of a few-triangle mesh on the page (see _lighter)
SKIN_INFLUENCES = 4        # three.js skins with four bones per vertex; the asset has four


@dataclass
class NodeTable:
    """The nodes of the page's skeleton: attach frames of the rigid moving pieces, then skin bones.

    attach : (N_a,) "joint:<name>" / "part:<name>"
    body   : the HumanBody whose skin bones follow (None for the mannequin)
    """

    attach: list[str]
    body: object | None

    @property
    def names(self) -> list[str]:
        n_bones = 0 if self.body is None else len(self.body.bone_joint)
        return self.attach + [f"bone:{k}" for k in range(n_bones)]

    def matrices(self, joint_world: np.ndarray, joint_names, part_world: np.ndarray,
                 part_names) -> np.ndarray:
        """(F, N, 16) float32: every node's matrix at every frame, column-major (three.js
        ``Matrix4.fromArray``), metres; from the joints' (F, J, 4, 4) and the kit parts' (F, P, 4, 4) world
        transforms (a Motion's ``joint_world``, ``part_world`` and their names)."""
        joints = {str(n): i for i, n in enumerate(joint_names)}
        parts = {str(n): i for i, n in enumerate(part_names)}
        F = len(joint_world)
        out = np.empty((F, len(self.names), 4, 4), dtype=np.float64)
        for k, attach in enumerate(self.attach):
            kind, target = attach.split(":", 1)
            out[:, k] = joint_world[:, joints[target]] if kind == "joint" else part_world[:, parts[target]]
        if self.body is not None:
            order = [joints[n] for n in self.body.skeleton.names]
            a = len(self.attach)
            for f in range(F):
                out[f, a:] = self.body.transforms(joint_world[f][order])
        return np.ascontiguousarray(out.transpose(0, 1, 3, 2).reshape(F, -1, 16), dtype=np.float32)

    def of_motion(self, motion: Motion) -> np.ndarray:
        """``matrices`` at every frame of ``motion``."""
        return self.matrices(motion.joint_world, motion.joint_names, motion.part_world, motion.part_names)


class Blob:
    """Arrays appended into one little-endian byte string; each recorded as {offset, count, type}."""

    TYPES = {np.dtype(np.float32): "f32", np.dtype(np.uint32): "u32", np.dtype(np.uint16): "u16"}

    def __init__(self):
        self.chunks: list[bytes] = []
        self.size = 0

    def add(self, array: np.ndarray, dtype) -> dict:
        a = np.ascontiguousarray(array, dtype=dtype)
        ref = {"offset": self.size, "count": int(a.size), "type": self.TYPES[a.dtype]}
        data = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
        pad = (-len(data)) % 4
        self.chunks.append(data + b"\0" * pad)
        self.size += len(data) + pad
        return ref

    def bytes(self) -> bytes:
        return b"".join(self.chunks)


def preview_material(bsdf: dict) -> dict:
    """{colour (3,) linear RGB, metalness 0..1, roughness 0.04..1} of a Mitsuba BSDF dict: the export's
    metallic-roughness reading of it (``export.pbr.pbr_of``: a conductor's reflectance from its eta and k,
    a blend's two mixed by their weight, a texture's mean colour)."""
    pbr = pbr_of(bsdf)
    return {"colour": _rgb3(pbr.base_color), "metalness": float(pbr.metallic),
            "roughness": float(np.clip(pbr.roughness, 0.04, 1.0))}


def _rgb3(c) -> list[float]:
    return [round(float(x), 4) for x in np.broadcast_to(np.asarray(c, dtype=np.float64), (3,))]


def decimated(v: np.ndarray, f: np.ndarray, keep: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """(vertices, normals, faces, source) of mesh (v, f) with about ``keep`` of its triangles: its vertices
    welded where they coincide (copies on a hard edge or a seam), then collapsed edge by edge in the order
    of least quadric error (``fast_simplification``); smooth area-weighted normals; ``source[i]`` the
    original vertex nearest to new vertex i among those collapsed into it (whose skin weights it takes)."""
    import fast_simplification

    key = np.round(np.asarray(v, dtype=np.float64) / 1e-6).astype(np.int64)
    _, first, weld = np.unique(key, axis=0, return_index=True, return_inverse=True)
    wv, wf = v[first].astype(np.float64), weld.reshape(-1)[f]
    wf = wf[(wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 0] != wf[:, 2])].astype(np.int32)
    pts, faces, collapses = fast_simplification.simplify(wv, wf, target_reduction=1.0 - keep,
                                                         return_collapses=True)
    _, _, into = fast_simplification.replay_simplification(wv.astype(np.float32), wf, collapses)
    d = np.linalg.norm(wv - pts[into], axis=1)
    order = np.lexsort((d, into))
    nearest = order[np.r_[True, into[order][1:] != into[order][:-1]]]    # one per new vertex, in order
    return (pts.astype(np.float32), vertex_normals(pts, faces).astype(np.float32), faces.astype(np.uint32),
            first[nearest])


def _lighter(v, n, f, keep: float):
    """(v, n, f, source) of a mesh for the page: decimated to ``keep`` of its triangles when it has more
    than PAGE_MIN_FACES of them; a mesh of few large triangles (the floor, the backdrop) cut into
    triangles of edges up to PAGE_MAX_EDGE, so light summed at the vertices still shows a spot's pool;
    else as it is (source: every vertex its own)."""
    if keep >= 1.0:
        return v, n, f, np.arange(len(v))
    if len(f) > PAGE_MIN_FACES:
        return decimated(v, f, keep)
    edges = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2)
    big = edges.min(axis=1) > PAGE_MAX_EDGE / 3          # a panel's faces, not the slivers of its sides
    if not big.any():
        return v, n, f, np.arange(len(v))
    import trimesh.remesh

    sv, sf, index = trimesh.remesh.subdivide_to_size(v, f[big], PAGE_MAX_EDGE, return_index=True)
    sf = np.concatenate([sf, f[~big]])
    # each new vertex on a face of the original: the normal of that face's first vertex (a flat panel's)
    face_of = np.zeros(len(sv), dtype=np.int64)
    face_of[sf.reshape(-1)] = np.repeat(np.arange(len(sf)), 3)
    source = np.concatenate([f[big][index, 0], f[~big][:, 0]])[face_of]
    return sv.astype(np.float32), n[source], sf.astype(np.uint32), source


def scene_payload(parts: SceneParts, keep: float = 1.0) -> tuple[dict, bytes, NodeTable]:
    """(manifest, blob, nodes) of the groups of ``parts``. Manifest: {"nodes": [names], "meshes": [{name,
    kind "static"|"rigid"|"skinned", node (rigid: its node), material {colour, metalness, roughness},
    position/normal/index/skinIndex/skinWeight: blob refs}]}; positions and normals (V, 3) float32 metres
    (world; a rigid piece's in its node's frame), index (F, 3) uint32, skinIndex (V, 4) uint16 into the
    nodes, skinWeight (V, 4) float32. ``keep`` < 1: every mesh of more than PAGE_MIN_FACES triangles
    decimated to about that share of them (``decimated``)."""
    blob, meshes, attach = Blob(), [], []
    for name, (v, n, f) in parts.static.items():
        v, n, f, _ = _lighter(v, n, f, keep)
        meshes.append({"name": name, "kind": "static",
                       "material": preview_material(MATERIALS[parts.static_material[name]]),
                       "position": blob.add(v, np.float32), "normal": blob.add(n, np.float32),
                       "index": blob.add(f, np.uint32)})
    for name, g in parts.moving.items():
        start = 0
        for k, (a, lv, ln) in enumerate(zip(g.attach, g.local_vertices, g.local_normals)):
            if a not in attach:
                attach.append(a)
            stop = start + len(lv)
            own = g.faces[np.all((g.faces >= start) & (g.faces < stop), axis=1)] - start
            start = stop
            lv, ln, own, _ = _lighter(lv, ln, own, keep)
            meshes.append({"name": f"{name}.{k}", "kind": "rigid", "node": attach.index(a),
                           "material": preview_material(MATERIALS[g.material]),
                           "position": blob.add(lv, np.float32), "normal": blob.add(ln, np.float32),
                           "index": blob.add(own, np.uint32)})
    body = next(iter(parts.skinned.values())).body if parts.skinned else None
    for name, g in parts.skinned.items():
        v, n, f, source = _lighter(g.body.rest_vertices[g.vertex_ids], g.body.rest_normals[g.vertex_ids],
                                   g.faces, keep)
        ids = g.vertex_ids[source]
        meshes.append(_skinned(blob, name, preview_material(g.bsdf), v, n, f, g.body.bones[ids] + len(attach),
                               g.body.weights[ids]))
    nodes = NodeTable(attach, body)
    return {"nodes": nodes.names, "meshes": meshes}, blob.bytes(), nodes


def _skinned(blob: Blob, name, material, v, n, faces, index, weight) -> dict:
    return {"name": name, "kind": "skinned", "material": material, "position": blob.add(v, np.float32),
            "normal": blob.add(n, np.float32), "index": blob.add(faces, np.uint32),
            "skinIndex": blob.add(index, np.uint16), "skinWeight": blob.add(weight, np.float32)}


def manifest_json(manifest: dict) -> bytes:
    return json.dumps(manifest, separators=(",", ":")).encode()
