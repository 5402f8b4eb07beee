"""The human drummer: the MakeHuman body of ``bodies/human.npz`` (made by tools/extract_human.py) skinned
to the skeleton at every sub-frame.

The asset holds the body in a bind pose of our skeleton (``bind_angles``) at the reference proportions,
with a few influences per vertex over *skin bones*: each is one joint of ours with the share of that
joint's twist (about its bone) it follows, so an upper arm or forearm twists progressively along its
length instead of collapsing at the joint. ``HumanBody`` fits the asset to one skeleton (its proportions
and grips, shoes added) once; ``HumanBody.pose`` gives the posed vertices and normals of a frame with
``skin``, dual quaternion blend skinning in numpy (vectorised over the vertices).

Regions of the mesh (skin, shirt, trousers, shoes, hair, eyes) become one skinned Mitsuba mesh each,
coloured from the profile's looks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.skeleton import GRIP_ANGLES, Proportions, Skeleton
from mvrender.resources import data_dir
from mvrender.scene.materials import material

ASSET = "human.npz"
REGION_MATERIAL = {"skin": "skin", "shirt": "cloth.shirt", "trousers": "cloth.trousers", "shoes": "shoe",
                   "hair": "hair", "eyes": "eye.white", "irises": "eye.iris"}
LOOK_OF_REGION = {"skin": "skin", "shirt": "shirt", "trousers": "trousers", "shoes": "shoes", "hair": "hair"}


@cache
def load_asset() -> dict[str, np.ndarray]:
    """The arrays of ``bodies/human.npz`` (read once per process; treat them as read-only)."""
    with np.load(data_dir("bodies") / ASSET, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# ------------------------------------------------------------------------------------------------------
# skinning
# ------------------------------------------------------------------------------------------------------
def skin(vertices: np.ndarray, normals: np.ndarray, bones: np.ndarray, weights: np.ndarray,
         transforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dual quaternion blend skinning: each vertex moved by the weighted blend of its bones' rigid
    transforms as unit dual quaternions (a linear blend of matrices would pinch a bent shoulder or elbow).

    vertices, normals : (V, 3) in the bind pose
    bones, weights    : (V, K) skin bone indices and weights (each row sums to 1)
    transforms        : (B, 4, 4) rigid, per skin bone: its world transform now times its bind one's inverse
    returns           : posed vertices (V, 3) and unit normals (V, 3), float32
    """
    dq = dual_quaternions(transforms).astype(np.float32)[bones]                  # (V, K, 8)
    same_side = np.einsum("vki,vi->vk", dq[..., :4], dq[:, 0, :4]) >= 0.0         # q and -q: one rotation
    b = np.einsum("vk,vki->vi", np.where(same_side, weights, -weights).astype(np.float32), dq)
    b /= np.linalg.norm(b[:, :4], axis=1, keepdims=True)
    R = quaternion_matrices(b[:, :4])
    w, v, we, ve = b[:, :1], b[:, 1:4], b[:, 4:5], b[:, 5:8]
    t = 2.0 * (w * ve - we * v + np.cross(v, ve))
    posed = np.einsum("vij,vj->vi", R, vertices) + t
    return posed.astype(np.float32, copy=False), np.einsum("vij,vj->vi", R, normals).astype(np.float32)


def dual_quaternions(T: np.ndarray) -> np.ndarray:
    """(B, 8) unit dual quaternions (w, x, y, z real; w, x, y, z dual) of rigid transforms (B, 4, 4)."""
    R, t = np.asarray(T, dtype=np.float64)[:, :3, :3], np.asarray(T, dtype=np.float64)[:, :3, 3]
    d = np.stack([R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2], R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    q = np.empty((len(R), 4))
    for i, k in enumerate(d.argmax(axis=1)):   # the largest of w, x, y, z first: no division by ~0
        m = R[i]
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + d[i, 0])
            q[i] = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
        else:
            a, b, c = (k - 1, k % 3, (k + 1) % 3)
            s = 2.0 * np.sqrt(1.0 + m[a, a] - m[b, b] - m[c, c])
            q[i, 0] = (m[c, b] - m[b, c]) / s
            q[i, 1 + a], q[i, 1 + b], q[i, 1 + c] = 0.25 * s, (m[a, b] + m[b, a]) / s, (m[a, c] + m[c, a]) / s
    w, v = q[:, :1], q[:, 1:]
    dual = 0.5 * np.concatenate([-np.sum(t * v, axis=1, keepdims=True), t * w + np.cross(t, v)], axis=1)
    return np.concatenate([q, dual], axis=1)


def quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations of unit quaternions (N, 4) (w, x, y, z)."""
    w, x, y, z = q.T
    m = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)
    return m.reshape(-1, 3, 3)


def twist_angles(joint_world: np.ndarray, parents: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """The twist ry (radians) of ``joints`` (N,): the last Euler angle of each joint's rotation relative to
    its parent (``Rx(rx) @ Rz(rz) @ Ry(ry)``), from world transforms (..., J, 4, 4). A root has none."""
    out = np.zeros(joint_world.shape[:-3] + (len(joints),))
    for k, j in enumerate(joints):
        p = parents[j]
        if p < 0:
            continue
        local = np.swapaxes(joint_world[..., p, :3, :3], -1, -2) @ joint_world[..., j, :3, :3]
        out[..., k] = np.arctan2(local[..., 0, 2], local[..., 0, 0])
    return out


def bone_worlds(joint_world: np.ndarray, parents: np.ndarray, bone_joint: np.ndarray,
                bone_twist: np.ndarray) -> np.ndarray:
    """(B, 4, 4) world transforms of the skin bones from the joints' (J, 4, 4): a bone with twist share f
    is its joint turned back about its bone by (1 - f) of the joint's twist."""
    out = joint_world[bone_joint].astype(np.float64)
    partial = np.flatnonzero(bone_twist < 1.0)
    if len(partial):
        ry = twist_angles(joint_world, parents, bone_joint[partial]) * (1.0 - bone_twist[partial])
        c, s = np.cos(-ry), np.sin(-ry)
        undo = np.zeros((len(partial), 3, 3))
        undo[:, 0, 0], undo[:, 0, 2], undo[:, 1, 1], undo[:, 2, 0], undo[:, 2, 2] = c, s, 1.0, -s, c
        out[partial, :3, :3] = out[partial, :3, :3] @ undo
    return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3); vertices with the same ``weld`` id (copies of one vertex
    on a seam between regions) share theirs."""
    f = faces.astype(np.int64)
    fn = np.cross(vertices[f[:, 1]] - vertices[f[:, 0]], vertices[f[:, 2]] - vertices[f[:, 0]])
    ids = np.arange(len(vertices)) if weld is None else weld.astype(np.int64)
    n = np.zeros((int(ids.max()) + 1, 3))
    for k in range(3):
        for c in range(3):
            n[:, c] += np.bincount(ids[f[:, k]], fn[:, c], minlength=len(n))
    n = n[ids]
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


# ------------------------------------------------------------------------------------------------------
# the body of one skeleton
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Region:
    """One region of the body: a Mitsuba mesh of its own."""

    name: str
    vertex_ids: np.ndarray     # (N,) into the body's vertices
    faces: np.ndarray          # (F, 3) uint32 into vertex_ids


class HumanBody:
    """The asset fitted to ``skeleton``: its proportions (from the reference ones the asset was made
    for) and shoes; ``pose`` skins it at a frame."""

    def __init__(self, skeleton: Skeleton, detail: float = 1.0):
        a = load_asset()
        self.skeleton = skeleton
        names = skeleton.names
        missing = sorted(set(str(j) for j in a["joint_names"]) - set(names))
        if missing:
            raise KeyError(f"{ASSET}: joints {', '.join(missing)} are not in the skeleton")
        self.parents = skeleton.parents
        self.bone_joint = np.array([names.index(str(j)) for j in a["bone_joint"]])
        self.bone_twist = a["bone_twist"].astype(np.float64)
        angles = np.zeros((len(names), 3))
        for j, row in zip(a["joint_names"], a["bind_angles"]):
            angles[names.index(str(j))] = row
        self.bind_angles = angles
        offsets = skeleton.offsets.copy()
        offsets[self.parents < 0] = 0.0                 # the asset is relative to the pelvis
        self.bind_world = forward_kinematics(self.parents, offsets, angles[None])[0]
        bones = a["influence_bone"].astype(np.int64)
        weights = a["influence_weight"].astype(np.float64)
        weights /= weights.sum(axis=1, keepdims=True)
        vertices = a["vertices"].astype(np.float64)
        for side in ("L", "R"):
            if grip_style(skeleton, side) == "traditional":
                vertices[a[f"traditional_ids_{side}"]] = a[f"traditional_vertices_{side}"]
        reference = Proportions(**{str(k): float(v) for k, v in zip(a["proportion_names"], a["proportions"])})
        if reference != _body_only(skeleton.proportions, a["proportion_names"]):
            vertices = _refit(vertices, bones, weights, self, reference)
        faces = a["faces"].astype(np.int64)
        region_names = [str(r) for r in a["region_names"]]
        region = a["region"].astype(np.int64)
        weld = a["weld"].astype(np.int64)
        vertices, faces, bones, weights, region, weld, region_names = _with_shoes(
            self, vertices, faces, bones, weights, region, weld, region_names, detail)
        self.rest_vertices = vertices.astype(np.float32)
        self.rest_normals = vertex_normals(vertices, faces, weld).astype(np.float32)
        self.faces, self.bones, self.weights = faces, bones, weights.astype(np.float32)
        self.bind_inverse = np.linalg.inv(bone_worlds(self.bind_world, self.parents, self.bone_joint,
                                                      self.bone_twist))
        self.regions = []
        for r, name in enumerate(region_names):
            ids = np.flatnonzero(region == r)
            if len(ids) == 0:
                continue
            local = np.full(len(vertices), -1)
            local[ids] = np.arange(len(ids))
            own = faces[np.all(region[faces] == r, axis=1)]
            self.regions.append(Region(name, ids, local[own].astype(np.uint32)))

    def transforms(self, joint_world: np.ndarray) -> np.ndarray:
        """(B, 4, 4) skinning transforms of the skin bones at joint transforms (J, 4, 4)."""
        return bone_worlds(np.asarray(joint_world, dtype=np.float64), self.parents, self.bone_joint,
                           self.bone_twist) @ self.bind_inverse

    def pose(self, joint_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posed vertices (V, 3) and normals (V, 3), float32 world, at joint transforms (J, 4, 4)."""
        return skin(self.rest_vertices, self.rest_normals, self.bones, self.weights,
                    self.transforms(joint_world))

    def joint_vertices(self, joint: str, share: float = 0.5) -> np.ndarray:
        """(N, 3) float64 metres: the rest vertices that ``joint`` moves with more than ``share`` of their
        weight (the head's: hair included), in that joint's own frame."""
        j = self.skeleton.index(joint)
        weight = np.sum(self.weights * (self.bone_joint[self.bones] == j), axis=1)
        inverse = np.linalg.inv(self.bind_world[j])
        return self.rest_vertices[weight > share].astype(np.float64) @ inverse[:3, :3].T + inverse[:3, 3]


def grip_style(skeleton: Skeleton, side: str) -> str:
    """The grip ("matched", "traditional") of hand ``side``, read from its grip joint's fixed angles."""
    fixed = tuple(lo for lo, _ in skeleton.joints[skeleton.index(f"grip.{side}")].limits)
    for name, (rx, rz, ry) in GRIP_ANGLES.items():
        if np.allclose(fixed, (rx, rz if side == "L" else -rz, ry)):
            return name
    raise KeyError(f"grip.{side}: fixed angles {fixed} are no known grip ({', '.join(GRIP_ANGLES)})")


def _body_only(p: Proportions, names) -> Proportions:
    """``p`` with only the body lengths the asset records (the stick's own lengths left at their default)."""
    return Proportions(**{str(k): getattr(p, str(k)) for k in names})


def _refit(vertices, bones, weights, body: HumanBody, reference: Proportions) -> np.ndarray:
    """The asset's vertices moved from the reference skeleton onto ``body``'s: each joint's region moved
    with the joint, stretched along its bone by the ratio of the lengths, scaled across it by the height's."""
    sk = body.skeleton
    from mvrender.animation.skeleton import build_skeleton

    ref = build_skeleton((0.0, 0.0, 0.0), reference)
    ref_world = forward_kinematics(ref.parents, ref.offsets, body.bind_angles[None])[0]
    k = sk.proportions.pelvis_to_chest / reference.pelvis_to_chest
    child = {}
    for i, j in enumerate(sk.joints):
        if j.parent is not None and sk.index(j.parent) not in child:
            child[sk.index(j.parent)] = i
    A = np.zeros((len(sk.names), 4, 4))
    for i in range(len(sk.names)):
        S = k * np.eye(3)
        if i in child:
            bone_ref = ref_world[child[i], :3, 3] - ref_world[i, :3, 3]
            bone_new = body.bind_world[child[i], :3, 3] - body.bind_world[i, :3, 3]
            u = bone_ref / np.linalg.norm(bone_ref)
            S += (np.linalg.norm(bone_new) / np.linalg.norm(bone_ref) - k) * np.outer(u, u)
        A[i, :3, :3] = S
        A[i, :3, 3] = body.bind_world[i, :3, 3] - S @ ref_world[i, :3, 3]
        A[i, 3, 3] = 1.0
    joint = body.bone_joint[bones]                                   # (V, K) joints of the influences
    M = np.einsum("vk,vkij->vij", weights, A[joint])
    return np.einsum("vij,vj->vi", M[:, :3, :3], vertices) + M[:, :3, 3]


def _with_shoes(body: HumanBody, vertices, faces, bones, weights, region, weld, region_names, detail):
    """The arrays with a shoe on each foot: the mannequin's shoes, following the ankles."""
    from mvrender.scene.body_meshes import shoe_mesh

    names = body.skeleton.names
    if "shoes" not in region_names:
        region_names = region_names + ["shoes"]
    r = region_names.index("shoes")
    for side in ("L", "R"):
        ankle = names.index(f"ankle.{side}")
        b = int(np.flatnonzero((body.bone_joint == ankle) & (body.bone_twist == 1.0))[0])
        mesh = shoe_mesh(body.skeleton, side, detail)
        v = mesh.vertices @ body.bind_world[ankle, :3, :3].T + body.bind_world[ankle, :3, 3]
        faces = np.concatenate([faces, mesh.faces + len(vertices)])
        weld = np.concatenate([weld, np.arange(len(v)) + weld.max() + 1])
        vertices = np.concatenate([vertices, v])
        k = bones.shape[1]
        bones = np.concatenate([bones, np.full((len(v), k), b)])
        weights = np.concatenate([weights, np.tile(np.eye(1, k), (len(v), 1))])
        region = np.concatenate([region, np.full(len(v), r)])
    return vertices, faces, bones, weights, region, weld, region_names


# ------------------------------------------------------------------------------------------------------
# looks
# ------------------------------------------------------------------------------------------------------
def srgb_to_linear(rgb) -> list[float]:
    c = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).tolist()


def region_bsdf(region: str, colour: list[float] | None) -> dict:
    """The BSDF dict of a region: its library material, its colours scaled to the look's ``colour``
    (linear RGB; None keeps the library's) lobe by lobe, so a blend keeps its lobes' relation."""
    bsdf = material(REGION_MATERIAL[region])
    if colour is None:
        return bsdf
    slots = list(_colour_slots(bsdf))
    base = np.asarray(slots[0]["value"], dtype=np.float64)
    for slot in slots:
        ratio = np.asarray(slot["value"], dtype=np.float64) / np.maximum(base, 1e-6)
        slot["value"] = np.clip(np.asarray(colour) * ratio, 0.0, 0.95).tolist()
    return bsdf


def _colour_slots(d: dict):
    for key, value in d.items():
        if key in ("reflectance", "diffuse_reflectance") and isinstance(value, dict) \
                and value.get("type") == "rgb":
            yield value
        elif isinstance(value, dict):
            yield from _colour_slots(value)


def looks_colours(looks) -> dict[str, list[float] | None]:
    """{region: linear RGB or None} from a profile's looks (sRGB triples in 0..1)."""
    out: dict[str, list[float] | None] = {}
    for region, field in LOOK_OF_REGION.items():
        value = getattr(looks, field, None) if looks is not None else None
        out[region] = None if value is None else srgb_to_linear(value)
    return out

# ------------------------------------------------------------------------------------------------------
# the scene's skinned meshes
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SkinnedGroup:
    """One Mitsuba mesh of the human: a region of a skinned body, posed with the whole body per frame."""

    name: str
    bsdf: dict                 # the Mitsuba BSDF dict (the region's material in the look's colour)
    body: HumanBody
    vertex_ids: np.ndarray     # (N,) into the body's vertices
    faces: np.ndarray          # (F, 3) uint32 into vertex_ids


def human_groups(skeleton: Skeleton, looks=None, detail: float = 1.0) -> list[SkinnedGroup]:
    """The human drummer's meshes for ``skeleton``, one per region, coloured from ``looks`` (a profile's
    looks: sRGB colours of skin, shirt, trousers, shoes and hair; None: the library's)."""
    body = HumanBody(skeleton, detail)
    colours = looks_colours(looks)
    return [SkinnedGroup(f"human_{r.name}", region_bsdf(r.name, colours.get(r.name)), body, r.vertex_ids,
                         r.faces) for r in body.regions]
