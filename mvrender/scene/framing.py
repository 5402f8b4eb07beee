"""What a shot must show and where it lands in the picture: the subject's bounds over the song, the
nearest camera along a direction that frames them, and projected boxes in image coordinates.

    subject = song_subject(kit, skeleton, motion)     # the kit, head, hands over the whole song
    origin, target = fit_camera(subject.points(("kit", "head")), forward, up, fov, aspect, margin)
    box = image_box(points, to_world, fov, aspect)     # (x0, y0, x1, y1), 0..1, x right, y down

The subject is a set of world points per part (the convex hull of where the part is over the song), so
fitting a camera to it frames every frame of the song at once and the camera does not breathe. Image
coordinates follow the film: 0..1, x to the right, y down; the fov is horizontal (``fov_axis = "x"``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mvrender.animation.kit import (
    BEATER_LENGTH,
    BEATER_RADIUS,
    BEATER_REST_DEG,
    CYMBAL_KINDS,
    FOOTBOARD_DOWN_DEG,
    FOOTBOARD_LENGTH,
    FOOTBOARD_UP_DEG,
    Kit,
    cymbal_top,
    rotation_x,
)
from mvrender.animation.motion import Motion
from mvrender.animation.skeleton import Skeleton
from mvrender.scene.sightlines import Sightlines

SAMPLE_HZ = 10.0          # the Motion is sampled this often over the song (plus every event) for the bounds
HOOP = 0.012              # metres a drum's hoop stands beyond its head's radius
FIST = 0.055              # metres around the grip point that the hand (and the stick's butt) takes
BODY_JOINTS = ("pelvis", "chest", "shoulder.L", "shoulder.R", "elbow.L", "elbow.R", "knee.L", "knee.R")
PARTS = ("kit", "head", "hand.L", "hand.R", "body", "hihat", "pedals")


def _sphere_dirs(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    y = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - y * y)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=1)


@dataclass(frozen=True)
class Head:
    """The head as an ellipsoid in the head joint's frame: ``centre`` (3,) and ``semi`` (3,) metres."""

    centre: np.ndarray
    semi: np.ndarray

    @classmethod
    def of(cls, skeleton: Skeleton, body: str = "mannequin") -> "Head":
        """The head of the body that is rendered ("mannequin" or "human"): the box around its head's
        vertices (the human's: those the head joint moves more than anything else, hair included)."""
        return _head_of(skeleton, body)

    def points(self, head_world: np.ndarray, n: int = 26, scale: float = 1.0) -> np.ndarray:
        """(T·n, 3) world points on the ellipsoid (``scale`` × its size) for head joint transforms
        ``head_world`` (T, 4, 4) or (4, 4)."""
        m = np.asarray(head_world, dtype=np.float64).reshape(-1, 4, 4)
        local = self.centre + scale * self.semi * _sphere_dirs(n)
        return (local @ m[:, :3, :3].transpose(0, 2, 1) + m[:, None, :3, 3]).reshape(-1, 3)


@dataclass(frozen=True)
class Subject:
    """Where the things a shot frames are over a song, as world points (metres) per part:

    kit     : shells (both heads' rims, hoops included) and cymbals (rims, bells, an open hi-hat's lift)
    head    : the head's ellipsoid (``head``) wherever the head joint goes
    hand.L, hand.R : the fists around the grip points
    body    : pelvis, chest, shoulders, elbows, knees
    hihat   : the hi-hat's cymbals; ``pedals``: the kick pedals' footboards and beaters
    Each part is the convex hull's corners of its points over the song (N_part, 3) float64, which frame
    exactly as all of them do (a view frustum is convex).

    head_pose : (4, 4) the head joint at a typical moment of the song (its median place)
    pedals_seen : (N, 3) the points of the pedals that a kick shot must see
    kit, joints : the kit, and each joint's median place over the song (name → (3,)), for the lines of
                  sight (``sightlines``, built when a rig first needs them)
    """

    parts: dict[str, np.ndarray]
    head: Head
    hihat_side: float          # +1: the hi-hat is on the drummer's right (+X), -1 on the left
    head_pose: np.ndarray
    pedals_seen: np.ndarray
    kit: Kit
    joints: dict[str, np.ndarray]

    @cached_property
    def sightlines(self) -> Sightlines:
        """What blocks a camera's view: the kit's meshes and the drummer's limbs (sightlines.py)."""
        return Sightlines(self.kit, self.joints)

    def points(self, names) -> np.ndarray:
        """(N, 3) the points of these parts together."""
        return np.concatenate([self.parts[n] for n in names if len(self.parts.get(n, ()))])

    def sight_points(self, what: str) -> np.ndarray:
        """(N, 3) what a rig must see in clear view: "face" (the front half of the head, a little inside
        its surface) or "pedals"."""
        if what == "pedals":
            return self.pedals_seen
        pts = self.head.points(self.head_pose, n=40, scale=0.85)
        local = (pts - self.head_pose[:3, 3]) @ self.head_pose[:3, :3]
        return pts[local[:, 2] < self.head.centre[2]]      # the face looks along the head's -Z

    @property
    def hihat_hand(self) -> str:
        """The hand on the hi-hat's side of the body (the left for a right-handed kit)."""
        return "hand.L" if self.hihat_side < 0 else "hand.R"


@functools.lru_cache(maxsize=8)
def _head_of(skeleton: Skeleton, body: str) -> Head:
    if body == "human":
        from mvrender.scene.human import HumanBody

        v = HumanBody(skeleton, detail=0.3).joint_vertices("head")
    else:
        from mvrender.scene.body_meshes import body_meshes

        v = np.concatenate([np.asarray(p.mesh.vertices, dtype=np.float64) for p in body_meshes(skeleton, 0.3)
                            if p.attach == "joint:head"])
    lo, hi = v.min(axis=0), v.max(axis=0)
    return Head(0.5 * (lo + hi), 0.5 * (hi - lo))


def subject_times(duration_s: float, event_times: np.ndarray) -> np.ndarray:
    """The times a song's Motion is sampled at for its bounds: every 1/SAMPLE_HZ s and every event."""
    grid = np.arange(0.0, max(float(duration_s), 0.0) + 1e-9, 1.0 / SAMPLE_HZ)
    return np.unique(np.concatenate([grid, np.asarray(event_times, dtype=np.float64)]))


def song_subject(kit: Kit, skeleton: Skeleton, motion: Motion, body: str = "mannequin") -> Subject:
    """The Subject of a song from its kit, its Motion at ``subject_times`` (or any times) and the body
    that is rendered ("mannequin" or "human")."""
    head = Head.of(skeleton, body)
    parts = {"kit": _hull(kit_points(kit)), "hihat": _hull(kit_points(kit, kinds=("hihat",))),
             "pedals": _hull(pedal_points(kit)),
             "head": _hull(head.points(motion.joint("head"), n=14))}
    for side in ("L", "R"):
        parts[f"hand.{side}"] = _hull(hand_points(motion, side))
    names = [j for j in BODY_JOINTS if j in set(motion.joint_names.astype(str))]
    parts["body"] = _hull(np.concatenate([motion.joint(j)[:, :3, 3] for j in names]).astype(np.float64))
    hats = [p.position[0] for p in kit.pieces.values() if p.kind == "hihat"]
    names = [str(n) for n in motion.joint_names]
    places = np.median(motion.joint_world[:, :, :3, 3].astype(np.float64), axis=0)      # (J, 3)
    heads = motion.joint("head").astype(np.float64)
    typical = heads[int(np.argmin(np.linalg.norm(heads[:, :3, 3] - places[names.index("head")], axis=1)))]
    return Subject(parts, head, 1.0 if hats and hats[0] > 0 else -1.0, typical, pedal_points(kit), kit,
                   dict(zip(names, places)))


def hand_points(motion: Motion, side: str) -> np.ndarray:
    """(T·7, 3) the fist around the grip point (±FIST along the world axes) and the wrist, per frame."""
    grip = motion.joint(f"grip.{side}")[:, :3, 3].astype(np.float64)
    wrist = motion.joint(f"wrist.{side}")[:, :3, 3].astype(np.float64)
    offsets = np.vstack([np.eye(3), -np.eye(3)]) * FIST
    return np.concatenate([(grip[:, None] + offsets[None]).reshape(-1, 3), wrist])


def kit_points(kit: Kit, kinds: tuple[str, ...] | None = None, n: int = 24) -> np.ndarray:
    """(N, 3) world points outlining the kit's shells and cymbals at rest (pieces of ``kinds`` only)."""
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.zeros(n), np.sin(a)], axis=1)
    out = []
    for name, pc in kit.pieces.items():
        if kinds is not None and pc.kind not in kinds:
            continue
        m = kit.piece_world(name)
        r = 0.5 * pc.diameter
        if pc.kind in CYMBAL_KINDS:
            lift = pc.open_gap if pc.kind == "hihat" else 0.0
            local = np.concatenate([ring * r + [0.0, cymbal_top(pc.diameter, r), 0.0],
                                    [[0.0, cymbal_top(pc.diameter, 0.0) + lift, 0.0]],
                                    ring * r + [0.0, cymbal_top(pc.diameter, r) + lift, 0.0]])
        else:  # a drum: the batter and the resonant head's hoops (a cowbell: its mouth and its depth)
            depth = pc.depth or 0.5 * pc.diameter
            local = np.concatenate([ring * (r + HOOP), ring * (r + HOOP) - [0.0, depth, 0.0]])
        out.append(local @ m[:3, :3].T + m[:3, 3])
    return np.concatenate(out) if out else np.zeros((0, 3))


def pedal_points(kit: Kit) -> np.ndarray:
    """(N, 3) the kick pedals' footboards (up and down) and beaters (rest to contact), at rest."""
    out = []
    for name, pedal in kit.spec.pedals.items():
        if kit.pieces[pedal.piece].kind != "kick":
            continue
        hinge = kit.footboard_hinge(name)
        for deg in (FOOTBOARD_UP_DEG, FOOTBOARD_DOWN_DEG):
            tip = hinge + rotation_x(deg) @ np.array([0.0, 0.0, -FOOTBOARD_LENGTH])
            out += [hinge + [s * 0.05, 0.0, 0.0] for s in (-1, 1)] + [tip + [s * 0.05, 0.0, 0.0]
                                                                     for s in (-1, 1)]
        axle = kit.beater_axle(pedal.piece)
        for deg in (BEATER_REST_DEG, kit.beater_contact_angle()):
            head = axle + rotation_x(deg) @ np.array([0.0, BEATER_LENGTH, 0.0])
            out += [axle + [s * 0.06, -0.1, 0.0] for s in (-1, 1)]
            out += [head + [dx, dy, 0.0] for dx in (-BEATER_RADIUS, BEATER_RADIUS)
                    for dy in (-BEATER_RADIUS, BEATER_RADIUS)]
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def _hull(points: np.ndarray) -> np.ndarray:
    """The corners of the points' convex hull (all the points when they are too few or flat)."""
    from scipy.spatial import ConvexHull, QhullError

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 5:
        return points
    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return np.unique(points, axis=0)


# -- the camera that frames points ------------------------------------------------------------------------
def camera_axes(forward, up) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, forward) unit vectors of a camera looking along ``forward`` with ``up`` above."""
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, dtype=np.float64))
    r /= np.linalg.norm(r)
    return r, np.cross(r, f), f


def half_extents(fov_deg: float, aspect: float, margin: float = 0.0) -> tuple[float, float]:
    """tan of the half-angles (x, y) that a point may take inside the frame less ``margin`` (a fraction of
    the frame's width and height on each side)."""
    tx = math.tan(math.radians(fov_deg) / 2.0)
    k = 1.0 - 2.0 * margin
    return tx * k, tx / aspect * k


def fit_camera(points: np.ndarray, forward, up, fov_deg: float, aspect: float, margin: float,
               near: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(origin, target): the camera looking along ``forward`` nearest to ``points`` (N, 3) that has them all
    inside the frame less ``margin``, centred; the target is on the view axis at the points' mean depth.

    In the camera's axes a point (a, b, c) is inside when |a − X| ≤ kx·(c − Z) and |b − Y| ≤ ky·(c − Z);
    per axis the tightest camera is closed-form, and the nearer of the two axes binds. Along the other
    axis the camera then slides until the points' picture is centred."""
    r, u, f = camera_axes(forward, up)
    kx, ky = half_extents(fov_deg, aspect, margin)
    p = np.asarray(points, dtype=np.float64)
    a, b, c = p @ r, p @ u, p @ f
    lo_x, hi_x = np.max(a - kx * c), np.min(a + kx * c)
    lo_y, hi_y = np.max(b - ky * c), np.min(b + ky * c)
    Z = min((hi_x - lo_x) / (2 * kx), (hi_y - lo_y) / (2 * ky), float(c.min()) - near)
    X = _centred(a, c - Z, lo_x + kx * Z, hi_x - kx * Z)
    Y = _centred(b, c - Z, lo_y + ky * Z, hi_y - ky * Z)
    origin = X * r + Y * u + Z * f
    return origin, origin + f * (float(c.mean()) - Z)


def _centred(a: np.ndarray, depth: np.ndarray, lo: float, hi: float) -> float:
    """The camera coordinate in [lo, hi] (where every point is inside) at which the points' projections
    a/depth reach as far to one side as to the other (bisection: the difference falls as it grows)."""
    if hi - lo <= 1e-12:
        return 0.5 * (lo + hi)
    for _ in range(48):
        mid = 0.5 * (lo + hi)
        q = (a - mid) / depth
        lo, hi = (mid, hi) if q.max() + q.min() > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def fit_distance(points: np.ndarray, target, forward, up, fov_deg: float, aspect: float,
                 margin: float, near: float = 0.3) -> float:
    """How far back from ``target`` along ``forward`` a camera looking at it must be to frame ``points``."""
    r, u, f = camera_axes(forward, up)
    kx, ky = half_extents(fov_deg, aspect, margin)
    q = np.asarray(points, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    need = np.maximum(np.abs(q @ r) / kx, np.abs(q @ u) / ky) - q @ f
    return float(max(need.max(), near - (q @ f).min()))


# -- where points land in the picture ----------------------------------------------------------------------
def project(points: np.ndarray, to_world: np.ndarray, fov_deg: float, aspect: float):
    """Image coordinates (N, 2) (0..1, x right, y down) and depths (N,) metres of world ``points`` (N, 3)
    seen by a camera ``to_world`` (4, 4) (Mitsuba's: columns left, up, forward, origin)."""
    m = np.asarray(to_world, dtype=np.float64)
    q = (np.asarray(points, dtype=np.float64) - m[:3, 3]) @ m[:3, :3]
    z = q[:, 2]
    tx = math.tan(math.radians(fov_deg) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = 0.5 - 0.5 * q[:, 0] / (z * tx)          # local +X is the picture's left
        y = 0.5 - 0.5 * q[:, 1] / (z * tx / aspect)
    return np.stack([x, y], axis=1), z


def image_box(points: np.ndarray, to_world: np.ndarray, fov_deg: float, aspect: float):
    """[x0, y0, x1, y1] of the points in image coordinates, or None when any is behind the camera."""
    xy, z = project(points, to_world, fov_deg, aspect)
    if not len(z) or np.any(z <= 1e-6):
        return None
    return [float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 0].max()), float(xy[:, 1].max())]


# -- what one frame shows ----------------------------------------------------------------------------------
def frame_boxes(subject: Subject, motion: Motion, frame: int, to_world: np.ndarray, fov_deg: float,
                aspect: float) -> dict[str, list[float] | None]:
    """The image boxes (``image_box``) of the head, both hands and the kit at ``frame`` of ``motion``."""
    one = motion.frames(frame, frame + 1)
    parts = {"head": subject.head.points(one.joint("head")[0]), "hand.L": hand_points(one, "L"),
             "hand.R": hand_points(one, "R"), "kit": subject.parts["kit"]}
    return {name: image_box(pts, to_world, fov_deg, aspect) for name, pts in parts.items()}


def head_visible(scene, origin: np.ndarray, head: Head, head_world: np.ndarray, n: int = 256) -> float:
    """The fraction of the head that nothing hides from a camera at ``origin`` in a loaded Mitsuba scene.

    Rays go from the camera to points a little inside the head's ellipsoid, spread over the half that
    faces the camera. A ray's first hit is the head's own surface when it lies inside the ellipsoid
    grown by 30% (the head, its hair and ears), and the head is hidden along it when the hit is anything
    nearer; a ray that hits nothing before its point is not hidden either.
    """
    import mitsuba as mi

    m = np.asarray(head_world, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    dirs = _sphere_dirs(n)
    local = head.centre + 0.8 * head.semi * dirs
    eye = (o - m[:3, 3]) @ m[:3, :3]                        # the camera in the head's frame
    facing = np.einsum("nj,nj->n", dirs / head.semi, eye - local) > 0
    pts = local[facing] @ m[:3, :3].T + m[:3, 3]
    if not len(pts):
        return 0.0
    d = pts - o
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    if mi.variant().startswith("scalar"):
        t = np.array([float(scene.ray_intersect(mi.Ray3f(mi.Point3f(*o), mi.Vector3f(*v))).t) for v in d])
    else:
        ray = mi.Ray3f(mi.Point3f(*(np.full(len(d), c, dtype=np.float32) for c in o)),
                       mi.Vector3f(*(d[:, k].astype(np.float32) for k in range(3))))
        t = np.array(scene.ray_intersect(ray).t, dtype=np.float64)
    hit = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
    own = np.linalg.norm(((hit - m[:3, 3]) @ m[:3, :3] - head.centre) / head.semi, axis=1) <= 1.3
    hidden = np.isfinite(t) & (t < dist) & ~own
    return float(1.0 - hidden.mean())
