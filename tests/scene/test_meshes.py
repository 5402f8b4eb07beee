"""mvrender.scene.kit_meshes / body_meshes / shapes / materials: procedural kit, mannequin and stick
geometry."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import BEATER_LENGTH, BEATER_RADIUS, CYMBAL_THICKNESS, Kit, load_kit
from mvrender.animation.skeleton import Proportions, build_skeleton
from mvrender.errors import KitError
from mvrender.scene.body_meshes import body_meshes, stick_meshes
from mvrender.scene.kit_meshes import kit_meshes
from mvrender.scene.materials import MATERIALS, material
from mvrender.scene.shapes import MeshPart, lathe, mesh_arrays, triangle_count

KIT_MATERIALS = ("lacquer.red", "lacquer.black", "lacquer.blue", "wrap.sparkle", "chrome.shell", "bronze",
                 "chrome", "head.coated", "head.clear", "wood.stick", "mannequin", "mannequin.joint", "shoe",
                 "cloth.seat", "rubber", "floor.wood", "rug", "backdrop")


# ---------------------------------------------------------------- helpers

def closest_distance(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """(P,) exact distance from each point to the triangle soup (Ericson's closest-point test)."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac = b - a, c - a
    out = np.empty(len(points))
    for i, p in enumerate(np.atleast_2d(points)):
        ap, bp, cp = p - a, p - b, p - c
        d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
        d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
        d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
        va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
        denom = va + vb + vc
        denom = np.where(np.abs(denom) < 1e-300, 1e-300, denom)
        v, w = vb / denom, vc / denom
        q = a + ab * v[:, None] + ac * w[:, None]                           # interior
        e_ab = np.clip(d1 / np.maximum(d1 - d3, 1e-300), 0, 1)
        e_ac = np.clip(d2 / np.maximum(d2 - d6, 1e-300), 0, 1)
        e_bc = np.clip((d4 - d3) / np.maximum((d4 - d3) + (d5 - d6), 1e-300), 0, 1)
        m_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        m_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        m_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        q = np.where(m_ab[:, None], a + ab * e_ab[:, None], q)
        q = np.where(m_ac[:, None], a + ac * e_ac[:, None], q)
        q = np.where(m_bc[:, None], b + (c - b) * e_bc[:, None], q)
        q = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, q)
        q = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, q)
        q = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, q)
        out[i] = np.sqrt(np.min(np.einsum("ij,ij->i", p - q, p - q)))
    return out


def winding_number(mesh: trimesh.Trimesh, p) -> float:
    """Generalised winding number of point p (1 inside a closed outward mesh, 0 outside)."""
    t = np.asarray(mesh.triangles, dtype=np.float64) - np.asarray(p, float)
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la \
        + np.einsum("ij,ij->i", c, a) * lb
    return float(np.sum(2.0 * np.arctan2(num, den)) / (4.0 * np.pi))


def gap(a: trimesh.Trimesh, b: trimesh.Trimesh, k: int = 64) -> float:
    """Smallest distance between two closed meshes, 0 if they interpenetrate (approximate: the k
    vertices of each nearest to the other's vertices are tested exactly)."""
    best = np.inf
    for x, y in ((a, b), (b, a)):
        d, _ = cKDTree(y.vertices).query(x.vertices)
        cand = x.vertices[np.argsort(d)[:k]]
        if any(winding_number(y, p) > 0.5 for p in cand[:16]):
            return 0.0
        best = min(best, float(closest_distance(cand, y).min()))
    return best


def world(mesh: trimesh.Trimesh, m: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(m)
    return out


@pytest.fixture(scope="module")
def kit() -> Kit:
    return load_kit("rock")


@pytest.fixture(scope="module")
def skeleton(kit):
    th = kit.spec.throne
    return build_skeleton((th.position[0], th.height + 0.09, th.position[1]))


@pytest.fixture(scope="module")
def kparts(kit) -> dict[str, MeshPart]:
    parts = kit_meshes(kit)
    return {p.name: p for p in parts}


@pytest.fixture(scope="module")
def bparts(skeleton) -> dict[str, MeshPart]:
    return {p.name: p for p in body_meshes(skeleton)}


@pytest.fixture(scope="module")
def sparts(skeleton) -> dict[str, MeshPart]:
    return {p.name: p for p in stick_meshes(skeleton.proportions)}


def in_world(kit, part: MeshPart) -> trimesh.Trimesh:
    if part.attach is None:
        return part.mesh
    assert part.attach.startswith("part:")
    return world(part.mesh, kit.rest_parts()[part.attach[5:]])


# ---------------------------------------------------------------- every part

def test_parts_are_valid(kit, skeleton, kparts, bparts, sparts):
    allowed = {None} | {f"part:{k}" for k in kit.rest_parts()} | {"part:stick.L", "part:stick.R"} \
        | {f"joint:{j}" for j in skeleton.names}
    names = list(kparts) + list(bparts) + list(sparts)
    assert len(names) == len(set(names))
    for parts in (kparts, bparts, sparts):
        for p in parts.values():
            assert p.material in MATERIALS, p.name
            assert p.attach in allowed, (p.name, p.attach)
            v = np.asarray(p.mesh.vertices)
            assert len(v) > 0 and len(p.mesh.faces) > 0 and np.isfinite(v).all(), p.name
            assert p.mesh.area_faces.min() > 1e-12, f"degenerate face in {p.name}"
            # closed solids with outward normals (unions of closed solids are closed too)
            assert p.mesh.is_watertight and p.mesh.is_winding_consistent, p.name
            assert p.mesh.volume > 0, p.name


def test_moving_parts_are_attached(kit, kparts, sparts):
    attaches = {p.attach for p in kparts.values()}
    for key in kit.rest_parts():
        assert f"part:{key}" in attaches, key
    assert {p.attach for p in sparts.values()} == {"part:stick.L", "part:stick.R"}
    assert kparts["crash.cymbal"].attach == "part:cymbal.crash"
    assert kparts["hihat.top"].attach == "part:hihat.top"
    assert kparts["hihat.clutch"].attach == "part:hihat.top"
    assert kparts["hihat.bottom"].attach is None
    assert kparts["pedal.kick.beater.head"].attach == "part:beater.kick"
    assert kparts["pedal.kick.footboard"].attach == "part:footboard.kick"
    assert kparts["pedal.hihat.footboard"].attach == "part:footboard.hihat"


def test_kit_materials_exist():
    for name in KIT_MATERIALS:
        assert name in MATERIALS
    m = material("bronze")
    m["alpha"] = 0.9
    assert MATERIALS["bronze"]["alpha"] != 0.9
    with pytest.raises(KeyError, match="unknown material"):
        material("nope")


def test_unknown_piece_material_is_a_kit_error(kit):
    pieces = dict(kit.spec.pieces)
    pieces["snare"] = pieces["snare"].model_copy(update={"material": "plaid"})
    spec = kit.spec.model_copy(update={"pieces": pieces})
    with pytest.raises(KitError, match="plaid"):
        kit_meshes(Kit(spec, kit.path, {}, {}))


def check_part(p: MeshPart) -> None:
    assert p.material in MATERIALS, p.name
    v = np.asarray(p.mesh.vertices)
    assert len(v) > 0 and len(p.mesh.faces) > 0 and np.isfinite(v).all(), p.name
    assert p.mesh.area_faces.min() > 1e-12, f"degenerate face in {p.name}"
    assert p.mesh.is_watertight and p.mesh.is_winding_consistent and p.mesh.volume > 0, p.name


def test_draft_detail_is_valid(kit, skeleton):
    for p in kit_meshes(kit, 0.5) + body_meshes(skeleton, 0.5) + stick_meshes(skeleton.proportions, 0.5):
        check_part(p)


def test_other_piece_kinds(kit):
    from mvrender.animation.kit import Piece
    pieces = dict(kit.spec.pieces)
    pieces["cowbell"] = Piece(kind="cowbell", diameter=0.16, position=(0.3, 0.8, -0.7), material="chrome")
    pieces["tom3"] = Piece(kind="tom", diameter=0.33, depth=0.25, position=(0.9, 0.8, -0.4), tilt=(15, -5),
                           stand=True, material="wrap.sparkle")
    pieces["floor2"] = Piece(kind="floortom", diameter=0.36, depth=0.25, position=(0.9, 0.55, 0.1),
                             material="lacquer.blue")
    pieces["china"] = Piece(kind="cymbal", diameter=0.45, position=(1.0, 1.3, -0.5), stand=False)
    pieces["snare"] = pieces["snare"].model_copy(update={"depth": 0.0})
    spec = kit.spec.model_copy(update={"pieces": pieces})
    k2 = Kit(spec, kit.path, {}, {})
    parts = {p.name: p for p in kit_meshes(k2)}
    for p in parts.values():
        check_part(p)
        if p.attach is None:
            assert p.mesh.vertices[:, 1].min() > -1e-6, p.name
    for piece in ("cowbell", "tom3", "floor2"):
        assert parts[f"{piece}.stand.feet"].mesh.vertices[:, 1].min() == pytest.approx(0.0, abs=1e-3)
    assert "china.stand" not in parts and parts["china.cymbal"].attach == "part:cymbal.china"
    assert gap(parts["floor2.stand"].mesh, parts["floor2.shell"].mesh) < 5e-3


# ---------------------------------------------------------------- hit points on the surfaces

@pytest.mark.parametrize("event", ["SNARE", "RIM", "HIGHTOM", "MIDTOM", "FLOORTOM", "BASS"])
def test_batter_heads_contain_hit_points(kit, kparts, event):
    piece = kit.piece_of(event)
    head = in_world(kit, kparts[f"{piece}.head.batter"])
    assert closest_distance(kit.hit_point(event)[None], head)[0] < 1e-3


@pytest.mark.parametrize("event", ["CRASH", "CRASH2", "RIDE", "RIDEBELL", "HIHATCLOSED"])
def test_cymbal_tops_contain_hit_points(kit, kparts, event):
    piece = kit.piece_of(event)
    name = f"{piece}.top" if kit.pieces[piece].kind == "hihat" else f"{piece}.cymbal"
    cym = in_world(kit, kparts[name])
    hit = kit.hit_point(event)
    assert closest_distance(hit[None], cym)[0] < 1e-3
    # on the top surface: a point just above is outside, just below (half the thickness) inside
    n = kit.hit_normal(event)
    assert winding_number(cym, hit + 0.5 * CYMBAL_THICKNESS * n) < 0.5
    assert winding_number(cym, hit - 0.5 * CYMBAL_THICKNESS * n) > 0.5
    # nothing of the cymbal's own hardware covers the hit point
    for suffix in (".nut", ".felt.top", ".clutch", ".clutch.felt"):
        if f"{piece}{suffix}" in kparts:
            assert closest_distance(hit[None], in_world(kit, kparts[f"{piece}{suffix}"]))[0] > 0.003


def test_kick_beater_touches_the_head_at_contact(kit, kparts):
    from mvrender.animation.kit import rigid, rotation_x
    axle = kit.beater_axle("kick")
    contact = rigid(rotation_x(kit.beater_contact_angle()), axle)
    head = world(kparts["pedal.kick.beater.head"].mesh, contact)
    batter_z = kit.pieces["kick"].position[2]
    assert head.vertices[:, 2].min() == pytest.approx(batter_z, abs=1e-3)
    centre = contact[:3, :3] @ [0, BEATER_LENGTH, 0] + axle
    assert np.linalg.norm(centre - kit.kick_contact("kick") - [0, 0, BEATER_RADIUS]) < 1e-6


def test_hihat_top_rests_on_the_bottom(kit, kparts):
    top = in_world(kit, kparts["hihat.top"])
    bottom = kparts["hihat.bottom"].mesh
    d = gap(top, bottom)
    assert 0.0 < d < 1.0e-3
    # the bottom cymbal is below the top one along the hi-hat axis (bell down)
    T = kit.piece_world("hihat")
    local = (bottom.vertices - T[:3, 3]) @ T[:3, :3]
    assert local[:, 1].max() < 0.0


# ---------------------------------------------------------------- floor contact and support

def test_static_geometry_is_on_or_above_the_floor(kparts):
    for p in kparts.values():
        if p.attach is None:
            assert p.mesh.vertices[:, 1].min() > -1e-6, p.name


@pytest.mark.parametrize("piece", ["kick", "snare", "floortom", "hihat", "crash", "crash2", "ride", "throne"])
def test_stands_touch_the_floor(kparts, piece):
    feet = kparts[f"{piece}.stand.feet"].mesh
    assert feet.vertices[:, 1].min() == pytest.approx(0.0, abs=1e-3)
    stand = kparts[f"{piece}.stand"].mesh
    assert stand.vertices[:, 1].min() < 0.03                      # legs run into the feet
    assert gap(stand, feet) < 1e-3


@pytest.mark.parametrize("piece", ["crash", "crash2", "ride"])
def test_cymbal_stands_reach_the_cymbal(kit, kparts, piece):
    cym = in_world(kit, kparts[f"{piece}.cymbal"])
    felt = kparts[f"{piece}.felt.bottom"].mesh
    assert gap(felt, cym) < 1e-3                        # the felt carries the cymbal
    assert gap(kparts[f"{piece}.stand"].mesh, felt) < 1e-3
    top = in_world(kit, kparts[f"{piece}.felt.top"])
    assert gap(top, cym) < 1e-3


def test_snare_and_hihat_stands_reach_their_pieces(kit, kparts):
    # the basket's rubber sleeves hold the bottom hoop; the hi-hat seat carries the bottom cymbal
    assert gap(kparts["snare.stand.feet"].mesh, kparts["snare.hoops"].mesh) < 1e-3
    assert gap(kparts["snare.stand"].mesh, kparts["snare.stand.feet"].mesh) < 1e-3
    assert gap(kparts["hihat.felt.bottom"].mesh, kparts["hihat.bottom"].mesh) < 1e-3
    assert gap(kparts["hihat.stand"].mesh, kparts["hihat.felt.bottom"].mesh) < 1e-3
    # the pull rod (moving with the top) runs down into the stand tube
    rod = in_world(kit, kparts["hihat.clutch"])
    assert rod.vertices[:, 1].min() < kparts["hihat.stand"].mesh.bounds[1][1] - 0.05


def test_drums_are_supported(kit, kparts):
    assert gap(kparts["floortom.stand"].mesh, kparts["floortom.shell"].mesh) < 5e-3
    assert gap(kparts["kick.stand"].mesh, kparts["kick.shell"].mesh) < 5e-3
    mount = kparts["kick.tommount"].mesh
    for piece in ("kick", "tom1", "tom2"):
        assert gap(mount, kparts[f"{piece}.shell"].mesh) < 5e-3, piece
    # the kick's hoops reach down to the floor
    assert kparts["kick.hoops"].mesh.vertices[:, 1].min() < 0.02


def test_pedals_and_throne(kit, kparts):
    for pedal in kit.spec.pedals:
        assert kparts[f"pedal.{pedal}.frame"].mesh.vertices[:, 1].min() == pytest.approx(0.0, abs=1e-6)
        board = kparts[f"pedal.{pedal}.footboard"].mesh
        assert board.vertices[:, 2].min() == pytest.approx(-0.30, abs=1e-3)   # along local -Z
    seat = kparts["throne.seat"].mesh
    assert seat.vertices[:, 1].max() == pytest.approx(kit.spec.throne.height, abs=1e-6)
    x, z = kit.spec.throne.position
    assert np.allclose(seat.bounds.mean(axis=0)[[0, 2]], [x, z], atol=1e-3)


def test_batter_heads_lie_in_the_piece_plane(kit, kparts):
    for name, pc in kit.pieces.items():
        if pc.kind in ("snare", "tom", "floortom", "kick"):
            T = kit.piece_world(name)
            v = (kparts[f"{name}.head.batter"].mesh.vertices - T[:3, 3]) @ T[:3, :3]
            assert v[:, 1].max() == pytest.approx(0.0, abs=1e-9)
            assert np.hypot(v[:, 0], v[:, 2]).max() == pytest.approx(0.5 * pc.diameter, abs=0.003)


# ---------------------------------------------------------------- body and sticks

def test_body_covers_every_bone(skeleton, bparts):
    for side in ("L", "R"):
        for part, joint, child in (("upperarm", "shoulder", "elbow"), ("forearm", "elbow", "wrist"),
                                   ("thigh", "hip", "knee"), ("shin", "knee", "ankle")):
            p = bparts[f"body.{part}.{side}"]
            assert p.attach == f"joint:{joint}.{side}"
            off = np.array(next(j.offset for j in skeleton.joints if j.name == f"{child}.{side}"))
            d = off / np.linalg.norm(off)
            proj = p.mesh.vertices @ d
            assert proj.min() < 0.0 and proj.max() > np.linalg.norm(off)
            assert winding_number(p.mesh, 0.5 * off) > 0.5
        for joint in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
            ball = bparts[f"body.joint.{joint}.{side}"]
            assert ball.attach == f"joint:{joint}.{side}"
            assert winding_number(ball.mesh, [0, 0, 0]) > 0.5


def test_fist_wraps_the_stick_and_shoes_sit_at_the_toe(skeleton, bparts, sparts):
    p = skeleton.proportions
    for side in ("L", "R"):
        hand = bparts[f"body.hand.{side}"]
        assert hand.attach == f"joint:grip.{side}"
        assert winding_number(hand.mesh, [0, 0, 0]) > 0.5
        stick = sparts[f"stick.{side}"].mesh
        # the stick leaves the fist on both sides (not swallowed)
        assert stick.vertices[:, 1].min() < hand.mesh.vertices[:, 1].min() - 0.2
        shoe = bparts[f"body.shoe.{side}"]
        assert shoe.attach == f"joint:ankle.{side}"
        toe = np.array(next(j.offset for j in skeleton.joints if j.name == f"toe.{side}"))
        assert shoe.mesh.vertices[:, 1].min() == pytest.approx(toe[1], abs=1e-6)
        assert shoe.mesh.vertices[:, 2].min() < toe[2] - 0.04          # points -Z, past the ball
        assert shoe.mesh.vertices[:, 2].max() > 0.03                   # heel behind the ankle
    assert bparts["body.head"].attach == "joint:head"
    assert p.stick_tip > 0


def test_stick_dimensions():
    p = Proportions(stick_length=0.42, stick_grip=0.12)
    parts = stick_meshes(p)
    assert [s.name for s in parts] == ["stick.L", "stick.R"]
    v = parts[0].mesh.vertices
    assert v[:, 1].min() == pytest.approx(-p.stick_tip, abs=1e-9)
    assert v[:, 1].max() == pytest.approx(p.stick_grip, abs=1e-9)
    assert np.abs(v[:, [0, 2]]).max() < 0.008
    tip_end = v[v[:, 1] < -p.stick_tip + 0.0005]
    assert np.abs(tip_end[:, [0, 2]]).max() < 0.004


# ---------------------------------------------------------------- budget, helpers

def test_triangle_budget(kit, skeleton):
    full = triangle_count(kit_meshes(kit)) + triangle_count(body_meshes(skeleton)) \
        + triangle_count(stick_meshes(skeleton.proportions))
    assert 60_000 <= full < 150_000
    draft = triangle_count(kit_meshes(kit, 0.5)) + triangle_count(body_meshes(skeleton, 0.5))
    assert draft < 0.6 * full


def test_lathe_and_mesh_arrays():
    cyl = lathe([(0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (0.0, 2.0)], 16)
    assert cyl.is_watertight and cyl.volume == pytest.approx(2 * 16 / 2 * np.sin(2 * np.pi / 16), rel=1e-9)
    pos, nrm, faces = mesh_arrays(cyl)
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-5)
    assert faces.max() < len(pos) and len(faces) == len(cyl.faces)
    # crisp caps: cap normals straight up/down, side normals horizontal
    top = pos[:, 1] > 1.999
    assert {round(float(x), 3) for x in np.abs(nrm[top, 1])} <= {0.0, 1.0}
    assert len(pos) == 2 * 16 * 2 + 2


# ---------------------------------------------------------------- a tiny render

def test_tiny_render(kit, skeleton):
    os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM-19.so")
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("llvm_ad_rgb")
    t0 = time.time()
    bsdfs: dict = {}   # the named materials and the kit's generated finishes
    jw = forward_kinematics(skeleton.parents, skeleton.offsets, np.zeros((1, len(skeleton.joints), 3)))[0]
    frames = {f"part:{k}": v for k, v in kit.rest_parts().items()}
    frames |= {f"joint:{n}": jw[i] for i, n in enumerate(skeleton.names)}
    frames["part:stick.L"], frames["part:stick.R"] = frames["joint:grip.L"], frames["joint:grip.R"]
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 5},
        "sensor": {"type": "perspective", "fov": 55,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 1.3, -2.6], target=[0, 0.7, -0.3],
                                                               up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 160, "height": 90},
                   "sampler": {"type": "independent", "sample_count": 8}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.15, 0.15, 0.15]}},
        "key": {"type": "rectangle",
                "to_world": mi.ScalarTransform4f().look_at(origin=[-1.0, 3.0, -2.0], target=[0, 0.6, -0.3],
                                                           up=[0, 1, 0]),
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [6.0, 6.0, 6.0]}}},
    }
    parts = kit_meshes(kit) + body_meshes(skeleton) + stick_meshes(skeleton.proportions)
    for i, p in enumerate(parts):
        m = frames.get(p.attach, np.eye(4))
        pos, nrm, faces = mesh_arrays(p.mesh)
        pos = pos @ m[:3, :3].T.astype(np.float32) + m[:3, 3].astype(np.float32)
        nrm = nrm @ m[:3, :3].T.astype(np.float32)
        props = mi.Properties()
        if p.material not in bsdfs:
            bsdfs[p.material] = mi.load_dict(MATERIALS[p.material])
        props["bsdf"] = bsdfs[p.material]
        mesh = mi.Mesh(p.name, len(pos), len(faces), props=props, has_vertex_normals=True)
        params = mi.traverse(mesh)
        params["vertex_positions"] = mi.Float(pos.ravel())
        params["vertex_normals"] = mi.Float(nrm.ravel())
        params["faces"] = mi.UInt(faces.ravel())
        params.update()
        scene[f"mesh{i}"] = mesh
    img = np.array(mi.render(mi.load_dict(scene)))
    assert img.shape == (90, 160, 3)
    assert np.isfinite(img).all()
    assert img.mean() > 0.01
    # the kit fills the middle of the frame: it is brighter / more varied than the plain background
    centre = img[20:80, 40:120]
    assert centre.std() > 0.02
    assert time.time() - t0 < 300
