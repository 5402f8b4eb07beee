"""Collision checks of solved poses against the kit and the drummer's own body (trimesh + FCL).

Used by the pose tests and by ``mvrender poses solve`` to report a pose that puts a stick through a
cymbal, a forearm through a tom, or a stick through the drummer's own leg. The body is the rendered one:
the mannequin's pieces, or the human's skinned mesh cut into the same named parts by the joint that moves
each triangle most (``HUMAN_PARTS``).
"""

from __future__ import annotations

import numpy as np
import trimesh

from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import Kit
from mvrender.animation.poses import PoseLibrary
from mvrender.scene.body_meshes import body_meshes, stick_meshes
from mvrender.scene.kit_meshes import kit_meshes

ARM_PARTS = ("hand", "forearm", "joint.wrist", "upperarm", "joint.elbow")
LEG_PARTS = ("shoe", "shin", "joint.ankle", "joint.knee")


def _piece_of(name: str) -> str:
    return name.split(".", 1)[0]


# with the ellipsoids between them
TORSO = ("body.chest", "body.abdomen", "body.joint.chest", "body.joint.spine")
TOUCH = 0.003          # metres into the body that still count as touching it (through_body)
FOREARM_FREE = 0.55    # share of the way from elbow to wrist from which the forearm must not enter the body


def _depth(mover: trimesh.Trimesh, target: trimesh.Trimesh, reach: float = 0.03) -> float:
    """How far (metres) the mover's vertices lie behind the target's surface, each measured along the
    normal of the target's nearest vertex (within ``reach``); 0 when none is behind it."""
    from scipy.spatial import cKDTree

    used = np.unique(target.faces)
    surface, normals = np.asarray(target.vertices)[used], np.asarray(target.vertex_normals)[used]
    points = np.asarray(mover.vertices)[np.unique(mover.faces)]
    dist, nearest = cKDTree(surface).query(points)
    behind = -np.einsum("ij,ij->i", points - surface[nearest], normals[nearest])
    return float(np.max(behind[dist < reach], initial=0.0))


BELLY_AND_THIGHS = ("body.pelvis", "body.abdomen", "body.chest", "body.joint.spine", "body.joint.chest",
                    "body.thigh.L", "body.thigh.R", "body.joint.hip.L", "body.joint.hip.R")
# the human's parts, named as the mannequin's: joint (side dropped) → part
HUMAN_PARTS = {"pelvis": "pelvis", "spine": "abdomen", "chest": "chest", "neck": "neck", "head": "head",
               "clavicle": "clavicle", "shoulder": "upperarm", "elbow": "forearm", "wrist": "hand",
               "grip": "hand", "hip": "thigh", "knee": "shin", "ankle": "shoe", "toe": "shoe"}


class _HumanParts:
    """The human body of a skeleton cut into named parts (``body.<part>[.<side>]``) for the checks."""

    def __init__(self, skeleton, detail: float):
        from mvrender.scene.human import HumanBody

        self.body = HumanBody(skeleton, detail)
        joint = self.body.bone_joint[self.body.bones]                   # (V, K)
        share = np.zeros((len(joint), len(skeleton.names)))
        np.add.at(share, (np.arange(len(joint))[:, None], joint), self.body.weights)
        most = share[self.body.faces.astype(np.int64)].sum(axis=1).argmax(axis=1)   # per triangle
        faces: dict[str, np.ndarray] = {}
        for j, name in enumerate(skeleton.names):
            base, _, side = name.partition(".")
            part = f"body.{HUMAN_PARTS[base]}" + (f".{side}" if side else "")
            if np.any(most == j):
                faces[part] = np.concatenate([faces.get(part, np.zeros((0, 3), np.int64)),
                                              self.body.faces[most == j].astype(np.int64)])
        self.parts = {}                                                   # part → (vertex ids, faces)
        for part, f in faces.items():
            used, local = np.unique(f, return_inverse=True)
            self.parts[part] = (used, local.reshape(f.shape))

    def posed(self, world) -> dict[str, trimesh.Trimesh]:
        v = self.body.pose(world)[0].astype(np.float64)
        return {name: trimesh.Trimesh(v[used], f, process=False) for name, (used, f) in self.parts.items()}


class PoseChecker:
    """Holds the kit's collision geometry once; checks any (limb, event type) pose of a library."""

    def __init__(self, kit: Kit, lib: PoseLibrary, detail: float = 0.5, body: str = "mannequin"):
        self.kit, self.lib = kit, lib
        rest = kit.rest_parts()
        self.kit_groups: dict[str, list[trimesh.Trimesh]] = {}
        for part in kit_meshes(kit, detail):
            mesh = part.mesh
            if part.attach is not None:
                mesh = mesh.copy()
                mesh.apply_transform(rest[part.attach.split(":", 1)[1]])
            self.kit_groups.setdefault(_piece_of(part.name), []).append(mesh)
        self.body = body_meshes(lib.skeleton, detail) if body == "mannequin" else []
        self.human = _HumanParts(lib.skeleton, detail) if body == "human" else None
        self.sticks = stick_meshes(lib.skeleton.proportions, detail)
        self._kit_managers: dict[bool, trimesh.collision.CollisionManager] = {}

    def _world(self, limb: str, event_type: str, table: str) -> np.ndarray:
        """(J, 4, 4) joint transforms of a pose (the other limbs idle)."""
        lib, sk = self.lib, self.lib.skeleton
        angles = lib.base.copy()
        for other, idle in lib.idle.items():
            angles[lib.chain_indices(other)] = idle
        pose = (lib.down if table == "down" else lib.up)[(limb, event_type)]
        angles[lib.chain_indices(limb)] = pose.angles
        return forward_kinematics(sk.parents, sk.offsets, angles[None])[0]

    def _posed(self, limb: str, event_type: str, table: str) -> dict[str, trimesh.Trimesh]:
        sk = self.lib.skeleton
        world = self._world(limb, event_type, table)
        out = {}
        for part in self.body + self.sticks:
            kind, target = part.attach.split(":", 1)
            joint = target if kind == "joint" else f"grip.{target.split('.')[1]}"
            m = part.mesh.copy()
            m.apply_transform(world[sk.index(joint)])
            out[part.name] = m
        if self.human is not None:
            out.update(self.human.posed(world))
        return out

    def _kit_manager(self, feet: bool) -> trimesh.collision.CollisionManager:
        """The kit's collision geometry (built once; for the feet without the pedals they stand on)."""
        if feet not in self._kit_managers:
            mgr = trimesh.collision.CollisionManager()
            for piece, meshes in self.kit_groups.items():
                if feet and piece == "pedal":
                    continue  # the foot stands on its pedal
                for i, m in enumerate(meshes):
                    mgr.add_object(f"{piece}#{i}", m)
            self._kit_managers[feet] = mgr
        return self._kit_managers[feet]

    def through_body(self, limb: str, event_type: str, table: str = "down") -> list[tuple[str, str, float]]:
        """(stick, hand or forearm, body part, metres deep) where a hand's pose puts its stick, its hand or
        its forearm more than TOUCH into the belly or a thigh; empty when clean. The forearm counts from
        FOREARM_FREE of the way to the wrist: its elbow half may rest against the flank (the IK samples it
        from ``ARM_POINTS[0]``).
        The other arm is left out, as in ``collisions``: at its idle pose it says nothing of a real pair."""
        side = "L" if limb == "L" else "R"
        posed = self._posed(limb, event_type, table)
        mgr = trimesh.collision.CollisionManager()
        for name in BELLY_AND_THIGHS:
            if name in posed:
                mgr.add_object(name, posed[name])
        sk, world = self.lib.skeleton, self._world(limb, event_type, table)
        elbow, wrist = (world[sk.index(f"{j}.{side}"), :3, 3] for j in ("elbow", "wrist"))
        forearm = posed[f"body.forearm.{side}"]
        along = (np.asarray(forearm.vertices) - elbow) @ (wrist - elbow) / np.sum((wrist - elbow) ** 2)
        free = forearm.faces[np.all(along[forearm.faces] > FOREARM_FREE, axis=1)]
        found = []
        for name, mesh in ((f"stick.{side}", posed[f"stick.{side}"]),
                           (f"body.hand.{side}", posed[f"body.hand.{side}"]),
                           (f"body.forearm.{side}", trimesh.Trimesh(forearm.vertices, free, process=False))):
            _, names = mgr.in_collision_single(mesh, return_names=True)
            for n in sorted(names):
                depth = _depth(mesh, posed[n])
                if depth > TOUCH:
                    found.append((name, n, depth))
        return found

    def collisions(self, limb: str, event_type: str, table: str = "down") -> list[tuple[str, str]]:
        """(moving part, what it passes through) pairs; empty when the pose is clean."""
        posed = self._posed(limb, event_type, table)
        target = self.kit.events[event_type].piece
        side = "L" if limb in ("L", "LF") else "R"
        if limb in ("L", "R"):
            movers = [f"stick.{side}"] + [f"body.{p}.{side}" for p in ARM_PARTS]
        else:
            movers = [f"body.{p}.{side}" for p in LEG_PARTS]
        kit_mgr = self._kit_manager(feet=limb in ("LF", "RF"))
        found = []
        for name in movers:
            if name not in posed:
                continue
            hit, names = kit_mgr.in_collision_single(posed[name], return_names=True)
            for n in sorted(names):
                piece = n.split("#")[0]
                if name.startswith("stick.") and piece == target:
                    continue  # the stick meets the piece it plays
                found.append((name, piece))
        # the stick and the arm against the drummer's own body
        if limb in ("L", "R"):
            body_mgr = trimesh.collision.CollisionManager()
            own = {f"body.{p}.{side}" for p in ARM_PARTS} | {f"body.joint.shoulder.{side}",
                                                              f"body.clavicle.{side}"}
            other = "R" if side == "L" else "L"
            # the other arm is checked at its idle pose only, which says nothing about a real pair of
            # strokes: leave it out (torso, head and legs are where they always are)
            other_arm = {f"body.{p}.{other}" for p in ARM_PARTS} | {f"stick.{other}"}
            for n, m in posed.items():
                if n.startswith("body.") and n not in own and n not in other_arm:
                    body_mgr.add_object(n, m)
            for name in (f"stick.{side}", f"body.hand.{side}", f"body.forearm.{side}"):
                hit, names = body_mgr.in_collision_single(posed[name], return_names=True)
                for n in sorted(names):
                    if name.startswith("body.forearm") and n in TORSO:
                        continue  # a forearm resting against the torso is contact, not a pass-through
                    found.append((name, n))
        return sorted(set(found))


