"""Collision checks of solved poses against the kit and the drummer's own body (trimesh + FCL).

Used by the pose tests and by ``mvrender poses solve`` to report a pose that puts a stick through a
cymbal, a forearm through a tom, or a stick through the drummer's own leg.
"""

from __future__ import annotations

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


class PoseChecker:
    """Holds the kit's collision geometry once; checks any (limb, event type) pose of a library."""

    def __init__(self, kit: Kit, lib: PoseLibrary, detail: float = 0.5):
        self.kit, self.lib = kit, lib
        rest = kit.rest_parts()
        self.kit_groups: dict[str, list[trimesh.Trimesh]] = {}
        for part in kit_meshes(kit, detail):
            mesh = part.mesh
            if part.attach is not None:
                mesh = mesh.copy()
                mesh.apply_transform(rest[part.attach.split(":", 1)[1]])
            self.kit_groups.setdefault(_piece_of(part.name), []).append(mesh)
        self.body = body_meshes(lib.skeleton, detail)
        self.sticks = stick_meshes(lib.skeleton.proportions, detail)

    def _posed(self, limb: str, event_type: str, table: str) -> dict[str, trimesh.Trimesh]:
        lib, sk = self.lib, self.lib.skeleton
        angles = lib.base.copy()
        for other, idle in lib.idle.items():
            angles[lib.chain_indices(other)] = idle
        pose = (lib.down if table == "down" else lib.up)[(limb, event_type)]
        angles[lib.chain_indices(limb)] = pose.angles
        world = forward_kinematics(sk.parents, sk.offsets, angles[None])[0]
        out = {}
        for part in self.body + self.sticks:
            kind, target = part.attach.split(":", 1)
            joint = target if kind == "joint" else f"grip.{target.split('.')[1]}"
            m = part.mesh.copy()
            m.apply_transform(world[sk.index(joint)])
            out[part.name] = m
        return out

    def collisions(self, limb: str, event_type: str, table: str = "down") -> list[tuple[str, str]]:
        """(moving part, what it passes through) pairs; empty when the pose is clean."""
        posed = self._posed(limb, event_type, table)
        target = self.kit.events[event_type].piece
        side = "L" if limb in ("L", "LF") else "R"
        if limb in ("L", "R"):
            movers = [f"stick.{side}"] + [f"body.{p}.{side}" for p in ARM_PARTS]
        else:
            movers = [f"body.{p}.{side}" for p in LEG_PARTS]
        kit_mgr = trimesh.collision.CollisionManager()
        for piece, meshes in self.kit_groups.items():
            if limb in ("LF", "RF") and piece == "pedal":
                continue  # the foot stands on its pedal
            for i, m in enumerate(meshes):
                kit_mgr.add_object(f"{piece}#{i}", m)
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


