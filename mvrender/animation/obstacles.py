"""Solid proxies of the kit and the body that sticks and limbs keep out of, and how far a point is from them.

Used by the IK (poses.py) to keep the solved poses clear, and by the stick-clearance pass (clearance.py)
to check the travel between hits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import Kit, cymbal_top
from mvrender.animation.skeleton import Skeleton

NEAR_MARGIN = 1e-4          # metres added to the bounds of Obstacles.near, for rounding
NEAR_BLOCK = 1024           # points per matrix product in Obstacles.near: products this thin stay on one
                            # BLAS thread, far cheaper than waking a thread pool (on a busy machine above all)
SHELL_LIPSCHITZ = 1.5       # metres a shell's distance may change per metre the point moves
                            # (Obstacles.lipschitz)
# the body's proxies, metres for the reference body (scaled with the thigh), fitted to the human drummer
# (scene/human.py), whose belly lies in front of the spine and whose thighs are thicker than the mannequin's
TORSO_RADIUS = 0.12         # two capsules from the pelvis to below the neck ...
TORSO_FORWARD = (0.04, 0.10)   # ... in front of the spine, at the pelvis and below the neck (the chest)
TORSO_HALF_WIDTH = 0.035    # ... one each side of the middle
# each thigh, from its hip (0) to its knee (1): (from, to, radius) capsules, tapered as the seated human's
# thigh is on its upper side (0.12 m from the bone at the middle of the thigh, 0.09 near the knee)
THIGH_CAPSULES = ((0.0, 0.5, 0.11), (0.5, 1.0, 0.10))


class Scratch:
    """Float64 arrays kept from call to call, by name. A fresh numpy array over 128 KB costs more in page
    faults than in the arithmetic on it here (glibc maps and unmaps each one), so the large ones of
    ``Solver.sinks`` are reused. Not for two threads at once."""

    def __init__(self):
        self._arrays: dict[str, np.ndarray] = {}

    def __reduce__(self):
        """Pickled (to a worker process or a Ray actor) as an empty one: the buffers are not shipped, and
        a zero-copy unpickled array would be read-only."""
        return (Scratch, ())

    def __call__(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """An uninitialised array of ``shape`` (contiguous), the same memory each time."""
        size = math.prod(shape)
        if name not in self._arrays or self._arrays[name].size < size:
            self._arrays[name] = np.empty(size)
        return self._arrays[name][:size].reshape(shape)


@dataclass(frozen=True)
class Obstacles:
    """Solid proxies of the kit and the body for the IK (and the checks) to keep out of.

    Drums are solid cylinders below their head plus a hoop ring above it; cymbals are thin shells that
    follow the real lathe profile (``cymbal_top``); stands, the torso (two) and the thighs are capsules.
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
        cyl, cap = is_cyl.nonzero()[0], (~is_cyl).nonzero()[0]
        if len(cyl):
            out[cyl] = self._cylinder_distances(pts.take(cyl, axis=0), obstacle[cyl])
        if len(cap):
            out[cap] = self._capsule_distances(pts.take(cap, axis=0), obstacle[cap] - len(self.cyl_c))
        return out

    def _cylinder_distances(self, pts: np.ndarray, c: np.ndarray) -> np.ndarray:
        q = pts - self.cyl_c.take(c, axis=0)
        h = np.einsum("nj,nj->n", q, self.cyl_n.take(c, axis=0))
        rho = np.sqrt(np.maximum(np.einsum("nj,nj->n", q, q) - h * h, 0.0))
        lo, hi = self.cyl_h[:, 0].take(c), self.cyl_h[:, 1].take(c)
        shell = (self.cyl_shell.take(c) > 0).nonzero()[0]
        if len(shell):  # cymbals: the slab follows the lathe profile
            d = self.cyl_shell[c[shell]]
            top = cymbal_top(d, np.minimum(rho[shell], 0.5 * d))
            lo[shell] += top
            hi[shell] += top
        dy = np.abs(h - 0.5 * (lo + hi)) - 0.5 * (hi - lo)
        dx = np.maximum(rho - self.cyl_r[:, 1].take(c), self.cyl_r[:, 0].take(c) - rho)
        return np.hypot(np.maximum(dx, 0), np.maximum(dy, 0)) + np.minimum(np.maximum(dx, dy), 0)

    def _capsule_distances(self, pts: np.ndarray, k: np.ndarray) -> np.ndarray:
        ab = self.cap_b - self.cap_a
        a, ab_k = self.cap_a.take(k, axis=0), ab.take(k, axis=0)
        t = np.clip(np.einsum("nj,nj->n", pts - a, ab_k) / np.sum(ab * ab, -1).take(k), 0, 1)
        v = pts - (a + t[:, None] * ab_k)
        return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]) - self.cap_r.take(k)

    def near(self, pts: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point index, obstacle index) pairs, (N,) each, that may lie closer than ``reach`` (P,) metres.

        pts: (P, 3). Conservative: every pair whose ``pair_distances`` is below the reach is listed (and
        some farther ones), in obstacle order. Two necessary conditions are tested per pair, each a
        quadratic in the point and its reach, so each is one matrix product over all pairs (``_near_terms``):
        a cylinder's or shell's distance is at least its radial one, rho - R, and its axial one,
        |h - mid| - half (for a shell, the slab that spans its whole profile), so a pair is listed when
        the point lies within R + reach of the axis line and within half + reach of the slab's middle
        plane; a capsule's distance is at least |p - c| - R for the sphere (centre c, radius R) around
        it and its distance to the axis line less its radius, so both must be below the reach.
        """
        reach = np.maximum(np.asarray(reach, dtype=np.float64), 0.0)
        n, n_all = len(pts), len(self.cyl_c) + len(self.cap_a)
        first, second = self._near_terms[:n_all], self._near_terms[n_all:]
        close = np.empty((n_all, n), dtype=bool)            # obstacle-major: each test is a contiguous row
        size = -(-n // -(-n // NEAR_BLOCK)) if n else 0      # equal blocks
        scratch = self._scratch
        for a in range(0, n, size):
            x, y, z = pts[a:a + size].T
            r = reach[a:a + size]
            terms = scratch("terms", (12, len(r)))          # per point: the factors listed in _near_terms
            terms[:3] = x, y, z
            terms[3] = 1.0
            terms[4] = r
            for row, (u, v) in enumerate(((x, x), (y, y), (z, z), (x, y), (x, z), (y, z), (r, r)), start=5):
                np.multiply(u, v, out=terms[row])
            block, product = close[:, a:a + size], scratch("product", (n_all, len(r)))
            np.less(np.matmul(first, terms, out=product), 0.0, out=block)
            block &= np.matmul(second, terms, out=product) < 0.0
        obstacle, point = np.divmod(np.flatnonzero(close), n)
        return point, obstacle

    @cached_property
    def _scratch(self) -> "Scratch":
        return Scratch()

    @cached_property
    def lipschitz(self) -> np.ndarray:
        """(C+K,) how many metres each obstacle's ``pair_distances`` may change per metre its point moves.

        A point within ``e`` metres of another is then at most ``lipschitz * e`` closer to the obstacle.
        Capsules and drum cylinders have exact distances (1). A shell's distance is the rectangle distance
        in (dx, dy) = (rho - R, |h - mid - top(rho)| - half), rho and h the point's radial and axial
        coordinates: (rho, h) changes no faster than the point, and the profile ``cymbal_top`` changes by at
        most 0.5 per metre of rho (the bell's steepest slope is 0.06 pi / 0.4 = 0.47, the bow's 0.07), so
        |d(dx, dy)|² <= drho² + (|dh| + 0.5 |drho|)² <= (2 + 0.5²) (drho² + dh²): SHELL_LIPSCHITZ = 1.5.
        """
        return np.concatenate([np.where(self.cyl_shell > 0, SHELL_LIPSCHITZ, 1.0), np.ones(len(self.cap_a))])

    @cached_property
    def _near_terms(self) -> np.ndarray:
        """(2 (C+K), 12) per-obstacle factors of ``near``'s tests, for the per-point factors
        [x, y, z, 1, r, x², y², z², xy, xz, yz, r²] of a point p = (x, y, z) with reach r: each row is a
        quadratic that is negative where its test passes. All radii carry NEAR_MARGIN, for rounding.

        Rows 0..C+K-1, the first test: for each cylinder or shell (axis through c along the unit n,
        outer radius R) |q|² − (q·n)² − (R + r)² with q = p − c (the squared distance to the axis
        line less the reach's), and for each capsule |p − c|² − (R + r)² for its bounding sphere
        (c, R). Rows C+K.., the second: for each cylinder or shell ((p − c)·n − mid)² − (half + r)²
        for its slab (middle ``mid`` along the axis, half height ``half``), and for each capsule (axis
        from a along the unit u, radius ρ) |q|² − (q·u)² − (ρ + r)² with q = p − a.
        """
        def to_line(a, u, rho):   # |p − a|² − ((p − a)·u)² − (rho + r)², u unit
            beta = np.einsum("kj,kj->k", a, u)
            ux, uy, uz = u.T
            return np.vstack([(-2.0 * a + 2.0 * beta[:, None] * u).T,
                              np.einsum("kj,kj->k", a, a) - beta ** 2 - rho ** 2, -2.0 * rho,
                              1.0 - ux * ux, 1.0 - uy * uy, 1.0 - uz * uz, -2.0 * ux * uy, -2.0 * ux * uz,
                              -2.0 * uy * uz, -np.ones(len(a))])

        def to_plane(n, gamma, half):   # (p·n − gamma)² − (half + r)², n unit
            nx, ny, nz = n.T
            return np.vstack([(-2.0 * gamma[:, None] * n).T, gamma ** 2 - half ** 2, -2.0 * half,
                              nx * nx, ny * ny, nz * nz, 2.0 * nx * ny, 2.0 * nx * nz, 2.0 * ny * nz,
                              -np.ones(len(n))])

        def to_sphere(c, radius):   # |p − c|² − (radius + r)²
            k = len(c)
            return np.vstack([-2.0 * c.T, np.einsum("kj,kj->k", c, c) - radius ** 2, -2.0 * radius,
                              np.ones((3, k)), np.zeros((3, k)), -np.ones(k)])

        mid, half = self._slabs
        cap_centre = 0.5 * (self.cap_a + self.cap_b)
        cap_radius = 0.5 * np.linalg.norm(self.cap_b - self.cap_a, axis=-1) + self.cap_r + NEAR_MARGIN
        ab = self.cap_b - self.cap_a
        u = ab / np.maximum(np.linalg.norm(ab, axis=-1), 1e-12)[:, None]
        first = np.hstack([to_line(self.cyl_c, self.cyl_n, self.cyl_r[:, 1] + NEAR_MARGIN),
                           to_sphere(cap_centre, cap_radius)])
        second = np.hstack([to_plane(self.cyl_n, np.einsum("kj,kj->k", self.cyl_c, self.cyl_n) + mid,
                                     half + NEAR_MARGIN),
                            to_line(self.cap_a, u, self.cap_r + NEAR_MARGIN)])
        return np.ascontiguousarray(np.hstack([first, second]).T)

    @cached_property
    def _slabs(self) -> tuple[np.ndarray, np.ndarray]:
        """Middle and half height (C,) each, metres along the axis from the centre, of each cylinder's
        slab; a shell's spans its profile, which falls from the bell's top to the edge."""
        lo, hi = self.cyl_h[:, 0].copy(), self.cyl_h[:, 1].copy()
        shell = self.cyl_shell > 0
        d = self.cyl_shell[shell]
        lo[shell] += cymbal_top(d, 0.5 * d)
        hi[shell] += cymbal_top(d, np.zeros_like(d))
        return 0.5 * (lo + hi), 0.5 * (hi - lo)


def kit_obstacles(kit: Kit, skeleton: Skeleton, base: np.ndarray) -> Obstacles:
    """The kit's pieces and the body's proxies (torso, thighs) with the body at the angles ``base``
    (J, 3) degrees: the base pose, or the base with the legs where they rest while the hands play."""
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
    spine = world[skeleton.index("spine"), :3, :3]
    low, high = (k * f * -spine[:, 2] for f in TORSO_FORWARD)
    for across in (-TORSO_HALF_WIDTH, TORSO_HALF_WIDTH):   # the torso: in front of the spine, wider than deep
        aside = k * across * spine[:, 0]
        cap.append((at("pelvis") + low + aside, at("neck") - np.array([0, 0.05, 0]) + high + aside,
                    TORSO_RADIUS * k, ""))
    for side in ("L", "R"):
        hip, knee = at(f"hip.{side}"), at(f"knee.{side}")
        for a, b, radius in THIGH_CAPSULES:
            cap.append((hip + a * (knee - hip), hip + b * (knee - hip), radius * k, ""))
    col = lambda rows, i: np.array([r[i] for r in rows], dtype=np.float64)  # noqa: E731
    return Obstacles(col(cyl, 0), col(cyl, 1), col(cyl, 2), col(cyl, 3), col(cyl, 4),
                     tuple(r[5] for r in cyl),
                     col(cap, 0), col(cap, 1), col(cap, 2), tuple(r[3] for r in cap))
