"""Procedural geometry (trimesh) for the mannequin drummer and the sticks.

Parts: ``body.<segment>[.L|.R]`` and ``body.joint.<joint>`` follow skeleton joints (``joint:<name>``);
``stick.L|R`` follow the sticks (``part:stick.L|R``, in the grip frame; tip at -stick_tip Y).
``detail`` scales the tessellation (0.5 draft, 1.0 default).
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from mvrender.animation.skeleton import Proportions, Skeleton
from mvrender.scene.shapes import (
    MeshPart,
    PartCollector,
    capsule,
    clip_floor,
    ellipsoid,
    frame_from_axes,
    lathe,
    sphere,
    tess,
)


# ================================================================================================
# the mannequin drummer
# ================================================================================================
def _egg(centre, semi_x, semi_z, y_low, y_high, n: int, m: int, widen: float = 0.0) -> trimesh.Trimesh:
    """An egg: an ellipsoid-like solid from centre-y_low to centre+y_high, wider at the top by ``widen``."""
    prof = []
    for a in np.linspace(-0.5 * np.pi, 0.5 * np.pi, m + 1):
        r = math.cos(a) * (1.0 + widen * math.sin(a))
        y = (y_high if a > 0 else y_low) * math.sin(a)
        prof.append((max(r, 0.0), y))
    mesh = lathe(prof, n)
    mesh.vertices = mesh.vertices * [semi_x, 1.0, semi_z] + np.asarray(centre, float)
    return mesh


def _shoe(sole_y: float, heel_z: float, toe_z: float, half_w: float, n: int) -> trimesh.Trimesh:
    """A trainer: a flattened ellipsoid body with a flat sole at ``sole_y`` plus an ankle collar."""
    zc = 0.5 * (heel_z + toe_z)
    hz = 0.5 * (heel_z - toe_z)
    body = ellipsoid([0, sole_y + 0.028, zc], (half_w, 0.05, hz), n)
    v = body.vertices
    # lower the toe box: squash the upper half towards the toe
    t = np.clip((zc - v[:, 2]) / hz, 0.0, 1.0)          # 0 mid, 1 toe
    above = v[:, 1] > sole_y + 0.028
    v[above, 1] = sole_y + 0.028 + (v[above, 1] - sole_y - 0.028) * (1.0 - 0.45 * t[above])
    w = np.clip((v[:, 2] - zc) / hz, 0.0, 1.0)         # narrower heel
    v[:, 0] *= 1.0 - 0.18 * w
    body.vertices = v
    collar = ellipsoid([0, sole_y + 0.065, heel_z - 0.055], (half_w * 0.9, 0.05, 0.06), n)
    return trimesh.util.concatenate([clip_floor(body, sole_y), clip_floor(collar, sole_y)])


def body_meshes(skeleton: Skeleton, detail: float = 1.0) -> list[MeshPart]:
    """A jointed artist's mannequin: each mesh in the local frame of the joint it follows."""
    m = _Mannequin(skeleton, detail)
    m.torso()
    m.neck_and_head()
    for side in ("L", "R"):
        m.arm(side)
    for side in ("L", "R"):
        m.leg(side)
    return m.acc.parts()


class _Mannequin:
    """Collects the mannequin's meshes; lengths scale with the body (``s``: 1 for the reference body)."""

    M, J = "mannequin", "mannequin.joint"

    def __init__(self, skeleton: Skeleton, detail: float):
        p = skeleton.proportions
        self.s = (p.thigh + p.shin + p.pelvis_to_chest + p.chest_to_neck) / (0.45 + 0.44 + 0.28 + 0.24)
        self.names = set(skeleton.names)
        self.offset = {j.name: np.array(j.offset, float) for j in skeleton.joints}
        self.acc = PartCollector()
        self.detail = detail
        self.n = tess(24, detail, 10, 2)
        self.nj = tess(18, detail, 8, 2)
        self.body = tess(6, detail, 3)

    def add(self, part, mat, joint, *meshes):
        if joint in self.names:
            self.acc.add(part, mat, f"joint:{joint}", *meshes)

    def joint_ball(self, joint, r):
        self.add(f"body.joint.{joint}", self.J, joint, sphere([0, 0, 0], r * self.s, self.nj))

    def limb(self, part, joint, child, r0, r1, bulge=0.0):
        s = self.s
        if joint in self.names and child in self.names:
            self.add(part, self.M, joint, capsule([0, 0, 0], self.offset[child], r0 * s, r1 * s, self.n, 4,
                                                  bulge * s, self.body))

    def torso(self) -> None:
        s, n, d, M, J, offset = self.s, self.n, self.detail, self.M, self.J, self.offset
        self.add("body.pelvis", M, "pelvis", _egg([0, -0.012 * s, 0.008 * s], 0.160 * s, 0.112 * s,
                                                   0.082 * s, 0.095 * s, n, tess(12, d, 6, 2), widen=0.05))
        if "chest" not in self.names:
            return
        chest_o = offset["chest"]
        self.add("body.abdomen", M, "spine", _egg(0.5 * chest_o + [0, 0, 0.004 * s], 0.128 * s, 0.092 * s,
                                                  0.5 * chest_o[1] + 0.03 * s, 0.5 * chest_o[1] + 0.02 * s,
                                                  n, tess(12, d, 6, 2), widen=0.08))
        self.add("body.joint.spine", J, "spine", ellipsoid([0, 0, 0], (0.118 * s, 0.045 * s, 0.082 * s), n))
        neck_o = offset.get("neck", np.array([0, 0.24, 0]))
        prof = [(0.0, -0.02), (0.70, 0.0), (0.84, 0.04), (0.95, 0.10), (1.0, 0.15), (0.97, 0.19),
                (0.86, 0.225), (0.62, 0.25), (0.32, 0.262), (0.0, 0.266)]
        ch = lathe([(r, y * neck_o[1] / 0.24) for r, y in prof], n)
        ch.vertices = ch.vertices * [0.172 * s, 1.0, 0.112 * s] + [0, 0, 0.006 * s]
        self.add("body.chest", M, "chest", ch)
        self.add("body.joint.chest", J, "chest", ellipsoid([0, 0, 0], (0.112 * s, 0.04 * s, 0.08 * s), n))

    def neck_and_head(self) -> None:
        s, n, d, M = self.s, self.n, self.detail, self.M
        if "neck" in self.names:
            head_o = self.offset.get("head", np.array([0, 0.09, 0]))
            self.add("body.neck", M, "neck", capsule([0, -0.01 * s, 0.004 * s], head_o, 0.046 * s, 0.042 * s,
                                                     n, 3, 0, 2))
            self.joint_ball("neck", 0.052)
        if "head" not in self.names:
            return
        head = _egg([0, 0.112 * s, 0.008 * s], 0.076 * s, 0.094 * s, 0.118 * s, 0.112 * s, tess(32, d, 12, 2),
                    tess(16, d, 8, 2), widen=0.08)
        nose = ellipsoid([0, 0.088 * s, -0.083 * s], (0.012 * s, 0.021 * s, 0.016 * s), tess(12, d, 6, 2),
                         frame_from_axes([1, 0, 0], [0, math.cos(0.25), -math.sin(0.25)]))
        self.add("body.head", M, "head", head, nose)
        ears = [ellipsoid([sx * 0.074 * s, 0.108 * s, 0.014 * s], (0.010 * s, 0.026 * s, 0.016 * s),
                          tess(10, d, 6, 2)) for sx in (-1, 1)]
        self.add("body.head", M, "head", *ears)
        self.joint_ball("head", 0.040)

    def arm(self, side: str) -> None:
        self.limb(f"body.clavicle.{side}", f"clavicle.{side}", f"shoulder.{side}", 0.046, 0.05)
        self.joint_ball(f"shoulder.{side}", 0.052)
        self.limb(f"body.upperarm.{side}", f"shoulder.{side}", f"elbow.{side}", 0.047, 0.037, 0.006)
        self.joint_ball(f"elbow.{side}", 0.040)
        self.limb(f"body.forearm.{side}", f"elbow.{side}", f"wrist.{side}", 0.038, 0.027, 0.005)
        self.joint_ball(f"wrist.{side}", 0.029)
        if f"grip.{side}" in self.names:
            self.hand(side)

    def hand(self, side: str) -> None:
        """A fist around the grip point, in the grip frame."""
        s, d, nj, sx = self.s, self.detail, self.nj, (-1.0 if side == "L" else 1.0)
        grip = f"grip.{side}"
        hand = self.offset[grip]  # wrist → grip, in the wrist frame
        up = -hand                # grip → wrist, in the grip frame
        hs = np.linalg.norm(hand) / 0.085
        fist = ellipsoid([sx * 0.010 * s, 0.004 * hs, 0.002 * s], (0.034 * s, 0.047 * hs, 0.038 * s), nj)
        palm = ellipsoid(0.55 * up + [sx * 0.006 * s, 0, 0], (0.026 * s, 0.045 * hs, 0.036 * s), nj)
        thumb = capsule([-sx * 0.010 * s, 0.040 * hs, -0.028 * s], [-sx * 0.016 * s, 0.006 * hs, -0.020 * s],
                        0.011 * s, 0.0095 * s, tess(12, d, 6, 2), 3, 0.0, 2)
        knuckles = capsule([sx * 0.004 * s, 0.038 * hs, -0.030 * s],
                           [sx * 0.004 * s, -0.034 * hs, -0.028 * s],
                           0.013 * s, 0.012 * s, tess(12, d, 6, 2), 3, 0.0, 3)
        self.add(f"body.hand.{side}", self.M, grip, fist, palm, thumb, knuckles)

    def leg(self, side: str) -> None:
        self.joint_ball(f"hip.{side}", 0.080)
        self.limb(f"body.thigh.{side}", f"hip.{side}", f"knee.{side}", 0.080, 0.055, 0.008)
        self.joint_ball(f"knee.{side}", 0.057)
        self.limb(f"body.shin.{side}", f"knee.{side}", f"ankle.{side}", 0.053, 0.036, 0.009)
        self.joint_ball(f"ankle.{side}", 0.038)
        ankle, toe = f"ankle.{side}", f"toe.{side}"
        if ankle in self.names and toe in self.names:
            self.add(f"body.shoe.{side}", "shoe", ankle, _shoe(*self.shoe_size(side), self.n))

    def shoe_size(self, side: str) -> tuple[float, float, float, float]:
        """(sole y, heel z, toe z, half width) of a shoe in the ankle frame: the sole at the height of the
        ball of the foot, forwards -Z."""
        s, t = self.s, self.offset[f"toe.{side}"]
        return t[1], 0.075 * s, t[2] - 0.075 * s, 0.048 * s


def shoe_mesh(skeleton: Skeleton, side: str, detail: float = 1.0) -> trimesh.Trimesh:
    """The mannequin's trainer on foot ``side``, in the ankle's frame (the human drummer wears them too)."""
    m = _Mannequin(skeleton, detail)
    return _shoe(*m.shoe_size(side), m.n)


# ================================================================================================
# sticks
# ================================================================================================
def stick_meshes(proportions: Proportions, detail: float = 1.0) -> list[MeshPart]:
    """A pair of tapered hickory sticks with acorn beads, each in its grip frame (tip at -stick_tip Y)."""
    g, t = proportions.stick_grip, proportions.stick_tip
    r_s, r_n = 0.0072, 0.0031
    prof = [(0.0, g)]
    for a in np.linspace(0.5 * np.pi, 0.0, 5)[1:]:
        prof.append((r_s * math.cos(a) * 0.98 + 0.02 * r_s, g - 0.004 * (1.0 - math.sin(a))))
    taper_top = -t + 0.14
    prof.append((r_s, taper_top))
    for u in np.linspace(1.0, 0.0, tess(8, detail, 4) + 1)[1:]:
        prof.append((r_n + (r_s - r_n) * u**1.7, -t + 0.015 + (taper_top + t - 0.015) * u))
    prof += [(0.0038, -t + 0.0128), (0.0046, -t + 0.0100), (0.0048, -t + 0.0070), (0.0043, -t + 0.0035),
             (0.0030, -t + 0.0011), (0.0, -t)]
    mesh = lathe(prof, tess(16, detail, 8, 2))
    return [MeshPart(f"stick.{s}", mesh.copy(), "wood.stick", f"part:stick.{s}") for s in ("L", "R")]
