"""The drummer's skeleton: joints, rest offsets, degrees of freedom and limits.

Rest pose: every joint frame is aligned with the world axes (+Y up, drummer faces -Z, right is +X);
a joint's world transform is ``parent_world @ translate(offset) @ rotation(angles)``.
Angles per joint are (rx, rz, ry) in degrees, applied as ``Rx(rx) @ Rz(rz) @ Ry(ry)``: for a limb
bone that hangs along -Y, ry twists about the bone, rz swings it sideways, rx swings it forwards (+)
or backwards (-).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

Limits = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
FREE = ((-180.0, 180.0),) * 3
FIXED = ((0.0, 0.0),) * 3


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str | None
    offset: tuple[float, float, float]          # metres, in the parent's frame
    limits: Limits = FIXED                      # degrees per axis (rx, rz, ry)


@dataclass(frozen=True)
class Proportions:
    """Body measures of the drummer profile, metres (defaults: a ~1.75 m adult)."""

    pelvis_to_chest: float = 0.28
    chest_to_neck: float = 0.24
    neck_length: float = 0.09
    shoulder_half_width: float = 0.18
    upper_arm: float = 0.29
    forearm: float = 0.26
    hand: float = 0.085
    hip_half_width: float = 0.09
    thigh: float = 0.45
    shin: float = 0.44
    foot: float = 0.16
    stick_length: float = 0.406
    stick_grip: float = 0.13          # from the butt to the grip point

    @property
    def stick_tip(self) -> float:
        return self.stick_length - self.stick_grip


GRIP_ANGLES = {  # fixed (rx, rz, ry) of the stick in the hand, degrees; the sign of rz points it inwards
    "matched": (0.0, 0.0, 0.0),
    "traditional": (-15.0, 55.0, 0.0),   # left hand: the stick crosses the palm towards the right
}


def _arm(side: str, p: Proportions, grip: str = "matched") -> list[Joint]:
    s = -1.0 if side == "L" else 1.0
    out = (-25.0, 80.0) if side == "R" else (-80.0, 25.0)   # rz: abduction is +z for R, -z for L
    twist = (-100.0, 100.0)
    return [
        Joint(f"clavicle.{side}", "chest", (s * 0.03, p.chest_to_neck - 0.04, 0.0),
              ((-12.0, 12.0), (-12.0, 12.0) if side == "R" else (-12.0, 12.0), (0.0, 0.0))),
        Joint(f"shoulder.{side}", f"clavicle.{side}", (s * (p.shoulder_half_width - 0.03), 0.0, 0.0),
              ((-40.0, 130.0), out, twist)),
        Joint(f"elbow.{side}", f"shoulder.{side}", (0.0, -p.upper_arm, 0.0),
              ((0.0, 145.0), (0.0, 0.0), (-90.0, 90.0))),
        Joint(f"wrist.{side}", f"elbow.{side}", (0.0, -p.forearm, 0.0),
              ((-75.0, 75.0), (-35.0, 35.0), (0.0, 0.0))),
        Joint(f"grip.{side}", f"wrist.{side}", (0.0, -p.hand, 0.0), _fixed(_grip(grip, side))),
    ]


def _grip(grip: str, side: str) -> tuple[float, float, float]:
    rx, rz, ry = GRIP_ANGLES[grip]
    return (rx, rz if side == "L" else -rz, ry)


def _fixed(angles: tuple[float, float, float]) -> Limits:
    return tuple((a, a) for a in angles)  # type: ignore[return-value]


def _leg(side: str, p: Proportions) -> list[Joint]:
    s = -1.0 if side == "L" else 1.0
    return [
        Joint(f"hip.{side}", "pelvis", (s * p.hip_half_width, -0.02, 0.0),
              ((0.0, 125.0), (-40.0, 40.0), (-40.0, 40.0))),
        Joint(f"knee.{side}", f"hip.{side}", (0.0, -p.thigh, 0.0), ((-150.0, 0.0), (0.0, 0.0), (0.0, 0.0))),
        Joint(f"ankle.{side}", f"knee.{side}", (0.0, -p.shin, 0.0),
              ((-40.0, 50.0), (-15.0, 15.0), (0.0, 0.0))),
        Joint(f"toe.{side}", f"ankle.{side}", (0.0, -0.06, -(p.foot - 0.04)), FIXED),
    ]


@dataclass(frozen=True)
class Skeleton:
    """Joints in topological order (parents before children)."""

    joints: tuple[Joint, ...]
    proportions: Proportions = field(default_factory=Proportions)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def index(self, name: str) -> int:
        return self.names.index(name)

    @property
    def parents(self) -> np.ndarray:
        """(J,) int: parent index, -1 for the root."""
        idx = {j.name: i for i, j in enumerate(self.joints)}
        return np.array([idx[j.parent] if j.parent else -1 for j in self.joints], dtype=np.int64)

    @property
    def offsets(self) -> np.ndarray:
        """(J, 3) float64 rest offsets, metres."""
        return np.array([j.offset for j in self.joints], dtype=np.float64)

    @property
    def lower(self) -> np.ndarray:
        return np.array([[lim[0] for lim in j.limits] for j in self.joints], dtype=np.float64)

    @property
    def upper(self) -> np.ndarray:
        return np.array([[lim[1] for lim in j.limits] for j in self.joints], dtype=np.float64)

    def children(self, name: str) -> list[Joint]:
        return [j for j in self.joints if j.parent == name]


def build_skeleton(root_position: tuple[float, float, float], p: Proportions | None = None,
                   grips: dict[str, str] | None = None) -> Skeleton:
    """The seated drummer's skeleton with its pelvis at ``root_position`` (metres, world).

    grips: per hand "matched" (default) or "traditional" (the stick held across the palm)."""
    p = p or Proportions()
    grips = grips or {}
    joints = [
        Joint("pelvis", None, root_position, ((-10.0, 30.0), (-10.0, 10.0), (-20.0, 20.0))),
        Joint("spine", "pelvis", (0.0, 0.10, 0.0), ((-10.0, 25.0), (-10.0, 10.0), (-25.0, 25.0))),
        Joint("chest", "spine", (0.0, p.pelvis_to_chest - 0.10, 0.0),
              ((-10.0, 25.0), (-10.0, 10.0), (-25.0, 25.0))),
        Joint("neck", "chest", (0.0, p.chest_to_neck, 0.0), ((-30.0, 40.0), (-25.0, 25.0), (-60.0, 60.0))),
        Joint("head", "neck", (0.0, p.neck_length, 0.0), ((-30.0, 40.0), (-25.0, 25.0), (-60.0, 60.0))),
    ]
    for side in ("L", "R"):
        joints += _arm(side, p, grips.get(side, "matched"))
    for side in ("L", "R"):
        joints += _leg(side, p)
    return Skeleton(tuple(joints), p)


ARM_CHAIN = ("clavicle", "shoulder", "elbow", "wrist")
LEG_CHAIN = ("hip", "knee", "ankle")
