"""UP/DOWN poses per (limb, event type), solved by inverse kinematics (beyond the paper's hand-set poses).

DOWN puts the effector (stick tip for a hand, ball of the foot for a foot) on the event's hit point
with a natural stick angle to the surface; UP raises the stick by the profile's stroke height, led by
the wrist. Poses are angles of the limb's chain joints (degrees, the skeleton's convention).
For each DOWN pose we also keep the pseudo-inverse of the effector Jacobian, so a hit point that has
moved (a swinging cymbal, a half-open hi-hat) is reached by a first-order correction at run time.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import tomli_w
from scipy.optimize import least_squares

from mvrender.animation.kinematics import forward_kinematics, transform_points
from mvrender.animation.kit import (cymbal_top, FOOT_BALL_ON_BOARD, FOOTBOARD_DOWN_DEG, FOOTBOARD_LENGTH, FOOTBOARD_UP_DEG, Kit,
                                    rotation_x)
from mvrender.animation.skeleton import ARM_CHAIN, LEG_CHAIN, Proportions, Skeleton, build_skeleton
from mvrender.errors import KitError

STROKE_HEIGHT = 0.30        # metres the stick tip rises from DOWN to UP (profile default)
UP_EXTRA_ANGLE = 38.0       # degrees the stick turns upwards from DOWN to UP
FOOT_LIFT = 0.045           # metres the ball of the foot hovers above the resting board in UP
TIP_TOLERANCE = 0.5e-3      # metres: a solve worse than this is reported
NEAR_MARGIN = 1e-4          # metres added to the bounds of Obstacles.near, for rounding
NEAR_BLOCK = 1024           # points per matrix product in Obstacles.near: products this thin stay on one
                            # BLAS thread, far cheaper than waking a thread pool (on a busy machine above all)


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


def effector_of(limb: str) -> str:
    return {"L": "stick_tip.L", "R": "stick_tip.R", "LF": "foot.L", "RF": "foot.R"}[limb]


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


@dataclass(frozen=True)
class Obstacles:
    """Solid proxies of the kit and the body for the IK (and the checks) to keep out of.

    Drums are solid cylinders below their head plus a hoop ring above it; cymbals are thin shells that
    follow the real lathe profile (``cymbal_top``); stands, the torso and the thighs are capsules.
    Each carries the kit piece it belongs to ("" for the body). Signed distances are vectorised.
    """

    cyl_c: np.ndarray      # (C, 3) centres (on the playing surface)
    cyl_n: np.ndarray      # (C, 3) unit axes
    cyl_r: np.ndarray      # (C, 2) inner, outer radius (inner 0: solid)
    cyl_h: np.ndarray      # (C, 2) extent along the axis from the centre
    cyl_shell: np.ndarray  # (C,) cymbal diameter for a cymbal shell (its profile), 0 for a cylinder
    cyl_piece: tuple[str, ...]
    cap_a: np.ndarray      # (K, 3)
    cap_b: np.ndarray      # (K, 3)
    cap_r: np.ndarray      # (K,)
    cap_piece: tuple[str, ...]

    def distances(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances (P, C) to the cylinders and shells and (P, K) to the capsules, metres."""
        n_cyl, n_all = len(self.cyl_c), len(self.cyl_c) + len(self.cap_a)
        point, obstacle = np.divmod(np.arange(len(pts) * n_all), n_all)
        d = self.pair_distances(pts[point], obstacle).reshape(len(pts), n_all)
        return d[:, :n_cyl], d[:, n_cyl:]

    def pair_distances(self, pts: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
        """Signed distance (N,) of each point (N, 3) to one obstacle (N,) each, metres.

        Obstacles are numbered cylinders and shells first (0..C-1), then capsules (C..C+K-1).
        """
        out = np.empty(len(pts))
        is_cyl = obstacle < len(self.cyl_c)
        cyl, cap = np.flatnonzero(is_cyl), np.flatnonzero(~is_cyl)
        out[cyl] = self._cylinder_distances(np.take(pts, cyl, axis=0), obstacle[cyl])
        out[cap] = self._capsule_distances(np.take(pts, cap, axis=0), obstacle[cap] - len(self.cyl_c))
        return out

    def _cylinder_distances(self, pts: np.ndarray, c: np.ndarray) -> np.ndarray:
        q = pts - np.take(self.cyl_c, c, axis=0)
        h = np.einsum("nj,nj->n", q, np.take(self.cyl_n, c, axis=0))
        rho = np.sqrt(np.maximum(np.einsum("nj,nj->n", q, q) - h * h, 0.0))
        lo, hi = np.take(self.cyl_h[:, 0], c), np.take(self.cyl_h[:, 1], c)
        shell = np.flatnonzero(np.take(self.cyl_shell, c) > 0)
        if len(shell):  # cymbals: the slab follows the lathe profile
            d = self.cyl_shell[c[shell]]
            top = cymbal_top(d, np.minimum(rho[shell], 0.5 * d))
            lo[shell] += top
            hi[shell] += top
        dy = np.abs(h - 0.5 * (lo + hi)) - 0.5 * (hi - lo)
        dx = np.maximum(rho - np.take(self.cyl_r[:, 1], c), np.take(self.cyl_r[:, 0], c) - rho)
        return np.hypot(np.maximum(dx, 0), np.maximum(dy, 0)) + np.minimum(np.maximum(dx, dy), 0)

    def _capsule_distances(self, pts: np.ndarray, k: np.ndarray) -> np.ndarray:
        ab = self.cap_b - self.cap_a
        a, ab_k = np.take(self.cap_a, k, axis=0), np.take(ab, k, axis=0)
        t = np.clip(np.einsum("nj,nj->n", pts - a, ab_k) / np.take(np.sum(ab * ab, -1), k), 0, 1)
        v = pts - (a + t[:, None] * ab_k)
        return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]) - np.take(self.cap_r, k)

    def near(self, pts: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point index, obstacle index) pairs, (N,) each, that may lie closer than ``reach`` (P,) metres.

        pts: (P, 3). Conservative: every pair whose ``pair_distances`` is below the reach is listed (and
        some farther ones). Each obstacle lies in a bounding sphere (centre c, radius R) such that its
        distance is at least (|p - c| - R) / sqrt(2) outside it, so a pair is listed when
        |p - c| < R + sqrt(2) reach; a capsule's pair, in addition, only when the point lies within its
        radius + reach of the capsule's axis line. Each test is one matrix product over all pairs.
        """
        r = np.maximum(np.asarray(reach, dtype=np.float64), 0.0)
        x, y, z = pts.T
        terms = np.empty((13, len(pts)))     # per point: the factors listed in _near_terms
        terms[:3] = pts.T
        terms[3] = 1.0
        np.einsum("pj,pj->p", pts, pts, out=terms[4])
        terms[4] -= 2.0 * r * r
        terms[5] = r
        for row, (u, v) in enumerate(((x, x), (y, y), (z, z), (x, y), (x, z), (y, z), (r, r)), start=6):
            np.multiply(u, v, out=terms[row])
        n_all, n_cyl = len(self.cyl_c) + len(self.cap_a), len(self.cyl_c)
        close = np.empty((len(pts), n_all), dtype=bool)
        for a in range(0, len(pts), NEAR_BLOCK):
            block = close[a:a + NEAR_BLOCK]
            product = terms[:, a:a + NEAR_BLOCK].T @ self._near_terms
            np.less(product[:, :n_all], 0.0, out=block)
            block[:, n_cyl:] &= product[:, n_all:] < 0.0
        return np.divmod(np.flatnonzero(close), n_all)

    @cached_property
    def _near_terms(self) -> np.ndarray:
        """(13, C+2K) per-obstacle factors of ``near``'s tests, for the per-point factors
        [x, y, z, 1, |p|² − 2r², r, x², y², z², xy, xz, yz, r²] of a point p = (x, y, z) with reach r.

        The first C+K columns give |p − c|² − (R + sqrt(2) r)² for each bounding sphere (centre c, radius R);
        the last K give, for each capsule (axis from a along the unit vector u, radius ρ + NEAR_MARGIN),
        |q|² − (q·u)² − (ρ + r)² with q = p − a: the squared distance to the axis line less the reach's.
        """
        centre, radius = self._bounding_spheres
        spheres = np.vstack([-2.0 * centre.T, np.einsum("oj,oj->o", centre, centre) - radius ** 2,
                             np.ones(len(radius)), -2.0 * math.sqrt(2.0) * radius, np.zeros((7, len(radius)))])
        a, ab = self.cap_a, self.cap_b - self.cap_a
        u = ab / np.maximum(np.linalg.norm(ab, axis=-1), 1e-12)[:, None]
        beta = np.einsum("kj,kj->k", a, u)
        rho = self.cap_r + NEAR_MARGIN
        ux, uy, uz = u.T
        lines = np.vstack([(-2.0 * a + 2.0 * beta[:, None] * u).T, np.einsum("kj,kj->k", a, a) - beta ** 2 - rho ** 2,
                           np.zeros(len(a)), -2.0 * rho,
                           1.0 - ux * ux, 1.0 - uy * uy, 1.0 - uz * uz, -2.0 * ux * uy, -2.0 * ux * uz, -2.0 * uy * uz,
                           -np.ones(len(a))])
        return np.hstack([spheres, lines])

    @cached_property
    def _bounding_spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres (C+K, 3) and radii (C+K,), metres, with room for rounding (NEAR_MARGIN).

        A cylinder's distance is at least max(rho - outer radius, |h - mid| - half height) (radial and
        axial coordinates about its slab), which is at least (|p - c| - R) / sqrt(2) outside the sphere
        around the slab; a shell's slab spans its profile, which falls from the bell's top to the edge.
        A capsule's distance is at least |p - c| - R for the sphere around its ends.
        """
        lo, hi = self.cyl_h[:, 0].copy(), self.cyl_h[:, 1].copy()
        shell = self.cyl_shell > 0
        d = self.cyl_shell[shell]
        lo[shell] += cymbal_top(d, 0.5 * d)
        hi[shell] += cymbal_top(d, np.zeros_like(d))
        cyl_centre = self.cyl_c + 0.5 * (lo + hi)[:, None] * self.cyl_n
        cyl_radius = np.hypot(self.cyl_r[:, 1], 0.5 * (hi - lo))
        cap_centre = 0.5 * (self.cap_a + self.cap_b)
        cap_radius = 0.5 * np.linalg.norm(self.cap_b - self.cap_a, axis=-1) + self.cap_r
        return (np.concatenate([cyl_centre, cap_centre]),
                np.concatenate([cyl_radius, cap_radius]) + NEAR_MARGIN)


def kit_obstacles(kit: Kit, skeleton: Skeleton, base: np.ndarray) -> Obstacles:
    cyl: list[tuple] = []
    cap: list[tuple] = []
    for name, pc in kit.pieces.items():
        m = kit.piece_world(name)
        c, n, R = m[:3, 3], m[:3, 1], 0.5 * pc.diameter
        if pc.kind in ("cymbal", "hihat"):
            below = 0.03 if pc.kind == "hihat" else 0.004      # the hi-hat's bottom cymbal sits below
            cyl.append((c, n, (0.0, R), (-below, 0.001), pc.diameter, name))
            if pc.kind == "hihat":  # clutch and pull rod above the top cymbal
                cap.append((c, c + 0.10 * n, 0.014, name))
            if pc.stand:
                cap.append((np.array([c[0], 0.0, c[2]]), c - 0.03 * n, 0.014, name))
        else:
            depth = pc.depth or 0.1
            cyl.append((c, n, (0.0, R + 0.004), (-depth, 0.0), 0.0, name))            # shell under the head
            cyl.append((c, n, (R - 0.006, R + 0.012), (0.0, 0.014), 0.0, name))        # the hoop
            cyl.append((c, n, (0.0, R + 0.012), (-depth - 0.03, -depth), 0.0, name))   # bottom hoop, stand
    world = forward_kinematics(skeleton.parents, skeleton.offsets, base[None])[0]
    at = lambda j: world[skeleton.index(j), :3, 3]  # noqa: E731
    k = skeleton.proportions.thigh / 0.45
    cap.append((at("pelvis"), at("neck") - np.array([0, 0.05, 0]), 0.12 * k, ""))
    for side in ("L", "R"):
        cap.append((at(f"hip.{side}"), at(f"knee.{side}"), 0.085 * k, ""))
    col = lambda rows, i: np.array([r[i] for r in rows], dtype=np.float64)  # noqa: E731
    return Obstacles(col(cyl, 0), col(cyl, 1), col(cyl, 2), col(cyl, 3), col(cyl, 4), tuple(r[5] for r in cyl),
                     col(cap, 0), col(cap, 1), col(cap, 2), tuple(r[3] for r in cap))


HAND_JOINTS = ("elbow", "wrist", "grip")   # what a hand's sample points follow
CLEARANCE = 0.006          # metres kept between a limb or stick and anything it does not play
COLLISION_WEIGHT = 400.0   # residual per metre of penetration (the tip weighs 1000 per metre)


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
        pts = np.stack([hip + (knee - hip) * 0.7, knee, knee + (ankle - knee) * 0.4, knee + (ankle - knee) * 0.8], -2)
        return pts, np.array([0.06, 0.055, 0.045, 0.04]), np.zeros(4, dtype=bool)

    def _hand_samples(self, elbow: np.ndarray, wrist: np.ndarray, grip: np.ndarray):
        """``samples`` of a hand from the world transforms (..., 4, 4) of its elbow, wrist and grip."""
        e, w, g = elbow[..., :3, 3], wrist[..., :3, 3], grip
        along = -np.array([0.3, 0.5, 0.65, 0.8, 0.92, 1.0]) * self.p.stick_tip   # (6,) down the stick's local Y
        stick = g[..., None, :3, 1] * along[:, None] + g[..., None, :3, 3]
        arm = [e + (w - e) * f for f in (0.35, 0.7, 1.0)] + [0.5 * (w + g[..., :3, 3]), g[..., :3, 3]]
        pts = np.concatenate([np.stack(arm, -2), stick], -2)
        radii = np.array([0.035, 0.032, 0.03, 0.04, 0.04] + [0.008] * 6)
        may_touch = np.array([False] * 8 + [True] * 3)   # the stick's front part meets its piece
        return pts, radii, may_touch

    def sinks(self, limb: str, chain_angles: np.ndarray, target_pieces: np.ndarray, depth: float) -> np.ndarray:
        """Which hand poses sink a sample point more than ``depth`` metres into what they must clear.

        chain_angles  : (N, C, 3) degrees of the hand's chain (the rest of the body at the base pose)
        target_pieces : (N,) the piece each pose strikes ("" for none)
        returns       : (N,) bool, the same as ``penetration(limb, world, target_pieces).max(axis=1) > depth``

        Only the arm is posed, and only the pairs of sample point and obstacle that ``Obstacles.near``
        cannot rule out are measured.
        """
        sk, obs = self.sk, self.obstacles
        n = len(chain_angles)
        angles = np.repeat(self.base[None], n, axis=0)
        angles[:, [sk.index(j) for j in chain_of(limb)]] = chain_angles
        arm = forward_kinematics(self.parents, self.offsets, angles,
                                 joints=[sk.index(f"{j}.{limb}") for j in HAND_JOINTS])
        pts, radii, _ = self._hand_samples(arm[:, 0], arm[:, 1], arm[:, 2])       # (N, P, 3)
        n_points = pts.shape[1]
        limit = radii + CLEARANCE
        point, obstacle = obs.near(pts.reshape(-1, 3), np.tile(limit - depth, n))
        pose, k = np.divmod(point, n_points)
        names = sorted(set(obs.cyl_piece + obs.cap_piece))
        code = {name: i for i, name in enumerate(names)}
        piece_of = np.array([code[x] for x in obs.cyl_piece + obs.cap_piece])
        pieces, which = np.unique(np.asarray(target_pieces, dtype=str), return_inverse=True)
        target = np.array([code.get(x, -1) for x in pieces], dtype=np.int64)[which]
        # the stick (not the hand) may touch the cylinders of the piece it strikes; no capsule of it counts
        own = np.take(piece_of, obstacle) == np.take(target, pose)
        keep = np.flatnonzero(~(own & ((obstacle >= len(obs.cyl_piece)) | (k >= 5))))
        point, obstacle, pose, k = point[keep], obstacle[keep], pose[keep], k[keep]
        d = obs.pair_distances(np.take(pts.reshape(-1, 3), point, axis=0), obstacle)
        out = np.zeros(n, dtype=bool)
        out[pose[np.take(limit, k) - d > depth]] = True
        return out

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
        targets = np.array([target_piece] * n if isinstance(target_piece, str) else list(target_piece), dtype=object)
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
        tip0, _ = self.effector(limb, self.world(angles))
        J = np.zeros((3, len(chain) * 3))
        for k in free:
            a = angles.copy()
            a[chain[k // 3], k % 3] += 0.01
            tip, _ = self.effector(limb, self.world(a))
            J[:, k] = (tip - tip0) / 0.01
        # weighted minimum-norm inverse: the clavicle and shoulder move least, the wrist most
        cost = np.repeat(np.array([4.0, 1.5, 1.0, 0.7] if limb in ("L", "R") else [1.5, 1.0, 0.7]), 3)
        Winv = np.diag(1.0 / cost[: len(chain) * 3])
        return Winv @ J.T @ np.linalg.inv(J @ Winv @ J.T + 1e-9 * np.eye(3))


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

    keep: hand-edited poses, (table "down"/"up", limb, type) → angles, used instead of solving.
    """
    keep = keep or {}
    sk = skeleton_for(kit, proportions, grips)
    base = base_angles(sk)
    solver = Solver(sk, base, kit_obstacles(kit, sk, base))
    lib = PoseLibrary(skeleton=sk, base=base)
    world0 = solver.world(base)
    arm_w = np.array([1.5, 1.0, 0.4, 0.15])      # clavicle, shoulder, elbow, wrist: cost of moving
    up_w = np.array([6.0, 3.0, 1.0, 0.08])        # UP: wrist-led
    for t, ev in kit.events.items():
        for limb in ev.limbs:
            if limb in ("L", "R"):
                shoulder = world0[sk.index(f"shoulder.{limb}"), :3, 3]
                target = kit.hit_point(t)
                d = _stick_direction(kit, t, shoulder)
                piece = kit.events[t].piece
                down = solver.solve(limb, target, d, base, base, arm_w, target_piece=piece)
                up_start = base.copy()
                up_start[lib.chain_indices(limb)] = down.angles
                up_target = target + kit.hit_normal(t) * stroke_height
                d_up = _stick_direction(kit, t, shoulder, extra_up=UP_EXTRA_ANGLE)
                up = solver.solve(limb, up_target, d_up, up_start, up_start, up_w, dir_weight=0.6,
                                  target_piece=piece)
            else:
                found = _pedal_of(kit, t, limb)
                if found is None:
                    continue
                pedal_name, _ = found
                board_dir = rotation_x(FOOTBOARD_DOWN_DEG) @ np.array([0.0, -0.35, -1.0])
                board_dir /= np.linalg.norm(board_dir)
                leg_w = np.array([1.0, 0.5, 0.2])
                down = solver.solve(limb, _footboard_point(kit, pedal_name, FOOTBOARD_DOWN_DEG), board_dir,
                                    base, base, leg_w, dir_weight=1.0, target_piece=kit.events[t].piece)
                start = base.copy()
                start[lib.chain_indices(limb)] = down.angles
                up = solver.solve(limb, _footboard_point(kit, pedal_name, FOOTBOARD_UP_DEG, FOOT_LIFT),
                                  board_dir, start, start, leg_w, dir_weight=1.0, target_piece=kit.events[t].piece)
            lib.down[(limb, t)] = _kept(solver, keep, "down", limb, t, down, base) or down
            lib.up[(limb, t)] = _kept(solver, keep, "up", limb, t, up, base) or up
        lib.head[t] = look_at_angles(sk, base, world0, kit.hit_point(t))
    _set_idle(lib)
    return lib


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


# ---- the pose library on disk: poses/<profile>.<kit>.toml (readable, degrees per joint) -----------------
#
# Each pose entry holds its joint angles and ``solved``, a short hash of the angles the solver wrote. An
# entry whose angles no longer match that hash was edited by hand: it is used as it is and kept when the
# library is solved again.

POSES_DIR = Path(__file__).resolve().parents[2] / "poses"
SOLVER_VERSION = "4"


def library_key(kit: Kit, proportions: Proportions, stroke_height: float, grips: dict[str, str]) -> str:
    """Hash of everything a solve depends on: kit geometry and events, body, grips, stroke height, solver."""
    h = hashlib.sha256()
    h.update(kit.spec.model_dump_json(include={"pieces", "events", "pedals", "throne"}).encode())
    h.update(repr((proportions, stroke_height, sorted(grips.items()), SOLVER_VERSION)).encode())
    return h.hexdigest()[:16]


def _angles_hash(angles: list[list[float]]) -> str:
    return hashlib.sha256(repr([[round(x, 5) for x in row] for row in angles]).encode()).hexdigest()[:10]


def library_path(kit: Kit, profile: str, directory: Path | None = None) -> Path:
    return (directory or POSES_DIR) / f"{profile}.{kit.name}.toml"


def save_library(lib: PoseLibrary, kit: Kit, path: Path, key: str, profile: str = "default") -> None:
    doc: dict = {"kit": kit.name, "profile": profile, "key": key,
                 "note": ("solved by `mvrender poses solve`; angles in degrees (rx, rz, ry) per joint. "
                          "Edit any entry's angles by hand: the edit is used and kept when re-solving.")}
    for name, table in (("down", lib.down), ("up", lib.up)):
        doc[name] = {}
        for (limb, t), pose in sorted(table.items()):
            rows = [[round(float(x), 5) for x in pose.angles[k]] for k in range(len(pose.angles))]
            entry = {j: rows[k] for k, j in enumerate(chain_of(limb))}
            entry["error_mm"] = round(pose.error * 1000.0, 4)
            entry["solved"] = "edited" if pose.edited else _angles_hash(rows)
            doc[name][f"{limb}.{t}"] = entry
    doc["head"] = {t: {"neck": [round(float(x), 4) for x in a[0]], "head": [round(float(x), 4) for x in a[1]]}
                   for t, a in sorted(lib.head.items())}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(_dump(doc))
    tmp.replace(path)


def _dump(doc: dict) -> str:
    """TOML with one line per joint, so a pose is easy to read and edit by hand."""
    lines = []
    for k, v in doc.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {tomli_w.dumps({'v': v})[4:].strip()}")
    for section, table in doc.items():
        if not isinstance(table, dict):
            continue
        for key, entry in table.items():
            lines.append(f'\n[{section}."{key}"]')
            for name, value in entry.items():
                if isinstance(value, list):
                    value = "[" + ", ".join(f"{x:.5f}".rstrip("0").rstrip(".") if x else "0.0" for x in value) + "]"
                else:
                    value = tomli_w.dumps({"v": value})[4:].strip()
                lines.append(f'"{name}" = {value}' if "." in name else f"{name} = {value}")
    return "\n".join(lines) + "\n"


def read_library_file(path: Path) -> tuple[dict | None, dict[tuple[str, str, str], np.ndarray]]:
    """(the document or None, hand-edited poses in it)."""
    if not path.exists():
        return None, {}
    try:
        doc = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        raise KitError(f"cannot read the pose library: {exc}", path=path) from None
    edited = {}
    for name in ("down", "up"):
        for k, entry in doc.get(name, {}).items():
            limb, _, t = k.partition(".")
            if limb not in ("L", "R", "LF", "RF"):
                raise KitError(f"unknown limb {limb!r} (L, R, LF, RF)", path=path, field=f"{name}.{k}")
            try:
                rows = [[float(x) for x in entry[j]] for j in chain_of(limb)]
            except (KeyError, TypeError, ValueError) as exc:
                raise KitError(f"expected [rx, rz, ry] degrees for every joint of {limb} ({exc})",
                               path=path, field=f"{name}.{k}") from None
            if any(len(r) != 3 for r in rows):
                raise KitError("expected three angles [rx, rz, ry] per joint", path=path, field=f"{name}.{k}")
            if entry.get("solved") == "edited" or entry.get("solved") != _angles_hash(rows):
                edited[(name, limb, t)] = np.array(rows)
    return doc, edited


def load_library(kit: Kit, path: Path, key: str, proportions: Proportions | None,
                 grips: dict[str, str] | None = None) -> PoseLibrary | None:
    """The stored library if it was solved for exactly these inputs, else None."""
    doc, _ = read_library_file(path)
    if doc is None or doc.get("key") != key:
        return None
    sk = skeleton_for(kit, proportions, grips)
    base = base_angles(sk)
    lib = PoseLibrary(skeleton=sk, base=base)
    solver = Solver(sk, base)
    try:
        for name, table in (("down", lib.down), ("up", lib.up)):
            for k, entry in doc[name].items():
                limb, t = k.split(".", 1)
                chain = chain_of(limb)
                angles = np.array([entry[j] for j in chain], dtype=np.float64)
                pose = Pose(angles=angles, error=entry["error_mm"] / 1000.0, edited=entry.get("solved") == "edited")
                if name == "down":
                    idx = [sk.index(j) for j in chain]
                    pose.jac_pinv = solver._jac_pinv(limb, _with(base, idx, angles), idx)
                table[(limb, t)] = pose
        for t, entry in doc["head"].items():
            lib.head[t] = np.array([entry["neck"], entry["head"]], dtype=np.float64)
    except (KeyError, ValueError, TypeError):
        return None
    if set(lib.down) != {(limb, t) for t, ev in kit.events.items() for limb in ev.limbs
                         if limb in ("L", "R") or _pedal_of(kit, t, limb) is not None}:
        return None
    _set_idle(lib)
    return lib


def pose_library(kit: Kit, profile=None, directory: Path | None = None, *, resolve: bool = False) -> PoseLibrary:
    """The pose library for (kit, profile): loaded from its file, or solved (keeping hand edits) and saved.

    profile: a Profile (see profile.py), or None for the default body, matched grip, default stroke height.
    """
    name = profile.name if profile is not None else "default"
    proportions = profile.proportions if profile is not None else Proportions()
    grips = profile.grips if profile is not None else {"L": "matched", "R": "matched"}
    height = profile.spec.stroke_height if profile is not None else STROKE_HEIGHT
    key = library_key(kit, proportions, height, grips)
    path = library_path(kit, name, directory)
    lib = None if resolve else load_library(kit, path, key, proportions, grips)
    if lib is None:
        _, edited = read_library_file(path)
        lib = solve_library(kit, proportions, height, grips, keep=edited)
        try:
            save_library(lib, kit, path, key, name)
        except OSError:
            pass  # a read-only checkout still renders; it just solves again next time
    return lib
