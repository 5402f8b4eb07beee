"""The studio's pose editor (the paper's pose editor, over our solved library): one UP or DOWN pose of a
limb for an event type, its joint angles inside the joint limits, the IK following a dragged stick tip or
foot, the distance from the effector to the hit point and the collisions, live; a hand edit saved into the
pose file (``animation.pose_files.edit_pose``, kept on re-solve), or reverted to the solved pose.

A pose is shown as the whole drummer: the other limbs at their idle poses, the head turned to the piece
(``PoseLibrary.head``), the kit at rest; the node matrices are the page's (scene_data.NodeTable).
"""

from __future__ import annotations

import threading

import numpy as np

from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import FOOTBOARD_DOWN_DEG, FOOTBOARD_UP_DEG
from mvrender.animation.pose_files import edit_pose, pose_library, revert_pose
from mvrender.animation.poses import FOOT_LIFT, Pose, PoseLibrary, Solver, _pedal_of, chain_of
from mvrender.errors import KitError

LOOP_FRAMES = 36           # frames of one UP → DOWN → UP stroke loop
IK_WEIGHTS = {"hand": np.array([1.5, 1.0, 0.4, 0.15]), "foot": np.array([1.0, 0.5, 0.2])}   # cost of moving


class PoseBench:
    """Poses of one song's drummer on its kit; ``song`` is a pipeline.Song (its library is replaced after
    a save or a revert, so the song's Motion plays the edit)."""

    def __init__(self, song):
        self.song = song
        self.lock = threading.Lock()
        self._checker = None

    @property
    def lib(self) -> PoseLibrary:
        return self.song.library

    def entries(self) -> list[dict]:
        """Every pose: table ("down"/"up"), limb, event type, whether it is a hand edit, its chain's joint
        names, angles (C, 3) degrees and the joints' limits lower/upper (C, 3) degrees."""
        sk, out = self.lib.skeleton, []
        for table, poses in (("down", self.lib.down), ("up", self.lib.up)):
            for (limb, t), pose in sorted(poses.items()):
                idx = self.lib.chain_indices(limb)
                out.append({"table": table, "limb": limb, "type": t, "edited": bool(pose.edited),
                            "joints": list(chain_of(limb)), "angles": np.round(pose.angles, 4).tolist(),
                            "lower": sk.lower[idx].tolist(), "upper": sk.upper[idx].tolist()})
        return out

    def pose(self, table: str, limb: str, event_type: str) -> Pose:
        poses = self.lib.down if table == "down" else self.lib.up if table == "up" else None
        if poses is None or (limb, event_type) not in poses:
            raise KitError(f"no {table} pose for limb {limb} and {event_type}", field="pose")
        return poses[(limb, event_type)]

    def checked_angles(self, limb: str, angles) -> np.ndarray:
        """(C, 3) degrees within the chain's joint limits (KitError naming the joint otherwise)."""
        a = np.asarray(angles, dtype=np.float64)
        chain = chain_of(limb)
        if a.shape != (len(chain), 3) or not np.all(np.isfinite(a)):
            raise KitError(f"expected {len(chain)} rows of three angles in degrees", field="angles")
        idx = self.lib.chain_indices(limb)
        lo, hi = self.lib.skeleton.lower[idx], self.lib.skeleton.upper[idx]
        bad = np.argwhere((a < lo - 1e-6) | (a > hi + 1e-6))
        if len(bad):
            j, k = bad[0]
            raise KitError(f"{a[j, k]:g} is out of range {lo[j, k]:g}..{hi[j, k]:g} degrees",
                           field=f"{chain[j]}.{'rx rz ry'.split()[k]}")
        return a

    def world(self, limb: str, event_type: str, angles: np.ndarray) -> np.ndarray:
        """(J, 4, 4) joint transforms: the chain at ``angles``, other limbs idle, the head on the piece."""
        lib, sk = self.lib, self.lib.skeleton
        full = lib.base.copy()
        for other, idle in lib.idle.items():
            full[lib.chain_indices(other)] = idle
        if event_type in lib.head:
            full[[sk.index("neck"), sk.index("head")]] = lib.head[event_type]
        full[lib.chain_indices(limb)] = angles
        return forward_kinematics(sk.parents, sk.offsets, full[None])[0]

    def target(self, table: str, limb: str, event_type: str) -> np.ndarray:
        """(3,) metres: the hit point a hand's stick tip meets, or the footboard point under a foot (pressed
        for DOWN, raised for UP)."""
        kit = self.song.kit
        if limb in ("L", "R"):
            return kit.hit_point(event_type)
        pedal_name, _ = _pedal_of(kit, event_type, limb)
        if table == "down":
            return kit.footboard_point(pedal_name, FOOTBOARD_DOWN_DEG)
        return kit.footboard_point(pedal_name, FOOTBOARD_UP_DEG, FOOT_LIFT)

    def node_matrices(self, nodes, worlds: np.ndarray) -> np.ndarray:
        """(F, N, 16) page node matrices of joint transforms (F, J, 4, 4), the kit at rest."""
        sk, kit = self.lib.skeleton, self.song.kit
        rest = kit.rest_parts()
        names = list(rest) + ["stick.L", "stick.R"]
        parts = np.empty((len(worlds), len(names), 4, 4))
        parts[:, :len(rest)] = np.stack(list(rest.values()))
        parts[:, len(rest)] = worlds[:, sk.index("grip.L")]
        parts[:, len(rest) + 1] = worlds[:, sk.index("grip.R")]
        return nodes.matrices(worlds, sk.names, parts, names)

    def evaluate(self, nodes, table: str, limb: str, event_type: str, angles) -> dict:
        """The pose at ``angles``: node matrices (N·16 floats), the effector and hit point (metres), their
        distance (mm) and the collisions (pairs of part names; a hand's stick or forearm deep in the body
        too), as the IK's checks (scene.collisions.PoseChecker) see them."""
        a = self.checked_angles(limb, angles)
        self.pose(table, limb, event_type)
        world = self.world(limb, event_type, a)
        tip, _ = Solver(self.lib.skeleton, self.lib.base).effector(limb, world)
        hit = self.target(table, limb, event_type)
        return {"matrices": np.round(self.node_matrices(nodes, world[None])[0], 6).ravel().tolist(),
                "tip": tip.round(5).tolist(), "hit": hit.round(5).tolist(),
                "distance_mm": round(float(np.linalg.norm(tip - hit)) * 1000.0, 2),
                "collisions": self.collisions(table, limb, event_type, a)}

    def collisions(self, table: str, limb: str, event_type: str, angles: np.ndarray) -> list[str]:
        """"moving part / what it passes through" for the pose at ``angles``."""
        from dataclasses import replace

        from mvrender.scene.collisions import PoseChecker

        with self.lock:
            if self._checker is None or self._checker.kit is not self.song.kit:
                self._checker = PoseChecker(self.song.kit, self.lib, body=self.song.profile.spec.body.model)
            lib = replace(self.lib, down=dict(self.lib.down), up=dict(self.lib.up))
            poses = lib.down if table == "down" else lib.up
            poses[(limb, event_type)] = Pose(angles=angles, error=0.0)
            self._checker.lib = lib
            found = [f"{a} / {b}" for a, b in self._checker.collisions(limb, event_type, table)]
            if limb in ("L", "R"):
                found += [f"{a} / {b} ({d * 1000:.0f} mm deep)"
                          for a, b, d in self._checker.through_body(limb, event_type, table)]
        return found

    def follow(self, table: str, limb: str, event_type: str, angles, target) -> np.ndarray:
        """(C, 3) degrees: the IK's pose from ``angles`` that puts the effector at ``target`` (3,) metres,
        keeping the effector's direction and moving the shoulder or hip least, inside the joint limits."""
        a = self.checked_angles(limb, angles)
        goal = np.asarray(target, dtype=np.float64)
        if goal.shape != (3,) or not np.all(np.isfinite(goal)):
            raise KitError("expected [x, y, z] metres", field="target")
        lib = self.lib
        full = lib.base.copy()
        full[lib.chain_indices(limb)] = a
        solver = Solver(lib.skeleton, lib.base)
        _, direction = solver.effector(limb, solver.world(full))
        w = IK_WEIGHTS["hand" if limb in ("L", "R") else "foot"]
        return solver.solve(limb, goal, direction, full, full, w, dir_weight=0.5).angles

    def loop(self, nodes, limb: str, event_type: str, down, up) -> np.ndarray:
        """(LOOP_FRAMES, N, 16) node matrices of one stroke: UP → DOWN → UP, eased (cosine) in angles."""
        d, u = self.checked_angles(limb, down), self.checked_angles(limb, up)
        s = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(LOOP_FRAMES) / LOOP_FRAMES)
        worlds = np.stack([self.world(limb, event_type, u + (d - u) * k) for k in s])
        return self.node_matrices(nodes, worlds)

    def save(self, table: str, limb: str, event_type: str, angles):
        """Store the pose as a hand edit in the pose file and play it from now on. Returns the file."""
        a = self.checked_angles(limb, angles)
        self.pose(table, limb, event_type)
        path = edit_pose(self.song.kit, self.song.profile, table, limb, event_type, a)
        self._reload()
        return path

    def revert(self, table: str, limb: str, event_type: str):
        """Solve the pose again (as the library's solve does), store it and play it. Returns the file."""
        self.pose(table, limb, event_type)
        path = revert_pose(self.song.kit, self.song.profile, table, limb, event_type)
        self._reload()
        return path

    def _reload(self) -> None:
        """The song's library from its file again (Song.library is a cached property)."""
        self.song.__dict__["library"] = pose_library(self.song.kit, self.song.profile)
        with self.lock:
            self._checker = None
