"""Procedural geometry (trimesh) for the drum kit (the drummer and the sticks: body_meshes.py).

Every mesh comes as a :class:`MeshPart` whose vertices are in the frame named by ``attach``:

* ``None``                 static world geometry (drums, stands, pedal frames, throne);
* ``"part:<name>"``        a moving kit part: a key of ``kit.rest_parts()`` (``cymbal.<piece>``,
                           ``hihat.top``, ``beater.<pedal>``, ``footboard.<pedal>``)
                           or ``stick.L``/``stick.R`` (the stick, in the frame of the ``grip.L``/``grip.R``
                           joint);
* ``"joint:<joint>"``      rigidly follows that skeleton joint (its local frame; world-aligned at rest).

Part names: ``<drum>.shell|head.batter|head.reso|hoops|hardware|badge`` (+ ``snare.wires|straps``,
``kick.tommount``), ``<cymbal>.cymbal|nut|felt.top`` (moving) and ``<cymbal>.felt.bottom`` (static),
``hihat.top|clutch|clutch.felt`` (moving), ``hihat.bottom|felt.bottom``, ``<piece>.stand`` +
``<piece>.stand.feet`` for everything standing on the floor (``throne`` too, plus ``throne.seat|base``),
``pedal.<pedal>.frame|axle`` (static), ``pedal.<pedal>.footboard|grip`` and
``pedal.<pedal>.beater|beater.head`` (moving). The footboard's top surface is at hinge-local y = 0.029
(the ball of the foot rests 0.03 above the hinge plane, as the pose solver expects).

Conventions follow :mod:`mvrender.animation.kit`: a drum's batter head lies exactly in the piece
frame's y = 0 plane and a cymbal's top surface is exactly ``cymbal_top`` (the hit points lie on the
meshes). All meshes are closed solids (or unions of closed solids) with outward normals.
``detail`` scales the tessellation (0.5 draft, 1.0 default).
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from mvrender.animation.kit import (
    BEATER_LENGTH,
    BEATER_RADIUS,
    CYMBAL_THICKNESS,
    FOOTBOARD_LENGTH,
    FOOTBOARD_UP_DEG,
    ZONE_RADIUS,
    Kit,
    Piece,
    cymbal_top,
)
from mvrender.errors import KitError, SceneError
from mvrender.scene.finishes import SHELL_TILE, cymbal_material, head_materials, needs_uv, shell_material
from mvrender.scene.materials import MATERIALS
from mvrender.scene.shapes import (
    MeshPart,
    PartCollector,
    UVMap,
    apply_point,
    box,
    capsule,
    clip_floor,
    cylinder_profile,
    ellipsoid,
    frame_from_axes,
    lathe,
    matrix4,
    radial,
    rod,
    rot_y_to,
    sphere,
    tess,
    transformed,
    tube,
)


# ================================================================================================
# drums
# ================================================================================================
def _head_profile(R: float, y0: float, s: float) -> list:
    """A drum head (film + collar); playing surface at y0, facing s (+1 up, -1 down)."""
    h = [(0.0, 0.0), (R - 0.002, 0.0), (R + 0.0012, 0.0035), (R + 0.0015, 0.007), (R + 0.0015, 0.016),
         (R + 0.0005, 0.016), (R + 0.0005, 0.0075), (R - 0.0025, 0.0008), (0.0, 0.0008)]
    return [(r, y0 - s * d) for r, d in h]


def _hoop_profile(R: float, y0: float, s: float) -> list:
    """A triple-flanged steel counter hoop around a head at y0 (facing s)."""
    h = [(R + 0.002, 0.018), (R + 0.013, 0.018), (R + 0.013, 0.0145), (R + 0.0055, 0.0145),
         (R + 0.0055, -0.006), (R + 0.0068, -0.0088), (R + 0.0045, -0.0108), (R + 0.0018, -0.0085)]
    return [(r, y0 - s * d) for r, d in h]


def _wood_hoop_profile(R: float, y0: float, s: float) -> list:
    h = [(R + 0.002, 0.030), (R + 0.017, 0.030), (R + 0.019, 0.027), (R + 0.019, -0.003),
         (R + 0.016, -0.007), (R + 0.005, -0.007), (R + 0.002, -0.004)]
    return [(r, y0 - s * d) for r, d in h]


def _lug_count(pc: Piece) -> int:
    if pc.kind == "snare":
        return 10
    if pc.kind == "kick":
        return 10
    return 6 if pc.diameter < 0.33 else (8 if pc.diameter < 0.5 else 10)


def _uv(material: str, kind: str, frame: np.ndarray, size: float, turns: int = 1) -> UVMap | None:
    """A UV map for a part whose material reads texture coordinates (finishes.needs_uv), else None."""
    return UVMap(kind, frame, size, turns) if needs_uv(material) else None


def _shell_uv(material: str, T: np.ndarray, diameter: float) -> UVMap | None:
    """Around a shell: a texture tile per ~SHELL_TILE metres, a whole number of tiles per turn."""
    return _uv(material, "cylinder", T, SHELL_TILE, max(1, round(math.pi * diameter / SHELL_TILE)))


def _drum(acc: PartCollector, kit: Kit, name: str, pc: Piece, detail: float) -> None:
    T = kit.piece_world(name)
    R = 0.5 * pc.diameter
    depth = pc.depth if pc.depth > 0.04 else max(0.08, 0.6 * R)
    kick = pc.kind == "kick"
    n = tess(80, detail, 24, 4)
    nh = tess(8, detail, 4)
    shell_mat = shell_material(pc)
    head_mat, reso_mat = head_materials(kit, name)
    hw = "chrome"
    shell_uv = _shell_uv(shell_mat, T, pc.diameter)

    def put(part, mat, *meshes, uv=None):
        acc.add(f"{name}.{part}", mat, None, *[transformed(m, T) for m in meshes], uv=uv)

    # shell (open tube with wall thickness), heads, hoops
    wall = 0.008 if kick else 0.007
    put("shell", shell_mat, lathe([(R - 0.001 - wall, -depth + 0.005), (R - 0.001, -depth + 0.005),
                                   (R - 0.001, -0.005), (R - 0.001 - wall, -0.005)], n), uv=shell_uv)
    put("head.batter", head_mat, lathe(_head_profile(R, 0.0, 1.0), n))
    reso_frame = T @ matrix4(None, [0.0, -depth, 0.0])
    put("head.reso", reso_mat, lathe(_head_profile(R, -depth, -1.0), n),
        uv=_uv(reso_mat, "planar", reso_frame, R))
    if kick:
        put("hoops", shell_mat, lathe(_wood_hoop_profile(R, 0.0, 1.0), n),
            lathe(_wood_hoop_profile(R, -depth, -1.0), n), uv=shell_uv)
    else:
        put("hoops", hw, lathe(_hoop_profile(R, 0.0, 1.0), n), lathe(_hoop_profile(R, -depth, -1.0), n))

    # lugs and tension rods
    nl = _lug_count(pc)
    lugs, rods = [], []
    double = depth > 0.28
    lug_r = R + (0.012 if kick else 0.006)
    lug_w = 0.014 if kick else 0.0095
    rod_r = R + (0.024 if kick else 0.0095)
    flange = 0.030 if kick else 0.0145
    if double:
        lug_c = [(-0.06, 0.024), (-depth + 0.06, 0.024)]
    else:
        lug_c = [(-0.5 * depth, min(0.034, 0.16 * depth))]
    ne = tess(12, detail, 6, 2)
    for k in range(nl):
        # (the kick's local +Z points at the floor: keep a gap between two lugs there)
        th = 2 * np.pi * (k + (0.0 if kick else 0.5)) / nl
        rot = rot_y_to(th)
        for yc, half in lug_c:
            lugs.append(ellipsoid(radial(th) * lug_r + [0, yc, 0], (lug_w, half, 0.0105), ne, rot))
        top_lug = lug_c[0][0] + lug_c[0][1] * 0.6
        bot_lug = lug_c[-1][0] - lug_c[-1][1] * 0.6
        p = radial(th) * rod_r
        for y_f, y_l, sgn in ((-flange, top_lug, 1.0), (-depth + flange, bot_lug, -1.0)):
            rods.append(rod(p + [0, y_f, 0], p + [0, y_l, 0], 0.0024, nh))
            if kick:   # claw over the hoop + T-rod handle
                cl = radial(th) * (R + 0.02)
                tg = np.array([-math.sin(th), 0.0, math.cos(th)])
                yk = y_f + sgn * 0.034
                rods.append(box((0.012, 0.034, 0.016), cl + [0, y_f + sgn * 0.016, 0], rot))
                rods.append(rod(p + [0, y_f, 0], p + [0, yk, 0], 0.0026, nh))
                rods.append(rod(p + tg * 0.013 + [0, yk, 0], p - tg * 0.013 + [0, yk, 0], 0.0032, nh))
            else:     # tension rod head on the hoop flange
                rods.append(rod(p + [0, y_f, 0], p + [0, y_f + sgn * 0.008, 0], 0.0048, 6))
    put("hardware", hw, *lugs, *rods)
    # a badge facing the audience (away from the drummer: local -Z)
    put("badge", "chrome", ellipsoid(radial(-0.5 * np.pi) * (R - 0.0005) + [0, -0.45 * depth, 0],
                                     (0.0018, 0.014, 0.011), ne, rot_y_to(-0.5 * np.pi)))

    if pc.kind == "snare":
        _snare_side(acc, name, T, R, depth, detail)


def _snare_side(acc: PartCollector, name: str, T: np.ndarray, R: float, depth: float, detail: float) -> None:
    """Snare wires under the resonant head, end plates, strainer and butt plate."""
    y = -depth - 0.0008 - 0.0012
    half = 0.72 * R
    wires = []
    nw = tess(16, detail, 8)
    for z in np.linspace(-0.034, 0.034, nw):
        wires.append(rod([-half, y, z], [half, y, z], 0.0007, 5))
    plates = [box((0.016, 0.002, 0.076), [sx * (half + 0.006), y, 0.0]) for sx in (-1, 1)]
    straps = [box((R + 0.012 - half - 0.014, 0.0012, 0.03),
                  [sx * 0.5 * (half + 0.014 + R + 0.012), y - 0.0004, 0])
              for sx in (-1, 1)]
    strainer = [box((0.014, 0.05, 0.03), [R + 0.010, -0.5 * depth, 0.0]),
                capsule([R + 0.018, -0.5 * depth - 0.018, 0.0], [R + 0.018, -0.5 * depth + 0.03, 0.0],
                        0.004, 0.003, 8, 2),
                box((0.010, 0.06, 0.008), [R + 0.012, -depth + 0.012, 0.0]),
                box((0.010, 0.036, 0.024), [-(R + 0.008), -0.5 * depth, 0.0]),
                box((0.010, 0.06, 0.008), [-(R + 0.010), -depth + 0.012, 0.0])]
    acc.add(f"{name}.wires", "chrome", None, *[transformed(m, T) for m in wires + plates + strainer])
    acc.add(f"{name}.straps", "rubber", None, *[transformed(m, T) for m in straps])


# ================================================================================================
# stands
# ================================================================================================
class _Floor:
    """Footprints already on the floor, so tripod legs can be turned away from them."""

    def __init__(self) -> None:
        self.pts: list[np.ndarray] = []
        self.rad: list[float] = []

    def add(self, xz, r: float) -> None:
        self.pts.append(np.asarray(xz, float)[:2])
        self.rad.append(float(r))

    def add_line(self, a, b, r: float, k: int = 6) -> None:
        a, b = np.asarray(a, float), np.asarray(b, float)
        for t in np.linspace(0.0, 1.0, k):
            self.add(a + t * (b - a), r)

    def layout(self, centre, radius: float, legs: int = 3, clearance: float = 0.015) -> tuple[float, float]:
        """(angle, radius) of a tripod: the full radius if its legs clear the footprints, else the
        best of a few narrower spreads."""
        best = None
        for f in (1.0, 0.9, 0.8, 0.7):
            a, score = self.best_angle(centre, radius * f, legs, score=True)
            if score >= clearance:
                return a, radius * f
            if best is None or score > best[0] + 1e-9:
                best = (score, a, radius * f)
        return best[1], best[2]

    def best_angle(self, centre, radius: float, legs: int = 3, prefer: float | None = None,
                   score: bool = False):
        if not self.pts:
            return (prefer or 0.0, np.inf) if score else (prefer or 0.0)
        P, Rr = np.array(self.pts), np.array(self.rad)
        best, best_a = -np.inf, 0.0
        for a in np.linspace(0.0, 2 * np.pi / legs, 24, endpoint=False):
            score_ = np.inf
            for k in range(legs):
                th = a + 2 * np.pi * k / legs
                d = np.array([math.cos(th), math.sin(th)])
                for t in (0.45, 0.7, 1.0):
                    q = np.asarray(centre, float) + d * radius * t
                    score_ = min(score_, float(np.min(np.linalg.norm(P - q, axis=1) - Rr)))
            if prefer is not None:
                score_ -= 1e-3 * abs(math.remainder(a - prefer, 2 * np.pi / legs))
            if score_ > best + 1e-9:
                best, best_a = score_, a
        return (best_a, best) if score else best_a


def _tripod(acc: PartCollector, name: str, x: float, z: float, collar_y: float, radius: float, angle: float,
            tube_r: float, detail: float, floor: _Floor, leg_r: float = 0.0085, double: bool = False) -> None:
    """Three braced legs from a collar on a vertical tube at (x, z) to rubber feet on the floor."""
    nr = tess(10, detail, 6)
    chrome, rubber = [], []
    low_y = max(0.06, 0.32 * collar_y)
    for y in (collar_y, low_y):
        chrome.append(tube([x, y - 0.018, z], [x, y + 0.018, z], tube_r - 0.001, tube_r + 0.007,
                           tess(20, detail, 10)))
    centre = np.array([x, 0.0, z])
    chrome.append(rod([x, low_y - 0.02, z], [x, collar_y + 0.02, z], tube_r, tess(18, detail, 8)))
    for k in range(3):
        th = angle + 2 * np.pi * k / 3
        d = np.array([math.cos(th), 0.0, math.sin(th)])
        top = centre + [0, collar_y, 0] + d * (tube_r + 0.009)
        foot = centre + d * radius
        foot_top = foot + [0, 0.016, 0]
        offs = [np.zeros(3)]
        if double:
            tang = np.array([-d[2], 0.0, d[0]])
            offs = [tang * 0.011, -tang * 0.011]
        for o in offs:
            chrome.append(rod(top + o, foot_top + o, leg_r, nr))
        chrome.append(sphere(top, leg_r + 0.004, nr))
        mid = top + 0.5 * (foot_top - top)
        chrome.append(rod(centre + [0, low_y, 0] + d * (tube_r + 0.006), mid, 0.0055, nr))
        rubber.append(ellipsoid(foot + [0, 0.016, 0], (0.016, 0.016, 0.016), tess(12, detail, 6)))
        rubber[-1] = clip_floor(rubber[-1])
        floor.add(foot[[0, 2]], 0.03)
    floor.add([x, z], tube_r + 0.03)
    acc.add(f"{name}.stand", "chrome", None, *chrome)
    acc.add(f"{name}.stand.feet", "rubber", None, *rubber)


def _column(acc: PartCollector, name: str, x: float, z: float, y0: float, y1: float, radii,
            detail: float) -> None:
    """Telescoping vertical tubes from y0 to y1 with clamps (wing bolts) at the joins."""
    n = tess(18, detail, 8)
    k = len(radii)
    span = y1 - y0
    cuts = [y0 + span * f for f in np.linspace(0.0, 1.0, k + 1)]
    chrome = []
    for i, r in enumerate(radii):
        a = cuts[i] - (0.0 if i == 0 else 0.05)
        b = cuts[i + 1]
        chrome.append(rod([x, a, z], [x, b, z], r, n))
        if i < k - 1:
            chrome.append(tube([x, b - 0.032, z], [x, b, z], r - 0.001, r + 0.006, n))
            chrome.append(rod([x + r, b - 0.016, z], [x + r + 0.022, b - 0.016, z], 0.0035, 6))
            chrome.append(ellipsoid([x + r + 0.026, b - 0.016, z], (0.004, 0.012, 0.010), 8))
    acc.add(f"{name}.stand", "chrome", None, *chrome)


def _cymbal_felt_stack(acc: PartCollector, name: str, T: np.ndarray, D: float, detail: float,
                       part: str | None, floor: _Floor, stand: bool) -> None:
    """The static stand under a cymbal: cup, bottom felt, tilter rod, tilter, telescoping tubes, tripod."""
    if not stand:
        return
    n = tess(20, detail, 10)
    fr = 0.016
    y_u = float(cymbal_top(D, fr)) - CYMBAL_THICKNESS - 0.0004
    felt = lathe(cylinder_profile(fr, y_u - 0.010, y_u), n)
    acc.add(f"{name}.felt.bottom", "felt", None, transformed(felt, T))
    y_cup = y_u - 0.010
    cup = lathe([(0.0, y_cup - 0.007), (0.007, y_cup - 0.007), (0.022, y_cup), (0.022, y_cup + 0.0015),
                 (0.0, y_cup + 0.0015)], n)
    y_t = y_cup - 0.05
    chrome = [cup, rod([0, y_t, 0], [0, y_u + 0.004, 0], 0.0042, 8),
              rod([-0.018, y_t, 0], [0.018, y_t, 0], 0.012, n),            # tilter hinge (axis local X)
              ellipsoid([0.026, y_t, 0], (0.006, 0.016, 0.013), 8)]        # tilter wing screw
    acc.add(f"{name}.stand", "chrome", None, *[transformed(m, T) for m in chrome])
    tilter = apply_point(T, [0.0, y_t, 0.0])
    x, z = tilter[0], tilter[2]
    top = tilter[1] - 0.006
    collar = min(0.34, 0.38 * top)
    _column(acc, name, x, z, collar - 0.03, top, (0.0125, 0.0105, 0.0088), detail)
    acc.add(f"{name}.stand", "chrome", None, sphere(tilter - [0, 0.004, 0], 0.0115, n))
    angle, radius = floor.layout([x, z], min(0.30, 0.24 + 0.06 * top))
    _tripod(acc, name, x, z, collar, radius, angle, 0.0125, detail, floor)


def _cymbal(acc: PartCollector, kit: Kit, name: str, pc: Piece, detail: float, floor: _Floor) -> None:
    """A cymbal (moving part) on its stand (static)."""
    D = pc.diameter
    part = f"part:cymbal.{name}"
    mat = cymbal_material(pc)
    acc.add(f"{name}.cymbal", mat, part, _cymbal_mesh(D, detail, sections=_sections(mat)),
            uv=_uv(mat, "polar", np.eye(4), 0.5 * D))
    acc.add(f"{name}.nut", "chrome", part, *_cymbal_top_hardware(D, detail))
    y0, y1 = float(cymbal_top(D, 0.014)) - 0.0008, float(cymbal_top(D, 0.0)) + 0.009
    acc.add(f"{name}.felt.top", "felt", part, lathe(cylinder_profile(0.014, y0, y1), tess(20, detail, 10)))
    _cymbal_felt_stack(acc, name, kit.piece_world(name), D, detail, part, floor, pc.stand)


GROOVED_SECTIONS = 128   # around a cymbal with lathe grooves: 80 shows the per-face tangent as facets


def _sections(material: str) -> int:
    return GROOVED_SECTIONS if needs_uv(material) else 80


def _cymbal_mesh(D: float, detail: float, hole: float = 0.0065, mirror_about: float | None = None,
                 gap: float = 0.0, sections: int = 80) -> trimesh.Trimesh:
    """Lathe of ``cymbal_top`` (exact top surface) with thickness CYMBAL_THICKNESS.

    ``mirror_about``: mirror the solid about the plane y = mirror_about (a hi-hat bottom, bell down),
    moved down by ``gap``.
    """
    R = 0.5 * D
    rb = 0.2 * R
    n = tess(sections, detail, 24, 4)
    nb = tess(9, detail, 5)
    bell = list(hole + (rb - hole) * (1 - np.cos(np.linspace(0.0, 0.5 * np.pi, nb + 1))))
    bow = list(np.linspace(rb, R, 3)[1:])
    zones = [R * f for f in ZONE_RADIUS.values() if f * R > hole + 1e-4]
    rs = np.unique(np.round(np.concatenate([bell, bow, zones]), 10))
    rs = rs[(rs >= hole) & (rs <= R)]
    top = np.asarray(cymbal_top(D, rs))
    T = CYMBAL_THICKNESS
    prof = [(r, y) for r, y in zip(rs, top)]
    prof.append((R + 0.4 * T, float(top[-1]) - 0.5 * T))
    prof += [(r, y - T) for r, y in zip(rs[::-1], top[::-1])]
    prof = np.array(prof)
    if mirror_about is not None:
        prof[:, 1] = 2.0 * mirror_about - prof[:, 1] - gap
    return lathe(prof, n)


def _cymbal_top_hardware(D: float, detail: float) -> list:
    y_top = float(cymbal_top(D, 0.0))
    n = tess(16, detail, 8)
    y0 = y_top + 0.009
    return [rod([0, y_top - CYMBAL_THICKNESS - 0.002, 0], [0, y0 + 0.012, 0], 0.0045, 8),
            lathe([(0.0, y0), (0.0085, y0), (0.0085, y0 + 0.011), (0.0, y0 + 0.013)], n),
            ellipsoid([0.0135, y0 + 0.010, 0], (0.007, 0.0085, 0.0022), 10),
            ellipsoid([-0.0135, y0 + 0.010, 0], (0.007, 0.0085, 0.0022), 10)]


def _hihat(acc: PartCollector, kit: Kit, name: str, pc: Piece, detail: float, floor: _Floor) -> None:
    """Top cymbal + clutch + pull rod (moving ``hihat.top``), bottom cymbal bell-down (static), stand."""
    T = kit.piece_world(name)
    D = pc.diameter
    R = 0.5 * D
    part = "part:hihat.top"
    Tc = CYMBAL_THICKNESS
    mat = cymbal_material(pc)
    acc.add(f"{name}.top", mat, part, _cymbal_mesh(D, detail, sections=_sections(mat)),
            uv=_uv(mat, "polar", np.eye(4), R))
    y_top = float(cymbal_top(D, 0.0))
    n = tess(18, detail, 8)
    clutch = [rod([0, -0.14, 0], [0, y_top + 0.075, 0], 0.0032, 8),                  # pull rod
              lathe(cylinder_profile(0.011, y_top + 0.012, y_top + 0.05), n),             # clutch body
              lathe(cylinder_profile(0.0095, y_top + 0.058, y_top + 0.066), 6),           # lock nut
              rod([0.011, y_top + 0.032, 0], [0.024, y_top + 0.032, 0], 0.003, 6),    # thumb screw
              ellipsoid([0.028, y_top + 0.032, 0], (0.004, 0.009, 0.008), 8),
              lathe(cylinder_profile(0.0095, y_top - Tc - 0.017, y_top - Tc - 0.0085), 6)]  # lower nut
    acc.add(f"{name}.clutch", "chrome", part, *clutch)
    acc.add(f"{name}.clutch.felt", "felt", part,
            lathe(cylinder_profile(0.014, float(cymbal_top(D, 0.014)) - 0.0006, y_top + 0.012), n),
            lathe(cylinder_profile(0.014, y_top - Tc - 0.0085, float(cymbal_top(D, 0.0)) - Tc - 0.0004), n))
    # bottom cymbal: the top's underside mirrored about its edge plane, so the two touch at the rim
    y_edge = float(cymbal_top(D, R)) - Tc
    gap = 0.0003
    acc.add(f"{name}.bottom", mat, None,
            transformed(_cymbal_mesh(D, detail, hole=0.0065, mirror_about=y_edge, gap=gap,
                                     sections=_sections(mat)), T),
            uv=_uv(mat, "polar", T, R))
    # lowest point of the bottom cymbal (its bell, pointing down)
    y_seat = 2.0 * y_edge - float(cymbal_top(D, 0.0065)) - gap
    if not pc.stand:
        return
    seat = [lathe([(0.0, y_seat - 0.018), (0.02, y_seat - 0.018), (0.026, y_seat - 0.008),
                   (0.026, y_seat - 0.006), (0.0, y_seat - 0.006)], n),
            lathe(cylinder_profile(0.011, y_seat - 0.05, y_seat - 0.017), n),
            rod([0.011, y_seat - 0.034, 0], [0.03, y_seat - 0.034, 0], 0.004, 6)]
    acc.add(f"{name}.stand", "chrome", None, *[transformed(m, T) for m in seat])
    felt = lathe([(0.0045, y_seat - 0.0065), (0.018, y_seat - 0.0065), (0.018, y_seat - 0.0003),
                  (0.0045, y_seat - 0.0003)], n)
    acc.add(f"{name}.felt.bottom", "felt", None, transformed(felt, T))
    top_pt = apply_point(T, [0.0, y_seat - 0.05, 0.0])
    x, z = top_pt[0], top_pt[2]
    collar = 0.30
    _column(acc, name, x, z, 0.02, top_pt[1] + 0.002, (0.0135, 0.0112), detail)
    angle, radius = floor.layout([x, z], 0.25)
    _tripod(acc, name, x, z, collar, radius, angle, 0.0135, detail, floor)
    acc.add(f"{name}.stand", "chrome", None,
            box((0.04, 0.024, 0.04), [x, 0.012, z]))


def _drum_clearance(kit: Kit, point: np.ndarray, exclude: str) -> float:
    """Approximate distance from a world point to the nearest other drum (shell + hoops)."""
    best = np.inf
    for other, pc in kit.pieces.items():
        if other == exclude or pc.kind not in ("kick", "snare", "tom", "floortom"):
            continue
        T = kit.piece_world(other)
        depth = pc.depth if pc.depth > 0.04 else max(0.08, 0.3 * pc.diameter)
        q = T[:3, :3].T @ (point - T[:3, 3])
        dr = math.hypot(q[0], q[2]) - (0.5 * pc.diameter + 0.02)
        dy = max(q[1] - 0.012, -depth - 0.012 - q[1])
        best = min(best, max(dr, dy))
    return best


def _basket_angle(kit: Kit, name: str, T: np.ndarray, R: float, depth: float) -> float:
    """Turn the basket arms away from other drums (and the snare's strainer and butt plate)."""
    best, best_a = -np.inf, 0.5 * np.pi
    for a in np.radians(np.arange(0.0, 120.0, 5.0)):
        angles = [a + 2 * np.pi * k / 3 for k in range(3)]
        if kit.pieces[name].kind == "snare" and any(
                abs(math.remainder(t, np.pi)) < math.radians(18.0) for t in angles):
            continue
        score = np.inf
        for t in angles:
            for rr, yy in ((0.5 * R, -depth - 0.04), (R + 0.0125, -depth - 0.03), (R + 0.0125, -depth)):
                score = min(score, _drum_clearance(kit, apply_point(T, radial(t) * rr + [0, yy, 0]), name))
        if score > best + 1e-9:
            best, best_a = score, a
    return best_a


def _basket_stand(acc: PartCollector, kit: Kit, name: str, pc: Piece, detail: float, floor: _Floor) -> None:
    """Snare (or tom) stand: tripod, telescoping column, tilter, three-arm basket under the bottom hoop."""
    T = kit.piece_world(name)
    R = 0.5 * pc.diameter
    depth = pc.depth if pc.depth > 0.04 else max(0.08, 0.6 * R)
    n = tess(16, detail, 8)
    hub_y = -depth - 0.05
    local = [lathe(cylinder_profile(0.022, hub_y - 0.008, hub_y + 0.008), n)]
    rubber = []
    base = _basket_angle(kit, name, T, R, depth)
    for k in range(3):
        th = base + 2 * np.pi * k / 3
        d = radial(th)
        a = d * 0.02 + [0, hub_y, 0]
        b = d * (R + 0.0125) + [0, -depth - 0.03, 0]
        c = d * (R + 0.0125) + [0, -depth + 0.004, 0]
        local += [rod(a, b, 0.0055, 8), sphere(b, 0.0065, 8), rod(b, c, 0.0055, 8)]
        rubber.append(capsule(c - [0, 0.018, 0], c + [0, 0.004, 0], 0.0075, 0.0075, 8, 2, body=2))
    acc.add(f"{name}.stand", "chrome", None, *[transformed(m, T) for m in local])
    acc.add(f"{name}.stand.feet", "rubber", None, *[transformed(m, T) for m in rubber])
    hub = apply_point(T, [0.0, hub_y - 0.012, 0.0])
    acc.add(f"{name}.stand", "chrome", None, sphere(hub, 0.014, n))
    x, z = hub[0], hub[2]
    collar = min(0.24, 0.5 * hub[1])
    _column(acc, name, x, z, collar - 0.03, hub[1] - 0.006, (0.0125, 0.0095), detail)
    angle, radius = floor.layout([x, z], 0.23)
    _tripod(acc, name, x, z, collar, radius, angle, 0.0125, detail, floor)


def _floortom_legs(acc: PartCollector, kit: Kit, name: str, pc: Piece, detail: float, floor: _Floor) -> None:
    T = kit.piece_world(name)
    R = 0.5 * pc.diameter
    n = tess(12, detail, 6)
    axis0 = T[:3, 3]
    centre_xz = apply_point(T, [0, -0.5 * pc.depth, 0])[[0, 2]]
    chrome, rubber = [], []
    angle = floor.best_angle(centre_xz, R + 0.06)
    bracket_y = -0.11 if pc.depth > 0.28 else -0.22 * pc.depth
    for k in range(3):
        th = angle + 2 * np.pi * k / 3
        # bracket on the shell, 7 cm under the batter head, in the piece frame
        b_local = radial(th) * (R + 0.012) + [0, bracket_y, 0]
        b = apply_point(T, b_local)
        d = b - axis0
        d[1] = 0.0
        d /= np.linalg.norm(d)
        rot = frame_from_axes(T[:3, :3] @ radial(th), T[:3, 1])
        chrome.append(box((0.022, 0.05, 0.03), b, rot))
        leg_top = b + d * 0.016 + [0, 0.05, 0]
        foot = b + d * 0.05
        foot[1] = 0.0
        chrome.append(rod(leg_top, foot + [0, 0.016, 0], 0.0065, n))
        chrome.append(ellipsoid(b + d * 0.03, (0.005, 0.008, 0.012), 8, frame_from_axes(d, [0, 1, 0])))
        rubber.append(clip_floor(ellipsoid(foot + [0, 0.014, 0], (0.014, 0.016, 0.014), tess(12, detail, 6))))
        floor.add(foot[[0, 2]], 0.03)
    acc.add(f"{name}.stand", "chrome", None, *chrome)
    acc.add(f"{name}.stand.feet", "rubber", None, *rubber)


def _kick_spurs(acc: PartCollector, kit: Kit, name: str, pc: Piece, detail: float, floor: _Floor) -> None:
    T = kit.piece_world(name)
    R = 0.5 * pc.diameter
    c = T[:3, 3]
    z = c[2] - pc.depth + 0.11
    n = tess(12, detail, 6)
    chrome, rubber = [], []
    for sx in (-1.0, 1.0):
        ang = math.radians(35.0)     # below the horizontal
        mount = np.array([c[0] + sx * R * math.cos(ang), c[1] - R * math.sin(ang), z])
        out = np.array([sx * math.cos(ang), -math.sin(ang), 0.0])
        chrome.append(box((0.02, 0.05, 0.04), mount, frame_from_axes(out, [0, 0, 1])))
        foot = np.array([c[0] + sx * (R + 0.10), 0.0, z - 0.06])
        chrome.append(rod(mount + out * 0.012, foot + [0, 0.014, 0], 0.0075, n))
        rubber.append(clip_floor(ellipsoid(foot + [0, 0.014, 0], (0.015, 0.016, 0.015), tess(12, detail, 6))))
        floor.add(foot[[0, 2]], 0.04)
    acc.add(f"{name}.stand", "chrome", None, *chrome)
    acc.add(f"{name}.stand.feet", "rubber", None, *rubber)
    # the shell and hoops come close to the floor across |x - cx| < ~0.45 R
    for x in np.linspace(c[0] - 0.45 * R, c[0] + 0.45 * R, 4):
        floor.add_line([x, c[2] + 0.04], [x, c[2] - pc.depth - 0.04], 0.05, 8)


def _tom_mount(acc: PartCollector, kit: Kit, kick: str, toms: list[str], detail: float) -> None:
    """A tom holder on top of the kick: base block, post, one L-arm with a ball clamp per tom."""
    pk = kit.pieces[kick]
    Tk = kit.piece_world(kick)
    Rk = 0.5 * pk.diameter
    c = Tk[:3, 3]
    xs = [kit.pieces[t].position[0] for t in toms]
    px = float(np.clip(np.mean(xs), c[0] - 0.3 * Rk, c[0] + 0.3 * Rk))
    pz = c[2] - 0.5 * pk.depth
    base = np.array([px, c[1] + math.sqrt(max(Rk**2 - (px - c[0]) ** 2, 0.0)), pz])
    n = tess(16, detail, 8)
    chrome = [box((0.05, 0.03, 0.09), base + [0, 0.006, 0])]
    brackets = []
    for t in toms:
        pt = kit.pieces[t]
        T = kit.piece_world(t)
        Rt = 0.5 * pt.diameter
        depth = pt.depth if pt.depth > 0.04 else 0.6 * Rt
        mid = apply_point(T, [0, -0.55 * depth, 0])
        ax = T[:3, 1]
        v = np.array([px, mid[1], pz]) - mid
        v -= np.dot(v, ax) * ax
        if np.linalg.norm(v) < 1e-6:
            v = -T[:3, 2]
        d = v / np.linalg.norm(v)
        brackets.append((mid + d * (Rt + 0.004), d, ax))
    y_top = max(base[1] + 0.07, min(b[0][1] for b in brackets) - 0.07)
    ptop = np.array([px, y_top, pz])
    chrome.append(rod(base, ptop + [0, 0.02, 0], 0.0115, n))
    chrome.append(tube(ptop - [0, 0.02, 0], ptop + [0, 0.02, 0], 0.011, 0.018, n))
    for b, d, ax in brackets:
        j = b + d * 0.05
        chrome.append(rod(ptop, j, 0.0085, n))
        chrome.append(sphere(j, 0.017, n))
        chrome.append(rod(j, b, 0.008, n))
        chrome.append(box((0.012, 0.06, 0.034), b - d * 0.002, frame_from_axes(d, ax)))
    acc.add(f"{kick}.tommount", "chrome", None, *chrome)


# ================================================================================================
# pedals
# ================================================================================================
def _footboard(acc: PartCollector, pname: str, detail: float, width: float) -> None:
    """The footboard in its hinge frame: board along local -Z, top surface at local y = 0.029."""
    L = FOOTBOARD_LENGTH
    part = f"part:footboard.{pname}"
    board = [box((width, 0.012, L - 0.01), [0, 0.023, -0.5 * (L - 0.01) - 0.01]),
             box((width * 0.6, 0.012, L * 0.7), [0, 0.011, -0.55 * L]),          # stiffener
             rod([-0.5 * width, 0, 0], [0.5 * width, 0, 0], 0.009, tess(12, detail, 6)),
             box((0.5 * width, 0.02, 0.024), [0, 0.009, -0.012]),
             box((0.02, 0.018, 0.016), [0, 0.012, -L + 0.012])]                  # strap block
    acc.add(f"pedal.{pname}.footboard", "chrome", part, *board)
    acc.add(f"pedal.{pname}.grip", "rubber", part,
            box((width * 0.8, 0.002, L * 0.55), [0, 0.0295, -0.55 * L]))


def _kick_pedal(acc: PartCollector, kit: Kit, pname: str, detail: float, floor: _Floor) -> None:
    pedal = kit.spec.pedals[pname]
    pc = kit.pieces[pedal.piece]
    hinge = kit.footboard_hinge(pname)
    axle = kit.beater_axle(pedal.piece)
    x = pedal.x
    z_front = pc.position[2]
    n = tess(12, detail, 6)
    _footboard(acc, pname, detail, 0.085)
    z_heel, z_post, z_clamp = hinge[2] + 0.08, axle[2] - 0.045, z_front - 0.02
    dark = [box((0.12, 0.006, z_heel - z_post), [x, 0.003, 0.5 * (z_heel + z_post)]),
            box((0.09, hinge[1] + 0.02, 0.07), [x, 0.5 * (hinge[1] + 0.02), hinge[2] + 0.045]),
            box((0.08, 0.005, z_post - z_clamp), [x, 0.0025, 0.5 * (z_post + z_clamp)]),
            box((0.05, 0.028, 0.012), [x, 0.014, z_front + 0.012])]                # hoop clamp jaw
    chrome = [rod([x - 0.045, hinge[1], hinge[2]], [x + 0.045, hinge[1], hinge[2]], 0.0095, n)]
    for sx in (-1.0, 1.0):
        chrome.append(box((0.014, axle[1] + 0.01, 0.024), [x + sx * 0.052, 0.5 * (axle[1] + 0.01), axle[2]]))
        chrome.append(rod([x + sx * 0.045, axle[1], axle[2]], [x + sx * 0.064, axle[1], axle[2]], 0.015, n))
    chrome.append(rod([x - 0.064, axle[1], axle[2]], [x + 0.064, axle[1], axle[2]], 0.0055, n))
    chrome.append(rod([x + 0.026, axle[1], axle[2]], [x + 0.036, axle[1], axle[2]], 0.024,
                      tess(20, detail, 10)))
    acc.add(f"pedal.{pname}.frame", "metal.black", None, *dark)
    acc.add(f"pedal.{pname}.axle", "chrome", None, *chrome)
    # the beater (moving): hub on the axle, shaft along local +Y, felt head centred at (0, L, 0)
    part = f"part:beater.{pname}"
    acc.add(f"pedal.{pname}.beater", "chrome", part,
            rod([-0.011, 0, 0], [0.011, 0, 0], 0.012, n),
            rod([0, 0.0, 0], [0, BEATER_LENGTH, 0], 0.0042, 8),
            rod([-0.0035, BEATER_LENGTH - BEATER_RADIUS * 0.4, 0],
                [0.0035, BEATER_LENGTH - BEATER_RADIUS * 0.4, 0], 0.008, 8))
    w = 0.028
    rb = BEATER_RADIUS
    head = lathe([(0.0, -w), (rb - 0.006, -w), (rb - 0.0015, -w + 0.002), (rb, -w + 0.007), (rb, w - 0.007),
                  (rb - 0.0015, w - 0.002), (rb - 0.006, w), (0.0, w)], tess(24, detail, 12))
    acc.add(f"pedal.{pname}.beater.head", "felt", part,
            transformed(head, matrix4(np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1.0]]), [0, BEATER_LENGTH, 0])))
    floor.add_line([x, hinge[2] + 0.08], [x, z_front], 0.08, 6)


def _hihat_pedal(acc: PartCollector, kit: Kit, pname: str, detail: float, floor: _Floor) -> None:
    pedal = kit.spec.pedals[pname]
    pc = kit.pieces[pedal.piece]
    hinge = kit.footboard_hinge(pname)
    x = pedal.x
    toe_z = hinge[2] - FOOTBOARD_LENGTH * math.cos(math.radians(FOOTBOARD_UP_DEG))
    front = toe_z - 0.03
    n = tess(12, detail, 6)
    _footboard(acc, pname, detail, 0.08)
    dark = [box((0.10, 0.006, hinge[2] + 0.08 - front), [x, 0.003, 0.5 * (hinge[2] + 0.08 + front)]),
            box((0.085, hinge[1] + 0.02, 0.07), [x, 0.5 * (hinge[1] + 0.02), hinge[2] + 0.045])]
    chrome = [rod([x - 0.042, hinge[1], hinge[2]], [x + 0.042, hinge[1], hinge[2]], 0.0095, n)]
    top = 0.20
    for sx in (-1.0, 1.0):
        chrome.append(box((0.012, top, 0.02), [x + sx * 0.05, 0.5 * top, front]))
    chrome.append(rod([x - 0.056, top, front], [x + 0.056, top, front], 0.008, n))
    # link bar to the stand tube (if the hi-hat has a stand)
    T = kit.piece_world(pedal.piece)
    stand_pt = apply_point(T, [0.0, -0.1, 0.0])
    sx_, sz_ = stand_pt[0], stand_pt[2]
    a = np.array([x, 0.004, front])
    b = np.array([sx_, 0.004, sz_])
    if pc.stand and np.linalg.norm(b - a) > 0.02:
        L = float(np.linalg.norm(b - a))
        dark.append(box((0.04, 0.008, L), 0.5 * (a + b),
                        frame_from_axes(np.cross([0, 1, 0], b - a), [0, 1, 0])))
    acc.add(f"pedal.{pname}.frame", "metal.black", None, *dark)
    acc.add(f"pedal.{pname}.axle", "chrome", None, *chrome)
    floor.add_line([x, hinge[2] + 0.08], [x, front], 0.08, 6)


def _throne(acc: PartCollector, kit: Kit, detail: float, floor: _Floor) -> None:
    th = kit.spec.throne
    x, z = th.position
    H = th.height
    n = tess(48, detail, 16, 4)
    cushion = lathe([(0.0, H), (0.14, H), (0.165, H - 0.004), (0.182, H - 0.013), (0.19, H - 0.03),
                     (0.19, H - 0.055), (0.184, H - 0.072), (0.17, H - 0.082), (0.0, H - 0.082)], n)
    acc.add("throne.seat", "cloth.seat", None, transformed(cushion, matrix4(None, [x, 0, z])))
    base = lathe(cylinder_profile(0.12, H - 0.098, H - 0.082), n)
    acc.add("throne.base", "metal.black", None, transformed(base, matrix4(None, [x, 0, z])))
    collar = 0.26
    _column(acc, "throne", x, z, collar - 0.03, H - 0.098, (0.021, 0.016), detail)
    angle, radius = floor.layout([x, z], 0.30)
    _tripod(acc, "throne", x, z, collar, radius, angle, 0.021, detail, floor, leg_r=0.008, double=True)


def _cowbell(acc: PartCollector, kit: Kit, name: str, pc: Piece, detail: float, floor: _Floor) -> None:
    T = kit.piece_world(name)
    L = max(0.12, pc.diameter)
    w0, h0, w1, h1 = 0.55 * L * 0.5, 0.40 * L, 0.85 * L * 0.5, 0.6 * L
    zb, zm = -0.75 * L, 0.25 * L      # closed end (away), mouth (towards the drummer)
    v = np.array([[-w0, 0, zb], [w0, 0, zb], [w0, -h0, zb], [-w0, -h0, zb],
                  [-w1, 0, zm], [w1, 0, zm], [w1, -h1, zm], [-w1, -h1, zm]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6], [0, 4, 5], [0, 5, 1],
                  [1, 5, 6], [1, 6, 2], [2, 6, 7], [2, 7, 3], [3, 7, 4], [3, 4, 0]])
    bell = trimesh.Trimesh(v, f, process=False)
    if bell.volume < 0:
        bell.invert()
    acc.add(f"{name}.bell", pc.material, None, transformed(bell, T))
    if pc.stand:
        bottom = apply_point(T, [0, -0.5 * h0, zb * 0.5])
        acc.add(f"{name}.stand", "chrome", None, rod(bottom, [bottom[0], 0.3, bottom[2]], 0.009, 12))
        _column(acc, name, bottom[0], bottom[2], 0.27, 0.31, (0.0125,), detail)
        angle, radius = floor.layout(bottom[[0, 2]], 0.22)
        _tripod(acc, name, bottom[0], bottom[2], 0.3, radius, angle, 0.0125, detail, floor)


def _mesh_file(acc: PartCollector, kit: Kit, name: str, pc: Piece) -> None:
    path = kit.mesh_path(name)
    if not path.exists():
        raise SceneError("mesh file not found", path=path, field=f"pieces.{name}.mesh")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as e:  # noqa: BLE001 - any loader failure is the user's file
        raise SceneError(f"cannot read the mesh: {e}", path=path, field=f"pieces.{name}.mesh") from None
    R = 0.5 * pc.diameter
    if pc.kind in ("cymbal", "hihat"):
        mat = cymbal_material(pc)
        attach = f"part:cymbal.{name}" if pc.kind == "cymbal" else "part:hihat.top"
        acc.add(f"{name}.mesh", mat, attach, mesh, uv=_uv(mat, "polar", np.eye(4), R))
    else:
        mat, T = shell_material(pc), kit.piece_world(name)
        acc.add(f"{name}.mesh", mat, None, transformed(mesh, T), uv=_shell_uv(mat, T, pc.diameter))


# ================================================================================================
# the kit
# ================================================================================================
def kit_meshes(kit: Kit, detail: float = 1.0) -> list[MeshPart]:
    """All kit geometry: drums, cymbals, stands, pedals, throne (static or kit moving parts)."""
    for name, pc in kit.pieces.items():
        if pc.material not in MATERIALS:
            raise KitError(f"unknown material {pc.material!r} (known: {', '.join(sorted(MATERIALS))})",
                           path=kit.path, field=f"pieces.{name}.material")
    acc = PartCollector()
    floor = _Floor()
    # fixed footprints first: pedals and the throne, then the drums, then the stands around them
    for pname, pedal in kit.spec.pedals.items():
        kind = kit.pieces[pedal.piece].kind
        if kind == "kick":
            _kick_pedal(acc, kit, pname, detail, floor)
        else:
            _hihat_pedal(acc, kit, pname, detail, floor)
    floor.add(kit.spec.throne.position, 0.05)
    _throne(acc, kit, detail, floor)
    kicks = [n for n, p in kit.pieces.items() if p.kind == "kick"]
    mounted: list[str] = []
    order = sorted(kit.pieces, key=lambda n: ["kick", "hihat", "snare", "floortom", "tom", "cymbal",
                                              "cowbell"].index(kit.pieces[n].kind))
    for name in order:
        pc = kit.pieces[name]
        if pc.mesh:
            _mesh_file(acc, kit, name, pc)
            if pc.kind == "cymbal":
                _cymbal_felt_stack(acc, name, kit.piece_world(name), pc.diameter, detail, None, floor,
                                   pc.stand)
            continue
        if pc.kind in ("kick", "snare", "tom", "floortom"):
            _drum(acc, kit, name, pc, detail)
        if pc.kind == "kick":
            _kick_spurs(acc, kit, name, pc, detail, floor)
        elif pc.kind == "snare" and pc.stand:
            _basket_stand(acc, kit, name, pc, detail, floor)
        elif pc.kind == "tom":
            if pc.stand or not kicks:
                _basket_stand(acc, kit, name, pc, detail, floor)
            else:
                mounted.append(name)
        elif pc.kind == "floortom" and pc.stand:
            _floortom_legs(acc, kit, name, pc, detail, floor)
        elif pc.kind == "hihat":
            _hihat(acc, kit, name, pc, detail, floor)
        elif pc.kind == "cymbal":
            _cymbal(acc, kit, name, pc, detail, floor)
        elif pc.kind == "cowbell":
            _cowbell(acc, kit, name, pc, detail, floor)
    if mounted:
        _tom_mount(acc, kit, kicks[0], mounted, detail)
    return acc.parts()
