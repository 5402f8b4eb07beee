"""The song's scene as the export formats see it, gathered once from the renderer's own builders: meshes
by material, a node tree (static meshes, the skeleton's joints, the kit's moving parts, cameras,
lights), the skin of the human drummer and an animation track per moving node.

    times = sample_times(frame_times(duration_s, fps), event_times)
    scene = gather(plan, song.motion(times), fps, duration_s)   # ExportScene: what gltf.py, usd.py write

Conventions are the Motion's: metres, right-handed, +Y up, the drummer faces -Z. Node matrices are
local (relative to the parent node); tracks hold local translations (N, 3) and unit quaternions (N, 4,
x y z w) at ``ExportScene.times``: every frame at ``fps`` plus every played event's own time.

What differs from our render:
- the human is skinned with dual quaternions over skin bones here; the formats blend linearly, so the
  skin bones (a joint with a share of its twist) are exported as joints of their own, animated, and the
  skin is blended linearly between them (a bent elbow or shoulder is a little thinner);
- materials are metallic-roughness with at most a base colour texture (pbr.py); the light cues of a
  config are not exported;
- area lights become spot lights with a 90° cone (``extras`` keep their size and radiance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from mvrender.animation.kit import BEATER_LENGTH, BEATER_RADIUS
from mvrender.animation.motion import Motion
from mvrender.export.pbr import PBR, pbr_of
from mvrender.scene.builder import SceneParts, collect_parts
from mvrender.scene.human import HumanBody
from mvrender.scene.materials import MATERIALS
from mvrender.scene.stage import Stage, load_stage, look_at_matrix

WATTS_TO_LUMENS = 683.0     # KHR_lights_punctual intensities are photometric (cd); ours are W/sr
SAME_TIME_S = 2e-4          # a frame this close to an event gives its key to the event (float32 times
                            # stay strictly increasing for an hour of song)
GL_FROM_MITSUBA_CAMERA = np.diag([-1.0, 1.0, -1.0, 1.0])   # Mitsuba's camera looks down +Z, glTF's -Z


@dataclass
class Primitive:
    """One material's triangles: positions and normals (V, 3) float32 metres in the node's frame, faces
    (F, 3) uint32; a skinned one has ``joints`` (V, 4) indices into its skin's joints and ``weights``
    (V, 4) float32 summing to 1; ``uv`` (V, 2) float32 texture coordinates (Mitsuba's, which are
    glTF's: (0, 0) at the image's top left) where the material has a texture."""

    material: str
    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    joints: np.ndarray | None = None
    weights: np.ndarray | None = None
    uv: np.ndarray | None = None


@dataclass
class Mesh:
    name: str
    primitives: list[Primitive]


@dataclass
class Node:
    """A node of the tree: ``matrix`` (4, 4) local rest transform; ``parent`` index or None (a root)."""

    name: str
    parent: int | None
    matrix: np.ndarray
    mesh: int | None = None
    camera: int | None = None
    light: int | None = None
    skin: int | None = None
    extras: dict = field(default_factory=dict)


@dataclass
class Track:
    """A node's animation: local translations (N, 3) and rotations (N, 4) x y z w at ``times`` (N,) s."""

    node: int
    times: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray


@dataclass
class Skin:
    """The human's skin: ``joints`` node indices (B,): every node of its skeleton (our joints and the skin
    bones), parents first; ``inverse_bind`` (B, 4, 4) world⁻¹ of each at the bind pose (the mesh's
    vertices are given in that pose, world frame); ``root`` the skeleton's root;
    ``bind_world``: {node: (4, 4) world transform in the bind pose} for every node of the skeleton (the
    joints and the skin bones)."""

    name: str
    joints: list[int]
    inverse_bind: np.ndarray
    root: int
    bind_world: dict[int, np.ndarray] = field(default_factory=dict)


@dataclass
class Camera:
    """A perspective camera: ``yfov`` radians vertical, ``aspect`` width / height, clip planes metres;
    ``extras``: the shot it films (rig, start and end seconds)."""

    name: str
    yfov: float
    aspect: float
    znear: float = 0.05
    zfar: float = 200.0
    extras: dict = field(default_factory=dict)


@dataclass
class Light:
    """A spot light (KHR_lights_punctual): ``color`` (3,) linear in 0..1, ``intensity`` candela on its
    axis, cone angles radians; it shines down its node's -Z."""

    name: str
    color: tuple[float, float, float]
    intensity: float
    inner_cone: float
    outer_cone: float
    extras: dict = field(default_factory=dict)


@dataclass
class ExportScene:
    fps: float
    duration_s: float
    frame_count: int
    times: np.ndarray                  # (N,) s: the frames and the events, sorted
    events: np.ndarray                 # the played events (EVENT_DTYPE)
    nodes: list[Node] = field(default_factory=list)
    meshes: list[Mesh] = field(default_factory=list)
    materials: dict[str, PBR] = field(default_factory=dict)
    tracks: list[Track] = field(default_factory=list)
    skins: list[Skin] = field(default_factory=list)
    cameras: list[Camera] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    extras: dict = field(default_factory=dict)

    def add_node(self, node: Node) -> int:
        self.nodes.append(node)
        return len(self.nodes) - 1

    def node_index(self, name: str) -> int:
        return next(i for i, n in enumerate(self.nodes) if n.name == name)


def sample_times(frame_times: np.ndarray, event_times: np.ndarray) -> np.ndarray:
    """(N,) sorted key times: every frame time, and every event time (a frame within SAME_TIME_S of an
    event gives its key to the event)."""
    ev = np.unique(np.asarray(event_times, dtype=np.float64))
    ft = np.asarray(frame_times, dtype=np.float64)
    if len(ev):
        j = np.clip(np.searchsorted(ev, ft), 1, len(ev)) - 1
        near = np.minimum(np.abs(ft - ev[j]), np.abs(ft - ev[np.minimum(j + 1, len(ev) - 1)]))
        ft = ft[near >= SAME_TIME_S]
    return np.unique(np.concatenate([ft, ev]))


def trs(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translations (N, 3) and unit quaternions (N, 4, x y z w) of rigid transforms (N, 4, 4), the
    quaternions' signs chosen so neighbours lie in one hemisphere (a linear blend between keys takes
    the short way)."""
    m = np.asarray(matrices, dtype=np.float64)
    q = Rotation.from_matrix(m[:, :3, :3]).as_quat()
    flip = np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0, -1.0, 1.0)
    q[1:] *= np.cumprod(flip)[:, None]          # sign_i = sign_(i-1) · sign(q_i · q_(i-1))
    return m[:, :3, 3].copy(), q


def matrix_of(translation: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    """(4, 4) from a translation (3,) and a quaternion (4,) x y z w."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    m[:3, 3] = translation
    return m


# ---------------------------------------------------------------------------------------------------
# gathering
# ---------------------------------------------------------------------------------------------------
def gather(plan, motion: Motion, fps: float, duration_s: float) -> ExportScene:
    """The ExportScene of a song's ScenePlan (scene.view: kit, skeleton, config, events, body, looks)
    and its ``motion`` sampled at ``sample_times`` of ``duration_s`` s at ``fps`` frames a second."""
    from mvrender.animation.perform import frame_times

    cfg = plan.cfg
    out = ExportScene(fps=float(fps), duration_s=float(duration_s),
                      frame_count=len(frame_times(duration_s, fps)),
                      times=np.asarray(motion.frame_times, dtype=np.float64), events=motion.events)
    stage = load_stage(cfg.stage)
    parts = collect_parts(plan.kit, plan.skeleton, stage, cfg.render.detail, body=plan.body.model,
                          looks=plan.looks)
    _static_meshes(out, parts)
    joint_nodes = _skeleton(out, plan.skeleton, motion)
    _parts(out, parts, motion, joint_nodes)
    _sites(out, plan)
    if parts.skinned:
        _human(out, parts, plan.skeleton, motion, joint_nodes)
    _cameras(out, plan, motion)
    _lights(out, stage)
    out.extras = {"fps": out.fps, "duration_s": out.duration_s, "frame_count": out.frame_count,
                  "kit": plan.kit.name, "body": plan.body.model, "stage": stage.name,
                  "environment": float(stage.environment),
                  "events": [{"time_s": float(e["time_s"]), "type": str(e["type"]), "limb": str(e["limb"]),
                              "velocity": float(e["velocity"])} for e in motion.events]}
    return out


def _material(out: ExportScene, name: str, bsdf: dict | None = None) -> str:
    if name not in out.materials:
        out.materials[name] = pbr_of(bsdf if bsdf is not None else MATERIALS[name])
    return name


def _static_meshes(out: ExportScene, parts: SceneParts) -> None:
    """One node per static mesh (one per material: the kit's stands and shells, the stage), world."""
    for name, (v, n, f) in parts.static.items():
        mat = _material(out, parts.static_material[name])
        out.meshes.append(Mesh(name, [Primitive(mat, v, n, f, uv=parts.static_uv.get(name))]))
        out.add_node(Node(name, None, np.eye(4), mesh=len(out.meshes) - 1))


def _skeleton(out: ExportScene, skeleton, motion: Motion) -> dict[str, int]:
    """A node per joint, parented as the skeleton, with its local track; {joint name: node index}."""
    names = list(motion.joint_names)
    world = motion.joint_world.astype(np.float64)
    nodes: dict[str, int] = {}
    for j, joint in enumerate(skeleton.joints):
        k = names.index(joint.name)
        if joint.parent is None:
            local = world[:, k]
        else:
            local = np.linalg.inv(world[:, names.index(joint.parent)]) @ world[:, k]
        parent = nodes[joint.parent] if joint.parent is not None else None
        nodes[joint.name] = _animated(out, joint.name, parent, local, {"kind": "joint"})
    return nodes


def _animated(out: ExportScene, name: str, parent: int | None, local: np.ndarray, extras: dict) -> int:
    """A node whose local transform follows ``local`` (N, 4, 4) at ``out.times``; its rest is the first."""
    t, q = trs(local)
    node = out.add_node(Node(name, parent, matrix_of(t[0], q[0]), extras=extras))
    out.tracks.append(Track(node, out.times, t, q))
    return node


def _parts(out: ExportScene, parts: SceneParts, motion: Motion, joint_nodes: dict[str, int]) -> None:
    """Every moving kit part (cymbals, pedals, beaters, hi-hat top, sticks) as an animated root node
    carrying its meshes; the mannequin's pieces as meshes on their joints' nodes."""
    pieces: dict[str, list[Primitive]] = {}
    for g in parts.moving.values():
        mat = _material(out, g.material)
        start = 0
        for attach, lv, ln in zip(g.attach, g.local_vertices, g.local_normals):
            stop = start + len(lv)
            faces = g.faces[np.all((g.faces >= start) & (g.faces < stop), axis=1)] - start
            uv = g.uv[start:stop] if g.uv is not None else None
            pieces.setdefault(attach, []).append(Primitive(mat, lv.astype(np.float32), ln.astype(np.float32),
                                                           faces.astype(np.uint32), uv=uv))
            start = stop
    names = [str(n) for n in motion.part_names]
    for k, name in enumerate(names):
        node = _animated(out, name, None, motion.part_world[:, k].astype(np.float64), {"kind": "part"})
        if f"part:{name}" in pieces:
            out.meshes.append(Mesh(name, pieces.pop(f"part:{name}")))
            out.nodes[node].mesh = len(out.meshes) - 1
    for attach, prims in pieces.items():
        kind, target = attach.split(":", 1)
        if kind != "joint" or target not in joint_nodes:
            raise KeyError(f"a mesh is attached to {attach!r}, which the motion does not move")
        out.meshes.append(Mesh(f"body.{target}", prims))
        node = joint_nodes[target]
        if out.nodes[node].mesh is None:
            out.nodes[node].mesh = len(out.meshes) - 1
        else:   # a second mesh on one joint: a child node at its origin
            out.add_node(Node(f"body.{target}", node, np.eye(4), mesh=len(out.meshes) - 1))


def _sites(out: ExportScene, plan) -> None:
    """Empty nodes on the sticks and beaters at the Motion's sites: ``site.stick_tip.<side>`` at the tip
    (the stick's frame), ``site.beater.<side>`` at the beater head's centre: the site (the face) is
    BEATER_RADIUS from it towards -Z in the world (``extras.site_shift``)."""
    tip = plan.skeleton.proportions.stick_tip
    for side in ("L", "R"):
        stick = out.node_index(f"stick.{side}")
        out.add_node(Node(f"site.stick_tip.{side}", stick, matrix_of((0.0, -tip, 0.0), (0, 0, 0, 1.0)),
                          extras={"kind": "site", "site": f"stick_tip.{side}"}))
    for name, pedal in plan.kit.spec.pedals.items():
        if not any(n.name == f"beater.{name}" for n in out.nodes):
            continue
        side = "R" if pedal.foot == "RF" else "L"
        out.add_node(Node(f"site.beater.{side}", out.node_index(f"beater.{name}"),
                          matrix_of((0.0, BEATER_LENGTH, 0.0), (0, 0, 0, 1.0)),
                          extras={"kind": "site", "site": f"beater.{side}",
                                  "site_shift": [0.0, 0.0, -BEATER_RADIUS]}))


def _human(out: ExportScene, parts: SceneParts, skeleton, motion: Motion, joint_nodes: dict[str, int]):
    """The human drummer: one skinned mesh (a primitive per region) over the skin bones as joints; a skin
    bone that takes only a share of its joint's twist is a child node of that joint, turned back about
    the bone by the rest of the twist in every frame."""
    groups = list(parts.skinned.values())
    body: HumanBody = groups[0].body
    names = list(motion.joint_names)
    order = [names.index(n) for n in body.skeleton.names]
    world = motion.joint_world[:, order].astype(np.float64)
    bones = np.stack([_bone_worlds(body, w) for w in world])            # (N, B, 4, 4)
    joints = []
    for b, (j, share) in enumerate(zip(body.bone_joint, body.bone_twist)):
        joint = body.skeleton.names[j]
        if share == 1.0:
            joints.append(joint_nodes[joint])
            continue
        local = np.linalg.inv(world[:, j]) @ bones[:, b]
        joints.append(_animated(out, f"{joint}~twist{share:.2f}", joint_nodes[joint], local,
                                {"kind": "skin bone", "joint": joint, "twist_share": float(share)}))
    bind = {joint_nodes[n]: body.bind_world[j] for j, n in enumerate(body.skeleton.names)}
    bind.update({node: np.linalg.inv(m) for node, m in zip(joints, body.bind_inverse)})
    # every node of the skeleton is a joint of the skin (those no vertex follows too), each with its bind
    # pose: an importer then rebuilds the whole rest pose from the bind matrices alone
    nodes = sorted(bind)
    index = np.array([nodes.index(n) for n in joints], dtype=np.uint16)     # skin bone → skin joint
    prims = []
    for g in groups:
        mat = _material(out, g.name, g.bsdf)
        ids = g.vertex_ids
        prims.append(Primitive(mat, body.rest_vertices[ids], body.rest_normals[ids], g.faces,
                               index[body.bones[ids]], body.weights[ids].astype(np.float32)))
    out.meshes.append(Mesh("human", prims))
    out.skins.append(Skin("human", nodes, np.stack([np.linalg.inv(bind[n]) for n in nodes]),
                          joint_nodes[skeleton.joints[0].name], bind))
    out.add_node(Node("human", None, np.eye(4), mesh=len(out.meshes) - 1, skin=len(out.skins) - 1))


def _bone_worlds(body: HumanBody, joint_world: np.ndarray) -> np.ndarray:
    from mvrender.scene.human import bone_worlds

    return bone_worlds(joint_world, body.parents, body.bone_joint, body.bone_twist)


def _cameras(out: ExportScene, plan, motion: Motion) -> None:
    """The config's camera: one animated camera per shot of the director (``camera.rig = "auto"``), or
    one for the config's own rig. Each is keyed over its shot only and holds still outside it."""
    from mvrender.scene.view import Staging

    staging = Staging(plan)
    track = staging.camera(out.times, out.times, motion)
    r = plan.cfg.render
    aspect = r.width / r.height
    if staging.shots is None:
        shots = [(plan.cfg.camera.rig, 0.0, math.inf)]
    else:
        shots = [(s.rig, s.start_s, s.end_s) for s in staging.shots if s.start_s < out.duration_s]
    for i, (rig, start, end) in enumerate(shots):
        inside = np.flatnonzero((out.times >= start - 1e-9) & (out.times < end))
        if len(inside) == 0:
            continue
        xfov = float(np.radians(track.fov[inside[0]]))
        yfov = 2.0 * math.atan(math.tan(xfov / 2.0) / aspect)
        name = f"camera.{i:02d}.{rig}" if staging.shots is not None else f"camera.{rig}"
        out.cameras.append(Camera(name, yfov, aspect, extras={
            "rig": rig, "start_s": float(start), "end_s": float(min(end, out.duration_s)),
            "focus_distance": float(track.focus_distance[inside[0]])}))
        gl = track.to_world[inside] @ GL_FROM_MITSUBA_CAMERA
        t, q = trs(gl)
        node = out.add_node(Node(name, None, matrix_of(t[0], q[0]), camera=len(out.cameras) - 1,
                                 extras={"kind": "camera", **out.cameras[-1].extras}))
        out.tracks.append(Track(node, out.times[inside], t, q))


def _lights(out: ExportScene, stage: Stage) -> None:
    """The stage's lights: spots as spots; area lights as spots with a 90° cone whose axis intensity is
    the panel's (radiance × area); each light's node looks down -Z at its target."""
    for a in stage.lights:
        area = a.size[0] * a.size[1]
        rgb = np.asarray(a.colour) * a.radiance * area
        radiance = (np.asarray(a.colour) * a.radiance).tolist()
        _light(out, f"light.{a.name}", a.position, a.target, rgb, 0.0, math.pi / 2,
               {"kind": "area", "size": list(a.size), "radiance": radiance})
    for s in stage.spots:
        rgb = np.asarray(s.colour) * s.intensity
        cone = math.radians(s.cone)
        _light(out, f"spot.{s.name}", s.position, s.target, rgb, 0.7 * cone, cone,
               {"kind": "spot", "intensity_w_sr": rgb.tolist()})


def _light(out: ExportScene, name: str, position, target, rgb: np.ndarray, inner: float, outer: float,
           extras: dict) -> None:
    peak = float(rgb.max()) if rgb.max() > 0 else 1.0
    colour = tuple(float(c) for c in rgb / peak)
    out.lights.append(Light(name, colour, peak * WATTS_TO_LUMENS, inner, outer, extras))
    m = look_at_matrix(position, target) @ GL_FROM_MITSUBA_CAMERA
    out.add_node(Node(name, None, m, light=len(out.lights) - 1, extras={"kind": "light", **extras}))
