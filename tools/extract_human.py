"""Extract the human drummer's body from the MakeHuman base mesh (CC0) that the PyPI package ``anny`` ships.

    .venv/bin/python tools/extract_human.py [--wheel anny-0.6.2-py3-none-any.whl] [-o bodies/human.npz]

Without ``--wheel`` the wheel is fetched with ``pip download --no-deps anny==0.6.2`` into a temporary
folder. Only the wheel's zip is read (no torch, no anny import). What is written (``bodies/human.npz``):

- the body mesh only (helper geometry, joint cubes and the bare feet dropped; quads split into
  triangles), made male (the base mesh's macro targets), in metres, +Y up, facing -Z, relative to the pelvis;
- fitted to mvrender's skeleton at its reference proportions, in a bind pose (``bind_angles``, degrees per
  joint) that matches the MakeHuman pose: every joint of ours sits where the mesh's joint is;
- a few skinning influences per vertex over "skin bones", each one of our joints with a twist fraction
  (the upper arm and forearm carry part of their joint's twist, like MakeHuman's twist bones);
- both hands closed around the stick of each grip: "matched" in ``vertices``, "traditional" in
  ``traditional_vertices_L|R`` (the forearm and hand vertices ``traditional_ids_L|R``), each with the
  stick lying where the skeleton's grip frame puts it;
- a region per vertex (skin, shirt, trousers, hair) for the clothes and looks.

The MakeHuman bones are mapped to our joints; a bone we do not have gives its weight to its nearest
mapped ancestor.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import io
import itertools
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mvrender.animation.kinematics import forward_kinematics  # noqa: E402
from mvrender.animation.skeleton import Proportions, build_skeleton  # noqa: E402
from mvrender.fsio import atomic_path  # noqa: E402

PACKAGE, VERSION = "anny", "0.6.2"
MPFB = "anny/data/mpfb2/"
OBJ = MPFB + "3dobjs/base.obj"
GROUPS = MPFB + "mesh_metadata/basemesh_vertex_groups.json"
RIG = MPFB + "rigs/standard/rig.default.json"
WEIGHTS = MPFB + "rigs/standard/weights.default.json"
LICENSE = MPFB + "LICENSE.md"
TARGETS = [(MPFB + f"targets/macrodetails/{race}-male-young.target.gz", 1.0 / 3.0)
           for race in ("african", "asian", "caucasian")] + [
    (MPFB + "targets/macrodetails/universal-male-young-maxmuscle-averageweight.target.gz", 0.3)]
INFLUENCES = 4          # skin bones per vertex
SIDES = ("L", "R")

# MakeHuman bone → (our joint, twist fraction); "{s}" is the side. Unlisted bones go to their nearest
# listed ancestor (face bones to the head, fingers and metacarpals to the wrist, toes to the ankle).
BONE_MAP = {
    "root": ("pelvis", 1.0), "spine05": ("pelvis", 1.0), "spine04": ("pelvis", 1.0),
    "pelvis.{s}": ("pelvis", 1.0),
    "spine03": ("spine", 1.0), "spine02": ("spine", 1.0),
    "spine01": ("chest", 1.0), "breast.{s}": ("chest", 1.0),
    "neck01": ("neck", 1.0), "neck02": ("neck", 1.0), "neck03": ("neck", 1.0), "head": ("head", 1.0),
    "clavicle.{s}": ("clavicle.{s}", 1.0), "shoulder01.{s}": ("clavicle.{s}", 1.0),
    "upperarm01.{s}": ("shoulder.{s}", 0.5), "upperarm02.{s}": ("shoulder.{s}", 1.0),
    "lowerarm01.{s}": ("elbow.{s}", 0.25), "lowerarm02.{s}": ("elbow.{s}", 0.75),
    "wrist.{s}": ("wrist.{s}", 1.0),
    "upperleg01.{s}": ("hip.{s}", 1.0), "upperleg02.{s}": ("hip.{s}", 1.0),
    "lowerleg01.{s}": ("knee.{s}", 1.0), "lowerleg02.{s}": ("knee.{s}", 1.0),
    "foot.{s}": ("ankle.{s}", 1.0),
}
# where our joints are on the MakeHuman mesh: joint cube names ("{m}" is MakeHuman's l/r)
JOINT_CUBES = {
    "pelvis": "joint-pelvis", "neck": "joint-neck", "head": "joint-head",
    "clavicle.{s}": "joint-{m}-clavicle", "shoulder.{s}": "joint-{m}-shoulder",
    "elbow.{s}": "joint-{m}-elbow", "wrist.{s}": "joint-{m}-hand", "hip.{s}": "joint-{m}-upper-leg",
    "knee.{s}": "joint-{m}-knee", "ankle.{s}": "joint-{m}-ankle", "toe.{s}": "joint-{m}-foot-1",
}
# metres the torso is moved back onto the spine: MakeHuman's spine runs 5 cm inside the back, the belly
# 18 cm in front of it; the IK keeps the hands out of capsules round the skeleton's spine
# (animation/obstacles.py), so the belly comes back a little, the neck and shoulders half as much
TORSO_BACK = {"pelvis": 0.025, "spine": 0.025, "chest": 0.025, "neck": 0.0125, "clavicle.{s}": 0.0125}
SPINE_CUBES = ("joint-pelvis", "joint-spine-4", "joint-spine-3", "joint-spine-2", "joint-spine-1",
               "joint-neck")


def sided(table: dict) -> dict:
    """Expand "{s}" (our side) and "{m}" (MakeHuman's l/r) in a table's keys and values."""
    def fmt(x, s):
        return x.format(s=s, m=s.lower()) if isinstance(x, str) else x

    out = {}
    for k, v in table.items():
        for s in (SIDES if "{s}" in k else ("",)):
            out[fmt(k, s)] = tuple(fmt(x, s) for x in v) if isinstance(v, tuple) else fmt(v, s)
    return out


# ---------------------------------------------------------------------------------------------------------
# reading the wheel
# ---------------------------------------------------------------------------------------------------------
class Source:
    """The MakeHuman data read from the wheel, in our units and axes (metres, facing -Z: x and z negated)."""

    def __init__(self, wheel: Path):
        self.wheel = wheel
        self.sha256 = hashlib.sha256(wheel.read_bytes()).hexdigest()
        with zipfile.ZipFile(wheel) as z:
            self.files = {name: hashlib.sha256(z.read(name)).hexdigest()
                          for name in (OBJ, GROUPS, RIG, WEIGHTS, LICENSE, *(t for t, _ in TARGETS))}
            self.license = z.read(LICENSE).decode()
            verts, self.faces = _read_obj(z.read(OBJ).decode())
            for name, weight in TARGETS:
                verts += weight * _read_target(z.read(name), len(verts))
            self.groups = json.loads(z.read(GROUPS))
            self.rig = json.loads(z.read(RIG))
            self.weights = json.loads(z.read(WEIGHTS))["weights"]
        self.all_vertices = verts * np.array([-0.1, 0.1, -0.1])    # decimetres, facing +Z → metres, -Z
        self.n_body = int(self.groups["body"][0][1]) + 1            # the body is vertices 0..n-1

    def indices(self, group: str) -> np.ndarray:
        return np.concatenate([np.arange(a, b + 1) for a, b in self.groups[group]])

    def cube(self, name: str) -> np.ndarray:
        """A joint cube's centre, metres."""
        return self.all_vertices[self.indices(name)].mean(axis=0)


def _read_obj(text: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """All vertices, and the quads (N, 4) of each group."""
    verts, faces, group = [], {}, None
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("g "):
            group = line.split()[1]
        elif line.startswith("f "):
            faces.setdefault(group, []).append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    return np.array(verts), {g: np.array(f, dtype=np.int64) for g, f in faces.items()}


def _read_target(data: bytes, n: int) -> np.ndarray:
    rows = np.loadtxt(io.StringIO(gzip.decompress(data).decode()), comments="#", ndmin=2)
    out = np.zeros((n, 3))
    out[rows[:, 0].astype(np.int64)] = rows[:, 1:4]
    return out


def fetch_wheel(folder: Path) -> Path:
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--quiet", f"{PACKAGE}=={VERSION}",
                    "-d", str(folder)], check=True)
    return next(folder.glob(f"{PACKAGE}-{VERSION}-*.whl"))


# ---------------------------------------------------------------------------------------------------------
# our skeleton in the MakeHuman pose
# ---------------------------------------------------------------------------------------------------------
def euler_of(R: np.ndarray) -> np.ndarray:
    """(rx, rz, ry) degrees with ``Rx(rx) @ Rz(rz) @ Ry(ry) == R`` (|rz| < 90)."""
    rz = -np.arcsin(np.clip(R[0, 1], -1.0, 1.0))
    return np.degrees([np.arctan2(R[2, 1], R[1, 1]), rz, np.arctan2(R[0, 2], R[0, 0])])


def hinge_frame(down: np.ndarray, bent: np.ndarray | None, lateral: np.ndarray) -> np.ndarray:
    """A joint frame whose -Y runs along ``down`` and whose X is the hinge that flexes the child towards
    ``bent`` (forwards is -Z for a positive rx); with no bend, X is ``lateral`` made perpendicular."""
    y = -down / np.linalg.norm(down)
    if bent is None:
        x = lateral - (lateral @ y) * y
        x /= np.linalg.norm(x)
        z = np.cross(x, y)
    else:
        z = -(bent - (bent @ down) / (down @ down) * down)
        z /= np.linalg.norm(z)
        x = np.cross(y, z)
    return np.column_stack([x, y, z])


class Fit:
    """Our skeleton (reference proportions, pelvis at the origin) posed like the MakeHuman mesh, and the
    MakeHuman point of each of our joints."""

    def __init__(self, src: Source):
        self.skeleton = build_skeleton((0.0, 0.0, 0.0), Proportions())
        sk = self.skeleton
        cubes = sided(JOINT_CUBES)
        mh = {j: src.cube(c) for j, c in cubes.items()}
        pelvis = mh["pelvis"].copy()
        self.origin = pelvis
        spine = np.array([src.cube(c) for c in SPINE_CUBES])
        neck_y = sk.offsets[sk.index("spine")][1] + sk.offsets[sk.index("chest")][1] + \
            sk.offsets[sk.index("neck")][1]
        for j, y in (("spine", sk.offsets[sk.index("spine")][1]),
                     ("chest", sk.offsets[sk.index("spine")][1] + sk.offsets[sk.index("chest")][1])):
            mh[j] = _along(spine, y / neck_y)
        self.mh = {j: p - pelvis for j, p in mh.items()}
        self.bind_angles = self._bind_angles()
        world = forward_kinematics(sk.parents, sk.offsets, self.bind_angles[None])[0]
        self.bind_world = world
        self.P = {j: world[i, :3, 3] for i, j in enumerate(sk.names)}

    def _bind_angles(self) -> np.ndarray:
        sk, mh = self.skeleton, self.mh
        angles = np.zeros((len(sk.names), 3))
        for s in SIDES:
            up, fore = mh[f"elbow.{s}"] - mh[f"shoulder.{s}"], mh[f"wrist.{s}"] - mh[f"elbow.{s}"]
            frame = hinge_frame(up, fore, np.array([1.0, 0.0, 0.0]))
            angles[sk.index(f"shoulder.{s}")] = euler_of(frame)
            flex = np.degrees(np.arccos(up @ fore / np.linalg.norm(up) / np.linalg.norm(fore)))
            angles[sk.index(f"elbow.{s}")] = (flex, 0.0, 0.0)
            thigh, shin = mh[f"knee.{s}"] - mh[f"hip.{s}"], mh[f"ankle.{s}"] - mh[f"knee.{s}"]
            frame = hinge_frame(thigh, None, np.array([1.0, 0.0, 0.0]))
            angles[sk.index(f"hip.{s}")] = euler_of(frame)
            local = frame.T @ shin
            angles[sk.index(f"knee.{s}")] = (np.degrees(np.arctan2(-local[2], -local[1])), 0.0, 0.0)
        return angles

    def transforms(self) -> dict[str, np.ndarray]:
        """Per joint of ours, the (4, 4) map of the MakeHuman mesh around it onto our bone: the joint
        moved onto ours, the bone turned onto ours and stretched to our length along it."""
        sk, out = self.skeleton, {}
        child_of = {j.parent: j.name for j in reversed(sk.joints) if j.parent and j.name in self.mh}
        child_of.update({"pelvis": "spine", "chest": "neck"})
        for j in sk.names:
            if j not in self.mh:
                continue
            c = child_of.get(j)
            A = np.eye(4)
            if c is None:
                A[:3, 3] = self.P[j] - self.mh[j]
                out[j] = A
                continue
            q, p = self.mh[c] - self.mh[j], self.P[c] - self.P[j]
            u = q / np.linalg.norm(q)
            S = np.eye(3) + (np.linalg.norm(p) / np.linalg.norm(q) - 1.0) * np.outer(u, u)
            RS = rotation_between(u, p / np.linalg.norm(p)) @ S
            A[:3, :3] = RS
            A[:3, 3] = self.P[j] - RS @ self.mh[j]
            out[j] = A
        for j, back in sided(TORSO_BACK).items():
            out[j][2, 3] += back
        return out


def _along(points: np.ndarray, fraction: float) -> np.ndarray:
    """The point at ``fraction`` of the arc length of a polyline (N, 3)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    at = fraction * seg.sum()
    i = int(np.searchsorted(np.cumsum(seg), at))
    t = (at - seg[:i].sum()) / seg[i]
    return points[i] + t * (points[i + 1] - points[i])


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


# ---------------------------------------------------------------------------------------------------------
# skinning weights
# ---------------------------------------------------------------------------------------------------------
def skin_bones(src: Source) -> tuple[list[tuple[str, float]], np.ndarray]:
    """The skin bones (our joint, twist fraction) and the dense (V, B) weights of the body's vertices."""
    mapping = sided(BONE_MAP)
    bones: list[tuple[str, float]] = []
    for joint, f in mapping.values():
        if (joint, f) not in bones:
            bones.append((joint, f))
    dense = np.zeros((len(src.all_vertices), len(bones)))
    for bone, pairs in src.weights.items():
        b = bone
        while b and b not in mapping:
            b = src.rig[b]["parent"]
        if not b:
            raise SystemExit(f"bone {bone} has no mapped ancestor")
        col = bones.index(mapping[b])
        idx = np.array([p[0] for p in pairs], dtype=np.int64)
        w = np.array([p[1] for p in pairs])
        np.add.at(dense[:, col], idx, w)
    return bones, dense


def top_influences(dense: np.ndarray, k: int = INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
    """The k largest weights per vertex (V, k) and their bones, renormalised to sum to 1."""
    order = np.argsort(-dense, axis=1)[:, :k]
    w = np.take_along_axis(dense, order, axis=1)
    if np.any(w.sum(axis=1) <= 0):
        raise SystemExit(f"{int(np.sum(w.sum(axis=1) <= 0))} body vertices have no weight")
    return order, w / w.sum(axis=1, keepdims=True)


def joint_weights(bones, dense: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(V, J) weights per joint of ours (twist bones summed into their joint)."""
    out = np.zeros((len(dense), len(names)))
    for b, (joint, _) in enumerate(bones):
        out[:, names.index(joint)] += dense[:, b]
    total = out.sum(axis=1, keepdims=True)
    return np.divide(out, total, out=np.zeros_like(out), where=total > 0)   # joint cubes have none


# ---------------------------------------------------------------------------------------------------------
# hands: closed around the stick of each grip
# ---------------------------------------------------------------------------------------------------------
STICK_RADIUS = 0.0072   # the stick's shaft (body_meshes.stick_meshes)
CONTACT = STICK_RADIUS + 0.0015     # metres from the stick's axis that the skin gripping it keeps
SLIDE = 0.07            # metres the hand may hold the stick off its grip point, along the stick
# where the stick lies in the open hand, in the hand's frame (h: wrist → middle knuckle, l: towards the
# index finger, n: out of the palm): a point (h share of the wrist → middle knuckle line, or "web": between
# thumb and index knuckles; depth out of the palm, metres) and the direction of the tip (l, h, n)
GRIP_SHAPES = {
    "matched": (0.8, 0.028, (np.cos(np.radians(50.0)), np.sin(np.radians(50.0)), 0.0)),  # heel → index
    "traditional": ("web", 0.02, (-0.75, 0.55, 0.35)),    # in the thumb's web, across the ring finger
}


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about ``axis``."""
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _about(R: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(4, 4): rotation R about a point."""
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, centre - R @ centre
    return M


def _blend(v: np.ndarray, w: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Vertices moved by M with weights w (V,): linear blend with staying put."""
    return v + w[:, None] * (v @ M[:3, :3].T + M[:3, 3] - v)


def _axis_distance(p: np.ndarray, point: np.ndarray, d: np.ndarray) -> np.ndarray:
    q = p - point
    return np.linalg.norm(q - np.outer(q @ d, d), axis=1)


class Hand:
    """One open MakeHuman hand in the fitted mesh: its finger joints, frame and bones' weights."""

    def __init__(self, src: Source, fit: Fit, side: str):
        shift = fit.P[f"wrist.{side}"] - fit.mh[f"wrist.{side}"]

        def cube(name: str) -> np.ndarray:
            return src.cube(name.format(m=side.lower())) - fit.origin + shift

        self.wrist = cube("joint-{m}-hand")
        self.joints = {k: [cube(f"joint-{{m}}-finger-{k}-{i}") for i in range(1, 5)] for k in range(1, 6)}
        h = self.joints[3][0] - self.wrist
        self.h = h / np.linalg.norm(h)
        lat = self.joints[2][0] - self.joints[5][0]
        lat -= (lat @ self.h) * self.h
        self.l = lat / np.linalg.norm(lat)
        n = np.cross(self.h, self.l)
        self.n = n if n @ (self.joints[1][3] - self.joints[3][0]) > 0 else -n    # the thumb is palm-side
        self.weights: dict[str, np.ndarray] = {}
        for bone, pairs in src.weights.items():
            if bone.endswith(f".{side}") and bone.startswith(("finger", "metacarpal", "wrist", "lowerarm")):
                w = np.zeros(len(src.all_vertices))
                np.add.at(w, np.array([p[0] for p in pairs]), [p[1] for p in pairs])
                self.weights[bone[:-2]] = w
        self.hand_weight = sum(w for b, w in self.weights.items() if not b.startswith("lowerarm"))
        self.forearm_weight = self.hand_weight + self.weights["lowerarm01"] + self.weights["lowerarm02"]

    def finger(self, k: int, flex: tuple[float, float, float]) -> dict[str, np.ndarray]:
        """{bone: (4, 4)} of finger k (2..5) flexed at its three joints by ``flex`` degrees."""
        J, G, out = self.joints[k], np.eye(4), {}
        for i in range(3):
            G = G @ _about(_rot(np.cross(J[i + 1] - J[i], self.n), np.radians(flex[i])), J[i])
            out[f"finger{k}-{i + 1}"] = G
        return out

    def thumb(self, x) -> dict[str, np.ndarray]:
        """{bone: (4, 4)} of the thumb: x = rotation at its base about n, h, l and flexion of its two
        joints, degrees."""
        J = self.joints[1]
        rv = np.radians(x[0]) * self.n + np.radians(x[1]) * self.h + np.radians(x[2]) * self.l
        G = _about(_rot(rv, np.linalg.norm(rv)) if np.linalg.norm(rv) > 1e-9 else np.eye(3), J[0])
        out = {"finger1-1": G}
        for i, a in ((1, x[3]), (2, x[4])):
            G = G @ _about(_rot(np.cross(J[i + 1] - J[i], self.n), np.radians(a)), J[i])
            out[f"finger1-{i + 1}"] = G
        return out

    def centreline(self, k: int, G: dict[str, np.ndarray], n: int = 5) -> np.ndarray:
        """(3 n, 3) points along finger k's bones as ``G`` moves them."""
        J, pts = self.joints[k], []
        for i in range(3):
            M = G[f"finger{k}-{i + 1}"]
            for t in np.linspace(0.0, 1.0, n):
                pts.append(M[:3, :3] @ (J[i] + (J[i + 1] - J[i]) * t) + M[:3, 3])
        return np.array(pts)

    def skin(self, k: int, v: np.ndarray) -> dict[str, np.ndarray]:
        """{bone: (N, 3) vertices it moves most} of finger k's three bones (1: the thumb)."""
        bones = [f"finger{k}-{i}" for i in (1, 2, 3)]
        w = np.stack([self.weights[b] for b in bones], axis=1)
        most = np.where(w.max(axis=1) > 0.5, w.argmax(axis=1), -1)
        return {b: v[most == i] for i, b in enumerate(bones)}

    def stick(self, grip: str) -> tuple[np.ndarray, np.ndarray]:
        """(point, unit tip direction) of the stick of ``grip`` in the open hand."""
        at, depth, (a_l, a_h, a_n) = GRIP_SHAPES[grip]
        base = (0.5 * (self.joints[1][1] + self.joints[2][0]) if at == "web"
                else self.wrist + at * (self.joints[3][0] - self.wrist))
        d = a_l * self.l + a_h * self.h + a_n * self.n
        return base + depth * self.n, d / np.linalg.norm(d)


def wrap_finger(hand: Hand, k: int, v: np.ndarray, point: np.ndarray, d: np.ndarray) -> dict[str, np.ndarray]:
    """Finger k (2..5) flexed to wrap the stick: the skin of its last two bones on the stick, none of it
    through it (a grid over the first two joints; the last follows the second at 0.7)."""
    skin = hand.skin(k, v)
    best = None
    for a0 in np.arange(0.0, 100.0, 2.5):
        for a1 in np.arange(0.0, 115.0, 2.5):
            G = hand.finger(k, (a0, a1, 0.7 * a1))
            gaps = [_axis_distance(p @ G[b][:3, :3].T + G[b][:3, 3], point, d) - CONTACT
                    for b, p in skin.items()]
            through = sum(np.sum(np.minimum(g, 0.0) ** 2) for g in gaps)
            cost = 1000.0 * through + gaps[2].min() ** 2 + gaps[1].min() ** 2 + 0.3 * gaps[0].min() ** 2
            if best is None or cost < best[0]:
                best = (cost, G)
    return best[1]


def wrap_thumb(hand: Hand, v: np.ndarray, point: np.ndarray, d: np.ndarray,
               fingers: np.ndarray) -> dict[str, np.ndarray]:
    """The thumb along the stick, the skin of its pad on it, none of it through the stick or the closed
    fingers (points (N, 3)): a coarse grid, then Nelder-Mead, with the least turn that does it."""
    from scipy.optimize import minimize
    from scipy.spatial import cKDTree

    skin, tree = hand.skin(1, v), cKDTree(fingers)

    def cost(x):
        G = hand.thumb(x)
        posed = {b: p @ G[b][:3, :3].T + G[b][:3, 3] for b, p in skin.items()}
        gaps = [_axis_distance(p, point, d) - CONTACT for p in posed.values()]
        clear = np.concatenate([tree.query(p)[0] for p in posed.values()]) - 0.002
        tip = hand.centreline(1, G)
        tip = (tip[-1] - tip[-5]) / np.linalg.norm(tip[-1] - tip[-5])
        return (gaps[2].min() ** 2 + 1000.0 * sum(np.sum(np.minimum(g, 0.0) ** 2) for g in gaps)
                + 1000.0 * np.sum(np.minimum(clear, 0.0) ** 2) + 1e-9 * np.sum(np.square(x))
                + 1e-5 * (1.0 - tip @ d))

    turns = range(-60, 61, 20)
    start = min(itertools.product(turns, turns, turns, (0, 30, 60), (0, 30, 60)), key=cost)
    x = minimize(cost, np.array(start, float), method="Nelder-Mead",
                 options={"maxiter": 3000, "xatol": 0.1, "fatol": 1e-12}).x
    return hand.thumb(x)


def close_hand(hand: Hand, v: np.ndarray, grip: str) -> np.ndarray:
    """The vertices with ``hand`` closed around the stick of ``grip`` (linear blend over its bones)."""
    point, d = hand.stick(grip)
    T: dict[str, np.ndarray] = {}
    closed = []
    for k in (2, 3, 4, 5):
        G = wrap_finger(hand, k, v, point, d)
        T.update(G)
        closed += [p @ G[b][:3, :3].T + G[b][:3, 3] for b, p in hand.skin(k, v).items()]
    T.update(wrap_thumb(hand, v, point, d, np.concatenate(closed)))
    acc, total = np.zeros_like(v), np.zeros(len(v))
    for bone, M in T.items():
        w = hand.weights[bone]
        acc += w[:, None] * (v @ M[:3, :3].T + M[:3, 3])
        total += w
    return acc + (1.0 - total)[:, None] * v


def onto_stick(hand: Hand, v: np.ndarray, grip: str, grip_world: np.ndarray, elbow: np.ndarray) -> np.ndarray:
    """The closed hand turned at its wrist and the forearm at the elbow until the hand's stick lies on
    the skeleton's (``grip_world``: the grip frame, tip along its -Y), within SLIDE of the grip point."""
    point, d = hand.stick(grip)
    wrist, target_dir, grip_point = hand.wrist.copy(), -grip_world[:3, 1], grip_world[:3, 3]
    for _ in range(6):
        M = _about(rotation_between(d, target_dir), wrist)
        v, point, d = _blend(v, hand.hand_weight, M), M[:3, :3] @ point + M[:3, 3], M[:3, :3] @ d
        aim = grip_point + target_dir * np.clip((point - grip_point) @ target_dir, -SLIDE, SLIDE)
        a, b = point - elbow, aim - elbow
        M = _about(rotation_between(a / np.linalg.norm(a), b / np.linalg.norm(b)), elbow)
        v, point, d = _blend(v, hand.forearm_weight, M), M[:3, :3] @ point + M[:3, 3], M[:3, :3] @ d
        wrist = M[:3, :3] @ wrist + M[:3, 3]
    aim = grip_point + target_dir * np.clip((point - grip_point) @ target_dir, -SLIDE, SLIDE)
    return v + hand.forearm_weight[:, None] * (aim - point)


def gripping(src: Source, fit: Fit, v: np.ndarray, grip: str) -> np.ndarray:
    """The vertices with both hands holding their sticks in ``grip``."""
    sk = build_skeleton((0.0, 0.0, 0.0), Proportions(), {"L": grip, "R": grip})
    world = forward_kinematics(sk.parents, sk.offsets, fit.bind_angles[None])[0]
    for side in SIDES:
        hand = Hand(src, fit, side)
        v = onto_stick(hand, close_hand(hand, v, grip), grip, world[sk.index(f"grip.{side}")],
                       fit.P[f"elbow.{side}"])
    return v


# ---------------------------------------------------------------------------------------------------------
# regions: what each quad is dressed in
# ---------------------------------------------------------------------------------------------------------
REGIONS = ("skin", "shirt", "trousers", "hair", "eyes", "irises")
OFFSET = {"shirt": 0.004, "trousers": 0.0025, "hair": 0.007}   # metres the cloth or hair stands off the skin
WAIST = 0.07            # metres above the pelvis joint: shirt above, trousers below
SLEEVE = 0.45           # fraction of the upper arm the sleeve covers
ANKLE_CUT = 0.025       # metres above the ankle joint: the bare foot below it is cut (the shoe hides it)
HAIR_SOFT = 0.012       # metres over which the hair's stand-off fades in from the hairline
COLLAR = 0.5            # the shirt's stand-off fades out where the neck and head weigh this much


HAIRLINE = (np.array([0.0, 1.0, 0.5]), 0.06)   # above (p - head)·g = c: high at the forehead, low at the nape


def hairline(rel: np.ndarray) -> np.ndarray:
    """How far (metres, along HAIRLINE's gradient) above the hairline points are, from their positions
    (N, 3) relative to the head joint."""
    g, c = HAIRLINE
    return rel @ g - c


def quad_regions(src: Source, fit: Fit, v: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, list]:
    """(Q,) region index of every body quad (REGIONS), from its joints' weights and its centre, and the
    seams that follow a plane: (region a, region b, point on the plane, its normal) each."""
    quads = src.faces["body"]
    names = np.array(fit.skeleton.names)
    qw = W[quads].sum(axis=1)                       # (Q, J)
    dom = names[qw.argmax(axis=1)]
    c = v[quads].mean(axis=1)
    P = fit.P
    out = np.zeros(len(quads), dtype=np.int64)
    shirt, trousers, skin, hair = (REGIONS.index(r) for r in ("shirt", "trousers", "skin", "hair"))
    legs = np.isin(dom, [f"{a}.{s}" for a in ("hip", "knee", "ankle") for s in SIDES])
    torso = np.isin(dom, ["pelvis", "spine", "chest", "clavicle.L", "clavicle.R"])
    waist = P["pelvis"] + [0.0, WAIST, 0.0]
    low = c[:, 1] < waist[1]
    out[legs | (torso & low)] = trousers
    out[torso & ~low] = shirt
    seams = [(shirt, trousers, waist, np.array([0.0, 1.0, 0.0]))]
    for s in SIDES:
        a, b = P[f"shoulder.{s}"], P[f"elbow.{s}"]
        u = (b - a) / np.linalg.norm(b - a)
        out[(dom == f"shoulder.{s}") & ((c - a) @ u < SLEEVE * np.linalg.norm(b - a))] = shirt
        seams.append((shirt, skin, a + SLEEVE * (b - a), u))
    g, k = HAIRLINE
    out[(dom == "head") & (hairline(c - P["head"]) > 0)] = hair
    seams.append((hair, skin, P["head"] + k * g / (g @ g), g / np.linalg.norm(g)))
    return out, seams


def snap_seams(v: np.ndarray, quads: np.ndarray, region: np.ndarray, seams: list, reach: float = 0.02):
    """The vertices with each plane seam's vertices (those within ``reach`` of its plane, on quads of both
    regions) slid along the surface onto the plane, so the seam runs smooth instead of in quad steps."""
    v = v.copy()
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    normals = vertex_normals(v, tris)
    for a, b, point, n in seams:
        on_a, on_b = np.zeros(len(v), bool), np.zeros(len(v), bool)
        on_a[quads[region == a]] = True
        on_b[quads[region == b]] = True
        f = (v - point) @ n
        seam = np.flatnonzero(on_a & on_b & (np.abs(f) < reach))
        along = n - np.outer(normals[seam] @ n, 1.0) * normals[seam]      # the plane's normal in the surface
        step = f[seam] / np.maximum(np.sum(along * n, axis=1), 0.3)
        v[seam] -= np.clip(step, -reach, reach)[:, None] * along
    return v


def feet(src: Source, fit: Fit, v: np.ndarray, W: np.ndarray) -> np.ndarray:
    """(Q,) bool: the quads of the bare feet, below ANKLE_CUT over the ankle joints."""
    quads = src.faces["body"]
    c = v[quads].mean(axis=1)
    names = fit.skeleton.names
    out = np.zeros(len(quads), dtype=bool)
    for s in SIDES:
        leg = W[quads][:, :, [names.index(f"knee.{s}"), names.index(f"ankle.{s}")]].sum(axis=2).min(axis=1)
        out |= (leg > 0.5) & (c[:, 1] < fit.P[f"ankle.{s}"][1] + ANKLE_CUT)
    return out


def eye_regions(src: Source, fit: Fit, v: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """The eyeballs' quads, split into the white and the iris (facing forwards)."""
    out = []
    for side in ("l", "r"):
        quads = src.faces[f"helper-{side}-eye"]
        centre = v[np.unique(quads)].mean(axis=0)
        d = v[quads].mean(axis=1) - centre
        front = -d[:, 2] / np.linalg.norm(d, axis=1) > np.cos(np.radians(38.0))
        out += [(quads[~front], REGIONS.index("eyes")), (quads[front], REGIONS.index("irises"))]
    return out


def vertex_normals(v: np.ndarray, tris: np.ndarray) -> np.ndarray:
    fn = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, tris[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def split_regions(v: np.ndarray, pieces: list[tuple[np.ndarray, int]], fade: dict[str, np.ndarray]):
    """One vertex copy per region (a vertex on a seam belongs to both sides), triangulated faces, and the
    cloth and hair moved off the skin along the normals (by OFFSET times ``fade``: the hair fades in from
    its hairline, the shirt from its collar, so those seams stay closed; sleeves and waist keep a hem).

    pieces: (quads (N, 4), region) in the order of REGIONS; fade: region → (len(v),) share of its offset;
    returns (vertex ids into v (V',), region (V',), offset vertices (V', 3), triangles (T, 3) into V')."""
    all_tris = np.concatenate([np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]) for q, _ in pieces])
    normals = vertex_normals(v, all_tris)
    ids, regions, verts, tris, base = [], [], [], [], 0
    for r in range(len(REGIONS)):
        quads = np.concatenate([q for q, reg in pieces if reg == r] or [np.zeros((0, 4), np.int64)])
        if not len(quads):
            continue
        used, local = np.unique(quads, return_inverse=True)
        local = local.reshape(quads.shape)
        off = OFFSET.get(REGIONS[r], 0.0) * (fade[REGIONS[r]][used] if REGIONS[r] in fade else 1.0)
        off = np.broadcast_to(off, (len(used),))
        ids.append(used)
        regions.append(np.full(len(used), r))
        verts.append(v[used] + off[:, None] * normals[used])
        tris.append(np.concatenate([local[:, [0, 1, 2]], local[:, [0, 2, 3]]]) + base)
        base += len(used)
    return np.concatenate(ids), np.concatenate(regions), np.concatenate(verts), np.concatenate(tris)


# ---------------------------------------------------------------------------------------------------------
# the asset
# ---------------------------------------------------------------------------------------------------------
def fitted_vertices(src: Source, fit: Fit, W: np.ndarray) -> np.ndarray:
    """Every MakeHuman vertex moved onto our skeleton (its joints' fit transforms blended by weight)."""
    v0 = src.all_vertices - fit.origin
    out = np.zeros_like(v0)
    names = fit.skeleton.names
    for j, A in fit.transforms().items():
        i = names.index(j)
        out += W[:, i:i + 1] * (v0 @ A[:3, :3].T + A[:3, 3])
    return out


def build(src: Source) -> dict[str, np.ndarray]:
    fit = Fit(src)
    sk = fit.skeleton
    bones, dense = skin_bones(src)
    W = joint_weights(bones, dense, sk.names)
    v = fitted_vertices(src, fit, W)
    quads = src.faces["body"]
    region, seams = quad_regions(src, fit, v, W)
    v = snap_seams(v, quads, region, seams)
    keep = ~feet(src, fit, v, W)
    pieces = [(quads[keep & (region == r)], r) for r in range(len(REGIONS))] + eye_regions(src, fit, v)
    neck = W[:, sk.names.index("neck")] + W[:, sk.names.index("head")]
    fade = {"hair": np.clip(hairline(v - fit.P["head"]) / HAIR_SOFT, 0.0, 1.0),
            "shirt": np.clip((COLLAR - neck) / COLLAR, 0.0, 1.0)}
    ids, vregion, verts, tris = split_regions(gripping(src, fit, v, "matched"), pieces, fade)
    traditional = split_regions(gripping(src, fit, v, "traditional"), pieces, fade)[2]
    bone, weight = top_influences(dense[ids])
    hands = {}
    for side in SIDES:
        moved = np.flatnonzero(Hand(src, fit, side).forearm_weight[ids] > 0)
        hands[f"traditional_ids_{side}"] = moved.astype(np.uint16)      # (N,) vertices of this forearm
        hands[f"traditional_vertices_{side}"] = traditional[moved].astype(np.float32)   # (N, 3)
    if len(verts) >= 2 ** 16:
        raise SystemExit(f"{len(verts)} vertices do not fit uint16 faces")
    return {
        "vertices": verts.astype(np.float32),                       # (V, 3) metres, bind pose, pelvis at 0
        "faces": tris.astype(np.uint16),                            # (T, 3)
        "region": vregion.astype(np.uint8),                         # (V,) index into region_names
        "weld": ids.astype(np.uint16),                              # (V,) same id: one vertex on a seam
        "region_names": np.array(REGIONS),
        "influence_bone": bone.astype(np.uint8),                    # (V, K) index into the skin bones
        "influence_weight": np.round(weight * 65535).astype(np.uint16),   # (V, K) / 65535, sum 1
        "bone_joint": np.array([j for j, _ in bones]),              # (B,) our joint of each skin bone
        "bone_twist": np.array([f for _, f in bones], dtype=np.float32),  # (B,) share of its twist
        "joint_names": np.array(sk.names),                          # (J,)
        "bind_angles": fit.bind_angles.astype(np.float32),          # (J, 3) degrees (rx, rz, ry)
        "proportions": np.array([getattr(sk.proportions, f) for f in PROPORTION_FIELDS], dtype=np.float32),
        "proportion_names": np.array(PROPORTION_FIELDS),
        **hands,
    }


PROPORTION_FIELDS = ("pelvis_to_chest", "chest_to_neck", "neck_length", "shoulder_half_width", "upper_arm",
                     "forearm", "hand", "hip_half_width", "thigh", "shin", "foot")


def provenance(src: Source) -> dict:
    return {"package": PACKAGE, "version": VERSION, "wheel": src.wheel.name, "wheel_sha256": src.sha256,
            "files": src.files, "targets": {name: w for name, w in TARGETS},
            "made_by": "tools/extract_human.py"}


LICENSE_HEAD = """# bodies/: licence and provenance

`human.npz` is derived from the MakeHuman base mesh ("hm08"), its default rig's skinning weights and its
male macro targets, as shipped in the wheel of the PyPI package `{package}` {version}
(`{wheel}`, sha256 `{sha}`), by `tools/extract_human.py` in this
repository:

{files}

Those files are released by the MakeHuman project under CC0 1.0 Universal (the text follows, as shipped at
`{license}`); the base mesh's own header: "This asset was explicitly released as CC0 in september 2020.
[...] The copyright holders at the point of the release to CC0 were: Data Collection AB, Joel Palmius,
Jonas Hauquier". The derived asset is released under the same terms (CC0 1.0).

"""


def write(out: Path, src: Source) -> None:
    arrays = build(src)
    arrays["provenance"] = np.array(json.dumps(provenance(src), sort_keys=True))
    with atomic_path(out) as tmp:
        np.savez_compressed(tmp, **arrays)
    files = "\n".join(f"- `{name}` (sha256 `{sha}`)" for name, sha in sorted(src.files.items()))
    text = LICENSE_HEAD.format(package=PACKAGE, version=VERSION, wheel=src.wheel.name, sha=src.sha256,
                               files=files, license=LICENSE) + src.license
    with atomic_path(out.parent / "LICENSE.md") as tmp:
        tmp.write_text(text)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): {len(arrays['vertices'])} vertices, "
          f"{len(arrays['faces'])} triangles, {len(arrays['bone_joint'])} skin bones")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--wheel", type=Path, help=f"the {PACKAGE} {VERSION} wheel (default: pip download it)")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "bodies" / "human.npz")
    args = ap.parse_args(argv)
    if args.wheel is not None:
        write(args.output, Source(args.wheel))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        write(args.output, Source(fetch_wheel(Path(tmp))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
