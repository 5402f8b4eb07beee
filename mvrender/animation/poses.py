"""UP/DOWN poses per (limb, event type), solved by inverse kinematics (beyond the paper's hand-set poses).

DOWN puts the effector (stick tip for a hand, ball of the foot for a foot) on the event's hit point
with a natural stick angle to the surface; UP raises the stick by the profile's stroke height, led by
the wrist. Poses are angles of the limb's chain joints (degrees, the skeleton's convention).
For each DOWN pose we also keep the pseudo-inverse of the effector Jacobian, so a hit point that has
moved (a swinging cymbal, a half-open hi-hat) is reached at run time by a few Newton steps (:func:`reach`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from mvrender.animation.kinematics import euler_matrices, forward_kinematics, rotations, transform_points
from mvrender.animation.kit import FOOTBOARD_DOWN_DEG, FOOTBOARD_UP_DEG, Kit, rotation_x
from mvrender.animation.obstacles import NEAR_MARGIN, SHELL_LIPSCHITZ, Obstacles, Scratch, kit_obstacles
from mvrender.animation.skeleton import ARM_CHAIN, LEG_CHAIN, Proportions, Skeleton, build_skeleton

STROKE_HEIGHT = 0.30        # metres the stick tip rises from DOWN to UP (profile default)
UP_EXTRA_ANGLE = 38.0       # degrees the stick turns upwards from DOWN to UP
FOOT_LIFT = 0.045           # metres the ball of the foot hovers above the resting board in UP
POINT_BLOCK = 4000          # poses per block of _ArmChain.key_points: its temporaries stay under 128 KB
SINK_GROUP = 8              # consecutive poses whose sample points Solver.sinks bounds together (a third of
                            # a clearance segment's checks: close together along its path)


def base_angles(skeleton: Skeleton) -> np.ndarray:
    """(J, 3) the seated idle pose: slight forward lean, arms relaxed, thighs forward, shins down."""
    a = np.zeros((len(skeleton.joints), 3))
    fixed = skeleton.lower == skeleton.upper
    a[fixed] = skeleton.lower[fixed]          # e.g. the stick's angle in the hand (grip)
    idx = skeleton.index
    a[idx("spine")] = (6.0, 0.0, 0.0)
    a[idx("chest")] = (6.0, 0.0, 0.0)
    a[idx("neck")] = (-6.0, 0.0, 0.0)
    a[idx("head")] = (-8.0, 0.0, 0.0)
    for s, sign in (("L", -1.0), ("R", 1.0)):
        a[idx(f"shoulder.{s}")] = (35.0, 18.0 * sign, 0.0)
        a[idx(f"elbow.{s}")] = (70.0, 0.0, 0.0)
        a[idx(f"hip.{s}")] = (85.0, 10.0 * sign, 0.0)
        a[idx(f"knee.{s}")] = (-85.0, 0.0, 0.0)
    return a


def chain_of(limb: str) -> tuple[str, ...]:
    if limb in ("L", "R"):
        return tuple(f"{j}.{limb}" for j in ARM_CHAIN)
    side = "L" if limb == "LF" else "R"
    return tuple(f"{j}.{side}" for j in LEG_CHAIN)


@dataclass
class Pose:
    """One solved pose of a limb chain."""

    angles: np.ndarray              # (len(chain), 3) degrees
    error: float                    # metres, effector to target after the solve
    jac_pinv: np.ndarray | None = None   # (len(chain)*3, 3): d(angles)/d(target), degrees per metre
    edited: bool = False            # set by hand in the pose file (kept when re-solving)


@dataclass
class PoseLibrary:
    """UP and DOWN poses for every (limb, event type) a kit needs, plus head look-at poses."""

    skeleton: Skeleton
    base: np.ndarray                                  # (J, 3)
    down: dict[tuple[str, str], Pose] = field(default_factory=dict)
    up: dict[tuple[str, str], Pose] = field(default_factory=dict)
    head: dict[str, np.ndarray] = field(default_factory=dict)   # type → (2, 3) neck, head angles
    idle: dict[str, np.ndarray] = field(default_factory=dict)   # limb → (len(chain), 3)

    def chain_indices(self, limb: str) -> np.ndarray:
        return np.array([self.skeleton.index(n) for n in chain_of(limb)])


HAND_JOINTS = ("elbow", "wrist", "grip")   # what a hand's sample points follow
ARM_POINTS = (0.35, 0.7, 1.0)              # hand sample points from the elbow (0) to the wrist (1), then the
                                           # middle of the hand and the grip
STICK_POINTS = (0.3, 0.5, 0.65, 0.8, 0.92, 1.0)   # and down the stick, from the grip (0) to the tip (1)
HAND_RADII = np.array([0.035, 0.032, 0.03, 0.04, 0.04] + [0.008] * 6)   # (11,) metres, per sample point
FIRST_STICK_POINT = 5                      # the sample points from here on are the stick's
# the same points as spans between the hand's key points (0 elbow, 1 wrist, 2 grip, 3 stick tip), for
# Solver.sinks: point k = key[SPAN_FROM[k]] + (key[SPAN_TO[k]] - key[SPAN_FROM[k]]) * SPAN_AT[k]
SPAN_FROM = np.array([0, 0, 0, 1, 1] + [2] * len(STICK_POINTS))
SPAN_TO = np.array([1, 1, 1, 2, 2] + [3] * len(STICK_POINTS))
SPAN_AT = np.array([*ARM_POINTS, 0.5, 1.0, *STICK_POINTS])
CLEARANCE = 0.006          # metres kept between a limb or stick and anything it does not play
COLLISION_WEIGHT = 400.0   # residual per metre of penetration (the tip weighs 1000 per metre)


@dataclass(frozen=True)
class _ArmChain:
    """A hand's chain (clavicle, shoulder, elbow, wrist, and the grip that holds the stick) hanging from the
    torso at its base pose, for posing many chain angles at once (``Solver.sinks``)."""

    parent_rot: np.ndarray   # (3, 3) world rotation of the chest, which the clavicle hangs from
    clavicle: np.ndarray     # (3,) world position of the clavicle joint, metres
    offsets: np.ndarray      # (4, 3) shoulder, elbow, wrist, grip offsets in their parents' frames, metres
    stick_axis: np.ndarray   # (3,) the stick's axis (the grip's local Y) in the wrist's frame
    stick_tip: float         # metres from the grip to the stick's tip

    def key_points(self, half: np.ndarray, out: np.ndarray, scratch: "Scratch") -> np.ndarray:
        """The hand's key points (3, 4, M), metres, written to ``out``: elbow, wrist, grip and stick tip (the
        spans between them hold its sample points, SPAN_FROM/TO/AT), for chain angles (3, 4, M): half the
        angles (rx, rz, ry) of each chain joint, radians, poses last. Each product is a vector operation
        over the poses, in equal blocks of up to POINT_BLOCK poses, whose larger arrays live in
        ``scratch``."""
        n = half.shape[-1]
        size = -(-n // -(-n // POINT_BLOCK)) if n else 0
        for a in range(0, n, size):
            self._key_points(half[..., a:a + size], out[..., a:a + size], scratch)
        return out

    def _key_points(self, half: np.ndarray, pts: np.ndarray, scratch: "Scratch") -> None:
        """``key_points`` of one block."""
        n = half.shape[-1]
        local = scratch("local", (4, 3, 3, n))                    # per chain joint, its rotation
        rotations(*_cos_sin(half, scratch), out=local.transpose(1, 2, 0, 3))
        rot, spare, term = scratch("rot", (3, 3, n)), scratch("spare", (3, 3, n)), scratch("term", (3, 3, n))
        np.matmul(self.parent_rot, local[0].reshape(3, -1), out=rot.reshape(3, -1))   # the clavicle's
        shoulder = self.clavicle[:, None] + _rotate(rot, self.offsets[0])
        rot, spare = _compose(rot, local[1], spare, term), rot
        elbow = shoulder + _rotate(rot, self.offsets[1])
        rot, spare = _compose(rot, local[2], spare, term), rot
        wrist = elbow + _rotate(rot, self.offsets[2])
        rot = _compose(rot, local[3], spare, term)
        pts[:, 0], pts[:, 1] = elbow, wrist
        np.add(wrist, _rotate(rot, self.offsets[3]), out=pts[:, 2])
        np.add(pts[:, 2], _rotate(rot, self.stick_axis * -self.stick_tip), out=pts[:, 3])


def _cos_sin(half: np.ndarray, scratch: Scratch) -> tuple[np.ndarray, np.ndarray]:
    """Cosines and sines of twice the half angles ``half`` (radians), by the tangent of the half angle:
    numpy's tan is vectorised, its sin and cos are not (this is four times faster). The results are
    scratch arrays."""
    t, c = scratch("sin", half.shape), scratch("cos", half.shape)
    np.tan(half, out=t)
    np.multiply(t, t, out=c)
    c += 1.0
    np.divide(2.0, c, out=c)        # 2 / (1 + t²)
    t *= c                          # sin = 2t / (1 + t²)
    c -= 1.0                        # cos = (1 − t²) / (1 + t²)
    return c, t


def _rotate(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """rot (3, 3, M) applied to one vector v (3,) → (3, M)."""
    out = None
    for c in (c for c in range(3) if v[c]):
        term = rot[:, c] * v[c]
        out = term if out is None else out + term
    return np.zeros(rot.shape[::2]) if out is None else out


def _compose(a: np.ndarray, b: np.ndarray, out: np.ndarray, term: np.ndarray) -> np.ndarray:
    """Products a @ b of rotations (3, 3, M) each, into ``out`` (term: room for one term)."""
    np.multiply(a[:, 0, None], b[0], out=out)
    out += np.multiply(a[:, 1, None], b[1], out=term)
    out += np.multiply(a[:, 2, None], b[2], out=term)
    return out


class Solver:
    """Damped least-squares IK over one limb chain, torso fixed at the base pose."""

    def __init__(self, skeleton: Skeleton, base: np.ndarray, obstacles: Obstacles | None = None):
        self.sk = skeleton
        self.base = base
        self.obstacles = obstacles
        self.parents = skeleton.parents
        self.offsets = skeleton.offsets
        self.lower, self.upper = skeleton.lower, skeleton.upper
        self.p = skeleton.proportions
        self._arms: dict[str, _ArmChain] = {}
        self._scratch = Scratch()

    def world(self, angles: np.ndarray) -> np.ndarray:
        return forward_kinematics(self.parents, self.offsets, angles[None])[0]

    def effector(self, limb: str, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Effector point and its direction (stick axis tip-wards, or the foot's forward axis)."""
        if limb in ("L", "R"):
            g = world[self.sk.index(f"grip.{limb}")]
            tip = transform_points(g, np.array([0.0, -self.p.stick_tip, 0.0]))
            return tip, -g[:3, 1]
        side = "L" if limb == "LF" else "R"
        toe = world[self.sk.index(f"toe.{side}")]
        ankle = world[self.sk.index(f"ankle.{side}")]
        d = toe[:3, 3] - ankle[:3, 3]
        return toe[:3, 3].copy(), d / np.linalg.norm(d)

    def samples(self, limb: str, world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points along the limb (and stick) for world (..., J, 4, 4) → (..., P, 3), their radii (P,),
        and whether each may touch the piece being struck (P,)."""
        if limb in ("L", "R"):
            return self._hand_samples(*(world[..., self.sk.index(f"{j}.{limb}"), :, :] for j in HAND_JOINTS))
        side = "L" if limb == "LF" else "R"
        hip = world[..., self.sk.index(f"hip.{side}"), :3, 3]
        knee = world[..., self.sk.index(f"knee.{side}"), :3, 3]
        ankle = world[..., self.sk.index(f"ankle.{side}"), :3, 3]
        pts = np.stack([hip + (knee - hip) * 0.7, knee, knee + (ankle - knee) * 0.4,
                        knee + (ankle - knee) * 0.8], -2)
        return pts, np.array([0.06, 0.055, 0.045, 0.04]), np.zeros(4, dtype=bool)

    def _hand_samples(self, elbow: np.ndarray, wrist: np.ndarray, grip: np.ndarray):
        """``samples`` of a hand from the world transforms (..., 4, 4) of its elbow, wrist and grip."""
        e, w, g = elbow[..., :3, 3], wrist[..., :3, 3], grip
        along = -np.array(STICK_POINTS) * self.p.stick_tip   # (6,) down the stick's local Y
        stick = g[..., None, :3, 1] * along[:, None] + g[..., None, :3, 3]
        arm = [e + (w - e) * f for f in ARM_POINTS] + [0.5 * (w + g[..., :3, 3]), g[..., :3, 3]]
        pts = np.concatenate([np.stack(arm, -2), stick], -2)
        may_touch = np.array([False] * 8 + [True] * 3)   # the stick's front part meets its piece
        return pts, HAND_RADII.copy(), may_touch

    def sinks(self, limb: str, chain_angles: np.ndarray, target_pieces: np.ndarray,
              depth: float) -> np.ndarray:
        """Which hand poses sink a sample point more than ``depth`` metres into what they must clear.

        chain_angles  : (N, C, 3) degrees of the hand's chain (the rest of the body at the base pose)
        target_pieces : (N,) the piece each pose strikes ("" for none), or its code (``piece_codes``)
        returns       : (N,) bool, the same as ``penetration(limb, world, target_pieces).max(axis=1) > depth``

        Consecutive poses are bounded together in groups of SINK_GROUP (see ``_sinks``): fastest for poses
        along a path, such as a clearance segment's checks; any order is exact.
        """
        n, n_joints = chain_angles.shape[:2]
        if n == 0:
            return np.zeros(0, dtype=bool)
        g, m = SINK_GROUP, -(-n // SINK_GROUP)
        if m * g > n:  # the last group padded with copies of the last pose
            chain_angles = np.concatenate([chain_angles, np.repeat(chain_angles[-1:], m * g - n, axis=0)])
        half = self._scratch("angles", (3, n_joints, g, m))                 # pose G·g + i at [..., i, G]
        np.multiply(chain_angles.reshape(m, g, n_joints, 3).transpose(3, 2, 1, 0), math.pi / 360.0, out=half)
        return self._sinks(limb, half, np.arange(m) * g, self._targets(target_pieces), n, depth)

    def path_sinks(self, limb: str, start: np.ndarray, end: np.ndarray, lift: np.ndarray, ease: np.ndarray,
                   bump: np.ndarray, target_pieces: np.ndarray, depth: float) -> np.ndarray:
        """``sinks`` for the poses ``start + (end - start) * ease + lift * bump`` along S paths (evaluated
        left to right, as that expression would be), without making them: they go straight to where
        ``_sinks`` wants them, each group of SINK_GROUP checks of a path together.

        start, end, lift : (S, C, 3) degrees of the hand's chain, per path
        ease, bump       : (Q,) where each path is checked
        target_pieces    : (S,) the piece each path's poses strike ("" for none), or its code
        returns          : (S, Q) bool, ``sinks`` of those poses
        """
        n_paths, n_joints = start.shape[:2]
        n_checks, g = len(ease), SINK_GROUP
        target = np.repeat(self._targets(target_pieces), n_checks)
        if n_checks % g or n_paths == 0:
            poses = (start[:, None] + (end - start)[:, None] * ease[:, None, None]
                     + lift[:, None] * bump[:, None, None])
            return self.sinks(limb, poses.reshape(-1, n_joints, 3), target, depth).reshape(n_paths, n_checks)
        # check b·g + i of path s is pose i of group G = b·S + s, at [..., i, b, s]: the paths last
        blocks = n_checks // g
        half = self._scratch("angles", (3, n_joints, g, blocks, n_paths))
        term = self._scratch("lift", half.shape)
        ease, bump = (x.reshape(blocks, g).T[:, :, None] for x in (ease, bump))   # (g, blocks, 1)
        along = lambda x: x.transpose(2, 1, 0)[:, :, None, None]                    # noqa: E731
        np.multiply(along(end - start), ease, out=half)
        half += along(start)
        half += np.multiply(along(lift), bump, out=term)
        half *= math.pi / 360.0
        first = np.add.outer(np.arange(blocks) * g, np.arange(n_paths) * n_checks).ravel()
        out = self._sinks(limb, half.reshape(3, n_joints, g, -1), first, target, n_paths * n_checks, depth)
        return out.reshape(n_paths, n_checks)

    def _targets(self, target_pieces) -> np.ndarray:
        """``piece_codes`` of names (N,), or the codes themselves."""
        target = np.asarray(target_pieces)
        return target if target.dtype.kind in "iu" else self.piece_codes(target)

    def _sinks(self, limb: str, half: np.ndarray, first: np.ndarray, target: np.ndarray, n: int,
               depth: float) -> np.ndarray:
        """``sinks`` of N = ``n`` poses in m groups of g.

        half   : (3, C, g, m) half the chain angles (rx, rz, ry) of pose i of group G at [..., i, G], radians
        first  : (m,) the index of each group's first pose (its others follow it); an index from N on pads
        target : (N,) the code of the piece each pose strikes

        Only the arm is posed (``_ArmChain``), and only the pairs of sample point and obstacle that the
        bounds below cannot rule out are measured. Each sample point's positions in a group lie in a
        sphere (centre c, radius e), and since no point of it is more than ``lipschitz * e`` closer to an
        obstacle than c, a group whose centre is farther than the reach plus that from an obstacle
        (``Obstacles.near`` first, then the distance itself) is clear of it; a point in a group that is
        not, is clear too when it lies far enough from the centre.
        """
        obs, piece_of = self.obstacles, self._piece_codes[1]
        _, n_joints, g, m = half.shape
        i = np.arange(g)
        pose = first[:, None] + i                                            # (m, g)
        target = target.take(pose, mode="clip")                              # padding: the last pose's
        keys = self._arm_chain(limb).key_points(half.reshape(3, n_joints, g * m),
                                                self._scratch("keys", (3, 4, g * m)), self._scratch)
        # per group of one sample point k (index k·m + G): its bounding sphere, about its box, which the
        # boxes of the key points it lies between bound
        grouped = keys.reshape(3, 4, g, m)
        key_lo, key_hi = grouped.min(axis=2), grouped.max(axis=2)          # (3, 4, m)
        # lo, hi: (3, P, m)
        lo = key_lo[:, SPAN_FROM] + (key_lo[:, SPAN_TO] - key_lo[:, SPAN_FROM]) * SPAN_AT[:, None]
        hi = key_hi[:, SPAN_FROM] + (key_hi[:, SPAN_TO] - key_hi[:, SPAN_FROM]) * SPAN_AT[:, None]
        centres = (0.5 * (lo + hi)).reshape(3, -1)                           # (3, P·m)
        spread = 0.5 * np.sqrt(np.einsum("jpm,jpm->pm", hi - lo, hi - lo)).ravel()   # (P·m,) metres
        limit = HAND_RADII + CLEARANCE
        reach = limit - depth                                                # (P,)
        group, obstacle = obs.near(centres.T, np.repeat(reach, m) + SHELL_LIPSCHITZ * spread + NEAR_MARGIN)
        k, grp = np.divmod(group, m)
        # the stick (not the hand) may touch the cylinders of the piece it strikes; no capsule of it counts
        owned = (obstacle >= len(obs.cyl_piece)) | (k >= FIRST_STICK_POINT)
        piece = piece_of.take(obstacle)
        mine = owned & (piece == target.min(axis=1).take(grp)) & (piece == target.max(axis=1).take(grp))
        # less the pairs that are all poses' own
        group, obstacle, owned, k, grp = (x[~mine] for x in (group, obstacle, owned, k, grp))
        d = obs.pair_distances(centres.take(group, axis=1).T, obstacle)
        lipschitz = obs.lipschitz.take(obstacle)
        keep = (d - lipschitz * spread.take(group) < reach.take(k) + NEAR_MARGIN).nonzero()[0]
        # the pairs of each group left, point by point, but those whose distance from the centre leaves
        # them clear by the same bound
        grp = grp.take(keep)
        slot = (grp[:, None] * g + i).ravel()    # [G, i] of each pair's pose
        column = (i * m + grp[:, None]).ravel()  # and its column in a key point's row
        group, obstacle, d, lipschitz, owned, k = (x.take(keep).repeat(g)
                                                   for x in (group, obstacle, d, lipschitz, owned, k))
        keys = keys.reshape(3, -1)
        start = keys.take(SPAN_FROM.take(k) * (g * m) + column, axis=1)
        # at: (3, pairs)
        at = (keys.take(SPAN_TO.take(k) * (g * m) + column, axis=1) - start) * SPAN_AT.take(k) + start
        off = at - centres.take(group, axis=1)
        own = piece_of.take(obstacle) == target.take(slot)
        pose = pose.take(slot)
        left = ((pose < n) & ~(own & owned)
                & (d - lipschitz * np.sqrt(np.einsum("jn,jn->n", off, off))
                   < reach.take(k) + NEAR_MARGIN)).nonzero()[0]
        d = obs.pair_distances(at.take(left, axis=1).T, obstacle.take(left))
        out = np.zeros(n, dtype=bool)
        out[pose.take(left)[limit.take(k.take(left)) - d > depth]] = True
        return out

    def piece_codes(self, names) -> np.ndarray:
        """(N,) int: the code ``sinks`` knows each piece name (N,) by; -1 for one no obstacle belongs to."""
        pieces, which = np.unique(np.asarray(names, dtype=str), return_inverse=True)
        code = {name: i for i, name in enumerate(self._piece_codes[0])}
        return np.array([code.get(x, -1) for x in pieces], dtype=np.int64)[which.ravel()]

    @cached_property
    def _piece_codes(self) -> tuple[list[str], np.ndarray]:
        """The obstacles' piece names, sorted, and the code (index in them) of each obstacle's piece
        (C+K,)."""
        obs = self.obstacles
        names = sorted(set(obs.cyl_piece + obs.cap_piece))
        code = {name: i for i, name in enumerate(names)}
        return names, np.array([code[x] for x in obs.cyl_piece + obs.cap_piece], dtype=np.int64)

    def _arm_chain(self, limb: str) -> "_ArmChain":
        """The hand's chain below the torso at the base pose (kept per hand)."""
        if limb not in self._arms:
            sk = self.sk
            joints = [sk.index(n) for n in chain_of(limb)] + [sk.index(f"grip.{limb}")]
            assert all(self.parents[b] == a for a, b in zip(joints, joints[1:]))
            parent = forward_kinematics(self.parents, self.offsets,
                                        self.base[None])[0][self.parents[joints[0]]]
            self._arms[limb] = _ArmChain(parent[:3, :3],
                                         parent[:3, 3] + parent[:3, :3] @ self.offsets[joints[0]],
                                         self.offsets[joints[1:]],
                                         euler_matrices(self.base[joints[-1]])[:, 1], self.p.stick_tip)
        return self._arms[limb]

    def penetration(self, limb: str, world: np.ndarray, target_piece) -> np.ndarray:
        """How far (metres) each sample point sinks into anything it should stay clear of.

        world: (J, 4, 4) or (N, J, 4, 4); target_piece: the piece being struck ("" for none), one per
        pose when batched. Returns (P,) or (N, P).
        """
        if self.obstacles is None:
            return np.zeros(0)
        single = world.ndim == 3
        world = world[None] if single else world
        n = world.shape[0]
        targets = np.array([target_piece] * n if isinstance(target_piece, str) else list(target_piece),
                           dtype=object)
        pts, radii, may_touch = self.samples(limb, world)            # (N, P, 3)
        P = pts.shape[1]
        d_cyl, d_cap = self.obstacles.distances(pts.reshape(-1, 3))
        d_cyl, d_cap = d_cyl.reshape(n, P, -1), d_cap.reshape(n, P, -1)
        cyl_piece = np.array(self.obstacles.cyl_piece, dtype=object)
        cap_piece = np.array(self.obstacles.cap_piece, dtype=object)
        own_c = (cyl_piece[None, :] == targets[:, None])[:, None, :]          # (N, 1, C)
        own_k = (cap_piece[None, :] == targets[:, None])[:, None, :]
        body = (cap_piece == "")[None, None, :]
        idx = np.arange(P)[None, :, None]
        if limb in ("LF", "RF"):  # legs: the body proxies are the legs themselves
            d_cap = np.where(body, np.inf, d_cap)
        else:
            d_cap = np.where(own_k, np.inf, d_cap)
        # the stick (not the hand) may touch the piece it strikes
        d_cyl = np.where(own_c & (idx >= 5), np.inf, d_cyl)
        d = np.minimum(d_cyl.min(axis=2, initial=np.inf), d_cap.min(axis=2, initial=np.inf))
        out = np.maximum(0.0, radii[None] + CLEARANCE - d)
        return out[0] if single else out

    def solve(self, limb: str, target: np.ndarray, direction: np.ndarray, start: np.ndarray,
              reference: np.ndarray, weights: np.ndarray, dir_weight: float = 2.0,
              target_piece: str = "") -> Pose:
        chain = [self.sk.index(n) for n in chain_of(limb)]
        lo, hi = self.lower[chain].ravel(), self.upper[chain].ravel()
        free = hi > lo
        x0 = np.clip(start[chain].ravel(), lo, hi)[free]
        ref = reference[chain].ravel()[free]
        w = np.repeat(weights, 3)[free]

        def full(x):
            a = self.base.copy()
            flat = a[chain].ravel()
            flat[free] = x
            a[chain] = flat.reshape(len(chain), 3)
            return a

        def residual(x):
            world = self.world(full(x))
            tip, d = self.effector(limb, world)
            return np.concatenate([(tip - target) * 1000.0, (d - direction) * dir_weight,
                                   (x - ref) / 90.0 * w,
                                   self.penetration(limb, world, target_piece) * COLLISION_WEIGHT])

        # imported here: a command that only loads poses skips scipy.optimize's 0.3 s import
        from scipy.optimize import least_squares

        eps = 1e-6
        best = None
        for jitter in (0.0, 15.0, -15.0):
            x_start = np.clip(x0 + jitter * (np.arange(x0.size) % 2 * 2 - 1) * (jitter != 0), lo[free] + eps,
                              hi[free] - eps)
            r = least_squares(residual, x_start, bounds=(lo[free], hi[free]), x_scale=10.0, xtol=1e-10,
                              ftol=1e-10, max_nfev=400)
            tip, _ = self.effector(limb, self.world(full(r.x)))
            err = float(np.linalg.norm(tip - target))
            if best is None or r.cost < best[0]:
                best = (r.cost, r.x, err)
            if err < 1e-4 and jitter == 0.0:
                break
        _, x, err = best
        angles = full(x)[chain]
        return Pose(angles=angles, error=err, jac_pinv=self._jac_pinv(limb, full(x), chain))

    def _jac_pinv(self, limb: str, angles: np.ndarray, chain: list[int]) -> np.ndarray:
        """Damped pseudo-inverse of d(effector)/d(chain angles), degrees per metre: (len*3, 3)."""
        lo, hi = self.lower[chain].ravel(), self.upper[chain].ravel()
        free = np.flatnonzero(hi > lo)
        batch = np.repeat(angles[None], len(free) + 1, axis=0)      # row 0 as it is, then one nudge a row
        batch[np.arange(1, len(free) + 1), np.asarray(chain)[free // 3], free % 3] += 0.01
        worlds = forward_kinematics(self.parents, self.offsets, batch)   # one call for all: 5 ms, not 60
        tips = np.stack([self.effector(limb, w)[0] for w in worlds])
        J = np.zeros((3, len(chain) * 3))
        J[:, free] = ((tips[1:] - tips[0]) / 0.01).T
        # weighted minimum-norm inverse: the clavicle and shoulder move least, the wrist most
        cost = np.repeat(np.array([4.0, 1.5, 1.0, 0.7] if limb in ("L", "R") else [1.5, 1.0, 0.7]), 3)
        Winv = np.diag(1.0 / cost[: len(chain) * 3])
        return Winv @ J.T @ np.linalg.inv(J @ Winv @ J.T + 1e-9 * np.eye(3))


REACH_STEPS = 8            # at most: Newton steps with a contact pose's effector Jacobian
REACH_TOLERANCE = 1e-5     # metres: an effector this close to its target takes no further step


def reach(lib: PoseLibrary, limb: str, pose: Pose, offsets: np.ndarray) -> np.ndarray:
    """Chain angles (N, C, 3) degrees that put the limb's effector (stick tip, ball of the foot) ``offsets``
    (N, 3) metres from where the contact pose ``pose`` puts it: where a hit point has moved (a swinging
    cymbal, the hi-hat top). Newton steps with the pose's effector Jacobian (``jac_pinv``, weighted: the
    wrist moves most, the clavicle least), each from where forward kinematics puts the effector, until it
    is within REACH_TOLERANCE of its target (a first-order step alone misses a swing of a few centimetres
    by millimetres). The rest of the body stays at the base pose, as in a Motion."""
    chain = lib.chain_indices(limb)
    n, C = len(offsets), len(chain)
    effector = _effector_points(lib, limb)
    jac = pose.jac_pinv.T                                          # (3, C·3)
    target = effector(pose.angles[None])[0] + offsets
    angles = pose.angles[None] + (offsets @ jac).reshape(n, C, 3)
    best, best_miss = angles.copy(), np.full(n, np.inf)
    for _ in range(REACH_STEPS):
        miss = target - effector(angles)
        dist = np.sqrt(np.einsum("ij,ij->i", miss, miss))
        better = dist < best_miss
        best[better], best_miss[better] = angles[better], dist[better]
        go = better & (dist > REACH_TOLERANCE)       # (a step that made it worse ends that event's steps)
        if not go.any():
            break
        angles[go] += (miss[go] @ jac).reshape(-1, C, 3)
    return best


def _effector_points(lib: PoseLibrary, limb: str):
    """A function: the limb's chain angles (N, C, 3) degrees → its effector points (N, 3) world metres (the
    stick tip, or the ball of the foot), the rest of the body at the base pose."""
    sk = lib.skeleton
    if limb in ("L", "R"):
        arm, scratch = Solver(sk, lib.base)._arm_chain(limb), Scratch()

        def tips(chain_angles: np.ndarray) -> np.ndarray:
            half = np.ascontiguousarray(chain_angles.transpose(2, 1, 0)) * (math.pi / 360.0)
            return arm.key_points(half, np.empty((3, 4, len(chain_angles))), scratch)[:, 3].T

        return tips
    toe, chain = sk.index(f"toe.{'L' if limb == 'LF' else 'R'}"), lib.chain_indices(limb)

    def balls(chain_angles: np.ndarray) -> np.ndarray:
        full = np.repeat(lib.base[None], len(chain_angles), axis=0)
        full[:, chain] = chain_angles
        return forward_kinematics(sk.parents, sk.offsets, full, joints=[toe])[:, 0, :3, 3]

    return balls


def _stick_direction(kit: Kit, event_type: str, shoulder: np.ndarray, extra_up: float = 0.0) -> np.ndarray:
    """Desired stick axis (towards the tip): along the surface away from the shoulder, tilted into it."""
    hit, n = kit.hit_point(event_type), kit.hit_normal(event_type)
    v = hit - shoulder
    h = v - np.dot(v, n) * n
    h /= np.linalg.norm(h)
    a = math.radians(kit.stick_angle(event_type) - extra_up)
    return math.cos(a) * h - math.sin(a) * n


def _footboard_point(kit: Kit, pedal_name: str, board_deg: float, lift: float = 0.0) -> np.ndarray:
    return kit.footboard_point(pedal_name, board_deg, lift)


def skeleton_for(kit: Kit, proportions: Proportions | None = None,
                 grips: dict[str, str] | None = None) -> Skeleton:
    throne = kit.spec.throne
    return build_skeleton((throne.position[0], throne.height + 0.09, throne.position[1]), proportions, grips)


def solve_library(kit: Kit, proportions: Proportions | None = None, stroke_height: float = STROKE_HEIGHT,
                  grips: dict[str, str] | None = None,
                  keep: dict[tuple[str, str, str], np.ndarray] | None = None) -> PoseLibrary:
    """Solve every DOWN/UP pose a kit needs, plus head look-at poses and idle poses.

    The feet first; the hands then clear the thighs where the legs rest while the hands play (the idle
    poses: the right foot on the kick pedal, the left holding the hi-hat closed), not where the base pose
    puts them.

    keep: hand-edited poses, (table "down"/"up", limb, type) → angles, used instead of solving.
    """
    keep = keep or {}
    sk = skeleton_for(kit, proportions, grips)
    base = base_angles(sk)
    feet = _solve_feet(kit, sk, base, stroke_height)
    solver = Solver(sk, base, kit_obstacles(kit, sk, _seated(sk, base, feet)))
    lib = PoseLibrary(skeleton=sk, base=base)
    world0 = solver.world(base)
    for t, ev in kit.events.items():
        for limb in ev.limbs:
            pair = feet.get((limb, t)) if limb in FEET else _solve_pair(solver, kit, t, limb, stroke_height)
            if pair is None:
                continue
            down, up = pair
            lib.down[(limb, t)] = _kept(solver, keep, "down", limb, t, down, base) or down
            lib.up[(limb, t)] = _kept(solver, keep, "up", limb, t, up, base) or up
        lib.head[t] = look_at_angles(sk, base, world0, kit.hit_point(t))
    _set_idle(lib)
    return lib


FEET = ("LF", "RF")


def _solve_feet(kit: Kit, sk: Skeleton, base: np.ndarray, stroke_height: float,
                seating_only: bool = False) -> dict[tuple[str, str], tuple[Pose, Pose] | None]:
    """(DOWN, UP) of every foot's (limb, event type), in the kit's order (None: no pedal for it); with
    ``seating_only``, of the last one per foot alone: the one ``_seated`` (and ``_set_idle``) rests it on."""
    solver = Solver(sk, base, kit_obstacles(kit, sk, base))
    pairs = [(limb, t) for t, ev in kit.events.items() for limb in ev.limbs if limb in FEET]
    if seating_only:
        pairs = list({limb: (limb, t) for limb, t in pairs}.values())
    return {(limb, t): _solve_pair(solver, kit, t, limb, stroke_height) for limb, t in pairs}


def _seated(sk: Skeleton, base: np.ndarray, feet: dict) -> np.ndarray:
    """The base angles with the legs at their idle poses (as ``_set_idle`` sets them) from ``feet``."""
    angles = base.copy()
    for (limb, _t), pair in feet.items():
        if pair is not None:
            angles[[sk.index(j) for j in chain_of(limb)]] = (pair[1] if limb == "RF" else pair[0]).angles
    return angles


def solve_pose(kit: Kit, limb: str, event_type: str, proportions: Proportions | None = None,
               stroke_height: float = STROKE_HEIGHT,
               grips: dict[str, str] | None = None) -> tuple[Pose, Pose]:
    """The DOWN and UP poses of one (limb, event type), solved as ``solve_library`` solves them (a hand
    edit reverted). KeyError when the kit has no such pose."""
    if event_type not in kit.events or limb not in kit.events[event_type].limbs:
        raise KeyError(f"{kit.name} has no pose for limb {limb} and {event_type}")
    sk = skeleton_for(kit, proportions, grips)
    base = base_angles(sk)
    if limb in FEET:                   # the feet clear the base pose's body, as in solve_library
        pair = _solve_pair(Solver(sk, base, kit_obstacles(kit, sk, base)), kit, event_type, limb,
                           stroke_height)
    else:
        seated = _seated(sk, base, _solve_feet(kit, sk, base, stroke_height, seating_only=True))
        pair = _solve_pair(Solver(sk, base, kit_obstacles(kit, sk, seated)), kit, event_type, limb,
                           stroke_height)
    if pair is None:
        raise KeyError(f"{kit.name} has no pedal for limb {limb} and {event_type}")
    return pair


def _solve_pair(solver: "Solver", kit: Kit, t: str, limb: str,
                stroke_height: float) -> tuple[Pose, Pose] | None:
    """(DOWN, UP) poses of ``limb`` for event type ``t``; None for a foot with no pedal for it."""
    sk, base = solver.sk, solver.base
    chain = [sk.index(n) for n in chain_of(limb)]
    piece = kit.events[t].piece
    if limb in ("L", "R"):
        arm_w = np.array([1.5, 1.0, 0.4, 0.15])      # clavicle, shoulder, elbow, wrist: cost of moving
        up_w = np.array([6.0, 3.0, 1.0, 0.08])        # UP: wrist-led
        shoulder = solver.world(base)[sk.index(f"shoulder.{limb}"), :3, 3]
        target = kit.hit_point(t)
        d = _stick_direction(kit, t, shoulder)
        down = solver.solve(limb, target, d, base, base, arm_w, target_piece=piece)
        up_start = base.copy()
        up_start[chain] = down.angles
        up_target = target + kit.hit_normal(t) * stroke_height
        d_up = _stick_direction(kit, t, shoulder, extra_up=UP_EXTRA_ANGLE)
        up = solver.solve(limb, up_target, d_up, up_start, up_start, up_w, dir_weight=0.6, target_piece=piece)
        return down, up
    found = _pedal_of(kit, t, limb)
    if found is None:
        return None
    pedal_name, _ = found
    board_dir = rotation_x(FOOTBOARD_DOWN_DEG) @ np.array([0.0, -0.35, -1.0])
    board_dir /= np.linalg.norm(board_dir)
    leg_w = np.array([1.0, 0.5, 0.2])
    down = solver.solve(limb, _footboard_point(kit, pedal_name, FOOTBOARD_DOWN_DEG), board_dir,
                        base, base, leg_w, dir_weight=1.0, target_piece=piece)
    start = base.copy()
    start[chain] = down.angles
    up = solver.solve(limb, _footboard_point(kit, pedal_name, FOOTBOARD_UP_DEG, FOOT_LIFT),
                      board_dir, start, start, leg_w, dir_weight=1.0, target_piece=piece)
    return down, up


def _kept(solver: "Solver", keep: dict, table: str, limb: str, t: str, solved: Pose, base: np.ndarray):
    """A hand-edited pose (its contact error measured by FK), or None."""
    angles = keep.get((table, limb, t))
    if angles is None:
        return None
    chain = [solver.sk.index(n) for n in chain_of(limb)]
    full = base.copy()
    full[chain] = angles
    tip, _ = solver.effector(limb, solver.world(full))
    target, _ = solver.effector(limb, solver.world(_with(base, chain, solved.angles)))
    err = float(np.linalg.norm(tip - target)) if table == "down" else solved.error
    return Pose(angles=np.array(angles, dtype=np.float64), error=err,
                jac_pinv=solver._jac_pinv(limb, full, chain) if table == "down" else None, edited=True)


def _with(base: np.ndarray, chain: list[int], angles: np.ndarray) -> np.ndarray:
    full = base.copy()
    full[chain] = angles
    return full


def _set_idle(lib: PoseLibrary) -> None:
    """Idle poses: hands hover over the snare, the right foot rests on the kick pedal, the left foot
    holds the hi-hat closed."""
    for limb in ("L", "R", "LF", "RF"):
        lib.idle[limb] = lib.base[lib.chain_indices(limb)].copy()
    for limb in ("L", "R"):
        if (limb, "SNARE") in lib.up:
            lib.idle[limb] = 0.5 * (lib.up[(limb, "SNARE")].angles + lib.down[(limb, "SNARE")].angles)
    for (limb, t), pose in lib.down.items():
        if limb == "RF":
            lib.idle[limb] = lib.up[(limb, t)].angles.copy()
        elif limb == "LF":
            lib.idle[limb] = pose.angles.copy()


def _pedal_of(kit: Kit, event_type: str, limb: str):
    piece = kit.events[event_type].piece
    for name, pedal in kit.spec.pedals.items():
        if pedal.foot == limb and (pedal.piece == piece or event_type in ("BASS", "HIHATPEDAL")):
            if pedal.piece == piece:
                return name, pedal
    return kit.pedal_for(limb)


def look_at_angles(sk: Skeleton, base: np.ndarray, world: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(2, 3) neck and head angles that turn the face (local -Z) towards ``point``."""
    head = world[sk.index("head"), :3, 3] + np.array([0.0, 0.09, -0.06])   # the eyes
    d = point - head
    yaw = math.degrees(math.atan2(-d[0], -d[2]))
    pitch = math.degrees(math.atan2(d[1], math.hypot(d[0], d[2])))
    neck = base[sk.index("neck")] + np.array([0.4 * pitch + 6.0, 0.0, 0.4 * yaw])
    hd = base[sk.index("head")] + np.array([0.6 * pitch + 8.0, 0.0, 0.6 * yaw])
    out = np.stack([neck, hd])
    lo = np.stack([sk.lower[sk.index("neck")], sk.lower[sk.index("head")]])
    hi = np.stack([sk.upper[sk.index("neck")], sk.upper[sk.index("head")]])
    return np.clip(out, lo, hi)


def assemble_library(kit: Kit, proportions: Proportions | None, grips: dict[str, str] | None,
                     down: dict[tuple[str, str], Pose], up: dict[tuple[str, str], Pose],
                     head: dict[str, np.ndarray]) -> PoseLibrary | None:
    """A library from stored poses (a pose file): the DOWN poses' effector Jacobians are computed again
    and the idle poses set. None when the poses are not exactly the kit's (limb, event type) pairs."""
    if set(down) != {(limb, t) for t, ev in kit.events.items() for limb in ev.limbs
                     if limb in ("L", "R") or _pedal_of(kit, t, limb) is not None}:
        return None
    sk = skeleton_for(kit, proportions, grips)
    base = base_angles(sk)
    lib = PoseLibrary(skeleton=sk, base=base)
    solver = Solver(sk, base)
    for (limb, t), pose in down.items():
        idx = [sk.index(j) for j in chain_of(limb)]
        pose.jac_pinv = solver._jac_pinv(limb, _with(base, idx, pose.angles), idx)
        lib.down[(limb, t)] = pose
    lib.up.update(up)
    lib.head.update(head)
    _set_idle(lib)
    return lib
