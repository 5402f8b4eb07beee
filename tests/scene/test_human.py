"""mvrender.scene.human: the human drummer's asset, its skinning, its looks from the profile, a render."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import load_kit
from mvrender.animation.pose_files import pose_library
from mvrender.animation.profile import Looks, load_profile
from mvrender.animation.skeleton import Proportions, build_skeleton
from mvrender.resources import data_dir
from mvrender.scene.human import HumanBody, grip_style, human_groups, load_asset

REGIONS = ("skin", "shirt", "trousers", "hair", "eyes", "irises")
ROOT = (0.0, 0.56, 0.35)  # a pelvis somewhere off the origin, as on a throne
COLLAPSE_BOUND = 0.9      # least share of a wrist's, elbow's or shoulder's skin ring kept (linear blend
                          # skinning gets 0.81; without the twist shares, 0.68 under a full twist)


def bind_world(body: HumanBody, angles: np.ndarray | None = None) -> np.ndarray:
    sk = body.skeleton
    angles = body.bind_angles if angles is None else angles
    return forward_kinematics(sk.parents, sk.offsets, angles[None])[0]


JOINT_PARENT = {"wrist": "elbow", "elbow": "shoulder", "shoulder": "clavicle"}


def ring_kept(body: HumanBody, world: np.ndarray, joints=tuple(JOINT_PARENT)) -> dict[str, float]:
    """Per joint kind, the least share (both sides) of its skin ring's spread that the mesh skinned at
    ``world`` keeps from the bind pose. The ring: the vertices the joint and its parent share about half
    and half; its spread, the RMS distance from its centroid. A collapsing joint (a candy wrapper, a pinch)
    shrinks its ring; a bend only turns it."""
    sk = body.skeleton
    rest, _ = body.pose(bind_world(body))
    posed, _ = body.pose(world)
    joint_of = body.bone_joint[body.bones]
    out: dict[str, float] = {}
    for name in joints:
        for side in ("L", "R"):
            child = np.sum(body.weights * (joint_of == sk.index(f"{name}.{side}")), axis=1)
            parent = np.sum(body.weights * (joint_of == sk.index(f"{JOINT_PARENT[name]}.{side}")), axis=1)
            ring = (np.abs(child - 0.5) < 0.2) & (np.abs(parent - 0.5) < 0.2)
            assert ring.sum() > 20, (name, side)

            def spread(p):
                return np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1)))

            out[name] = min(out.get(name, np.inf), spread(posed[ring]) / spread(rest[ring]))
    return out


@pytest.fixture(scope="module")
def body() -> HumanBody:
    return HumanBody(build_skeleton(ROOT))


# ---------------------------------------------------------------- the asset

def test_the_asset_is_what_the_runtime_expects():
    a = load_asset()
    v, faces = a["vertices"], a["faces"].astype(np.int64)
    assert v.dtype == np.float32 and v.shape[1] == 3 and 10_000 < len(v) < 20_000
    assert faces.min() == 0 and faces.max() == len(v) - 1
    assert np.array_equal(np.unique(faces), np.arange(len(v)))            # no stray vertex
    edge = np.linalg.norm(v[faces[:, 1]] - v[faces[:, 0]], axis=1)
    assert edge.min() > 1e-5 and edge.max() < 0.09                         # metres: a body's mesh, no junk
    top, bottom = v[:, 1].max(), v[:, 1].min()                              # pelvis at 0, +Y up
    assert 0.70 < top < 0.85 and -0.92 < bottom < -0.85                     # head, ankles (the feet are cut)
    head = v[v[:, 1] > 0.6]
    nose = head[np.argmin(head[:, 2])]
    assert abs(nose[0]) < 0.01 and nose[2] < head[:, 2].mean() - 0.05      # the face looks along -Z
    w = a["influence_weight"].astype(np.int64)
    assert np.all(np.abs(w.sum(axis=1) - 65535) <= w.shape[1])              # weights sum to 1
    assert a["influence_bone"].max() < len(a["bone_joint"])
    names = build_skeleton(ROOT).names
    assert set(a["bone_joint"].astype(str)) <= set(names) and set(a["joint_names"].astype(str)) <= set(names)
    assert np.all((a["bone_twist"] > 0) & (a["bone_twist"] <= 1))
    assert tuple(a["region_names"].astype(str)) == REGIONS
    assert sorted(np.unique(a["region"])) == list(range(len(REGIONS)))      # every region has vertices
    for side in ("L", "R"):
        ids = a[f"traditional_ids_{side}"]
        assert a[f"traditional_vertices_{side}"].shape == (len(ids), 3) and 500 < len(ids) < len(v) // 4
    path = data_dir("bodies") / "human.npz"
    assert path.stat().st_size < 3_000_000
    prov = json.loads(str(a["provenance"]))
    licence = (data_dir("bodies") / "LICENSE.md").read_text()
    assert prov["package"] == "anny" and prov["wheel_sha256"] in licence and "CC0 1.0 Universal" in licence


def test_the_body_has_every_region_and_shoes(body):
    regions = {r.name: r for r in body.regions}
    assert set(regions) == set(REGIONS) | {"shoes"}
    assert sum(len(r.vertex_ids) for r in body.regions) == len(body.rest_vertices)
    for r in body.regions:
        assert r.faces.max() < len(r.vertex_ids)
    assert np.allclose(body.weights.sum(axis=1), 1.0, atol=1e-5)


# ---------------------------------------------------------------- skinning

def test_skinning_at_the_bind_pose_reproduces_the_rest_mesh(body):
    v, n = body.pose(bind_world(body))
    assert np.abs(v - (body.rest_vertices + np.float32(ROOT))).max() < 1e-5
    assert np.abs(n - body.rest_normals).max() < 1e-5


def test_turning_one_joint_moves_only_the_vertices_weighted_to_it(body):
    sk = body.skeleton
    angles = body.bind_angles.copy()
    angles[sk.index("wrist.R")] += (40.0, 20.0, 0.0)
    world = bind_world(body, angles)
    rest, _ = body.pose(bind_world(body))
    posed, _ = body.pose(world)
    moved = np.isin(body.bone_joint[body.bones], [sk.index("wrist.R"), sk.index("grip.R")])
    on_it = np.sum(body.weights * moved, axis=1)
    assert np.abs(posed[on_it == 0] - rest[on_it == 0]).max() < 1e-6
    rigid = on_it > 0.999
    assert rigid.sum() > 300                                                # the hand
    M = world[sk.index("wrist.R")] @ np.linalg.inv(bind_world(body)[sk.index("wrist.R")])
    assert np.abs(posed[rigid] - (rest[rigid] @ M[:3, :3].T + M[:3, 3])).max() < 1e-5
    assert np.median(np.linalg.norm(posed - rest, axis=1)[rigid]) > 0.02


def test_a_twist_spreads_along_the_forearm(body):
    """The elbow's twist turns the hand fully, the forearm more the nearer the wrist, the upper arm not."""
    sk = body.skeleton
    e = sk.index("elbow.L")
    angles = body.bind_angles.copy()
    angles[e, 2] += 60.0
    rest_world, world = bind_world(body), bind_world(body, angles)
    rest, _ = body.pose(rest_world)
    posed, _ = body.pose(world)
    axis, centre = rest_world[e, :3, 1], rest_world[e, :3, 3]

    def across(p):
        q = p - centre
        return q - np.outer(q @ axis, axis)

    a, b = across(rest), across(posed)
    turn = np.degrees(np.arctan2(np.cross(a, b) @ axis, np.einsum("ij,ij->i", a, b)))
    along = -(rest - centre) @ axis / body.skeleton.proportions.forearm     # 0 elbow, 1 wrist
    arm = np.any(np.isin(body.bone_joint[body.bones], [e, sk.index("wrist.L")]), axis=1) \
        & (np.linalg.norm(a, axis=1) > 0.015)
    share = [np.median(turn[arm & (along >= lo) & (along < lo + 0.2)]) for lo in (0.0, 0.4, 0.8, 1.0)]
    assert share[0] < 20.0 and 10.0 < share[1] < 45.0 and share[1] < share[2] and abs(share[3] - 60.0) < 1.0
    below = [sk.index(j) for j in ("elbow.L", "wrist.L", "grip.L")]
    upper = ~np.any(np.isin(body.bone_joint[body.bones], below), axis=1)
    assert np.abs(posed[upper] - rest[upper]).max() < 1e-6


@pytest.mark.parametrize("kit, profile", [("rock", "default"), ("jazz", "jazz-traditional")])
def test_no_joint_collapses_in_any_pose_of_the_library(kit, profile):
    """Every DOWN and UP pose of both hands: the wrists, elbows and shoulders keep their girth."""
    prof = load_profile(profile)
    lib = pose_library(prof.apply(load_kit(kit)), prof)
    body = HumanBody(lib.skeleton)
    least = {}
    for table in (lib.down, lib.up):
        for limb, event_type in table:
            if limb not in ("L", "R"):
                continue
            angles = lib.base.copy()
            for other, idle in lib.idle.items():
                angles[lib.chain_indices(other)] = idle
            angles[lib.chain_indices(limb)] = table[(limb, event_type)].angles
            for name, kept in ring_kept(body, bind_world(body, angles)).items():
                least[name] = min(least.get(name, np.inf), kept)
    assert min(least.values()) > COLLAPSE_BOUND, least


def test_no_joint_collapses_over_its_whole_range(body):
    """The joints' limits, past what the poses use: full twists of the elbows and shoulders, a fully bent
    elbow, a wrist bent both ways."""
    sk = body.skeleton
    for joint, axis, degrees in (("elbow", 2, 90.0), ("elbow", 2, -90.0), ("shoulder", 2, 100.0),
                                 ("shoulder", 2, -100.0), ("elbow", 0, 145.0), ("wrist", 0, 75.0),
                                 ("wrist", 0, -75.0), ("wrist", 1, 35.0)):
        angles = body.bind_angles.copy()
        for side in ("L", "R"):
            angles[sk.index(f"{joint}.{side}"), axis] = degrees
        kept = ring_kept(body, bind_world(body, angles))
        assert min(kept.values()) > COLLAPSE_BOUND, (joint, axis, degrees, kept)


def test_the_body_follows_the_profile_proportions():
    """A taller or shorter drummer, long arms: the elbows, knees and hands of the mesh stay at the joints."""
    for p in (Proportions(), Proportions(upper_arm=0.34, thigh=0.50, shin=0.40),
              Proportions(**{f: v * 0.9 for f, v in vars(Proportions()).items()})):
        body = HumanBody(build_skeleton(ROOT, p))
        world = bind_world(body)
        v, _ = body.pose(world)
        sk = body.skeleton
        joint_of = body.bone_joint[body.bones]
        for name, parent in (("elbow.R", "shoulder.R"), ("knee.L", "hip.L")):
            ring = np.sum(body.weights * (joint_of == sk.index(name)), axis=1)
            ring_parent = np.sum(body.weights * (joint_of == sk.index(parent)), axis=1)
            around = (np.abs(ring - 0.5) < 0.15) & (np.abs(ring_parent - 0.5) < 0.15)
            assert np.linalg.norm(v[around].mean(axis=0) - world[sk.index(name), :3, 3]) < 0.03, (p, name)
        fist = np.sum(body.weights * (joint_of == sk.index("wrist.R")), axis=1) > 0.999
        assert np.linalg.norm(v[fist].mean(axis=0) - world[sk.index("grip.R"), :3, 3]) < 0.05


def test_each_grip_closes_the_hand_around_its_stick():
    """The fingers lie on the stick: many hand vertices within 1.5 cm of the stick's axis, none deep in it
    (the stick is 7.2 mm in radius)."""
    for grips in ({"L": "matched", "R": "matched"}, {"L": "traditional", "R": "matched"}):
        sk = build_skeleton(ROOT, grips=grips)
        body = HumanBody(sk)
        assert grip_style(sk, "L") == grips["L"]
        world = bind_world(body)
        v, _ = body.pose(world)
        for side in ("L", "R"):
            g = world[sk.index(f"grip.{side}")]
            q = v - g[:3, 3]
            along = q @ -g[:3, 1]
            radial = np.linalg.norm(q - np.outer(along, -g[:3, 1]), axis=1)
            on_stick = (along > -0.13) & (along < 0.10)
            assert np.sum(on_stick & (radial < 0.015)) > 80, (grips, side)       # fingers on the stick
            assert np.sum(on_stick & (radial < 0.0072 - 0.0035)) == 0, (grips, side)  # skin presses, no more


@pytest.mark.parametrize("kit, profile", [("rock", "default"), ("jazz", "jazz-traditional"),
                                          ("rock-lefty", "default")])
def test_no_stick_or_forearm_passes_through_the_human_body(kit, profile):
    """The IK's body proxies hold the rendered body: in no DOWN or UP pose does a stick, a hand or a
    forearm (its wrist half; the elbow may rest against the flank) go more than 3 mm into the belly or a
    thigh, the legs where they rest while the hands play (a right hand on the snare sank 11 mm into the
    thigh, 22 mm on the left-handed kit, while the thighs were kept clear where the base pose has them)."""
    from mvrender.scene.collisions import PoseChecker

    prof = load_profile(profile)
    played = prof.apply(load_kit(kit))
    lib = pose_library(played, prof)
    checker = PoseChecker(played, lib, body="human")
    through = {}
    for table, poses in (("down", lib.down), ("up", lib.up)):
        for limb, event_type in poses:
            if limb in ("L", "R"):
                through[(table, limb, event_type)] = checker.through_body(limb, event_type, table)
    assert not {k: v for k, v in through.items() if v}


# ---------------------------------------------------------------- looks

def test_the_looks_colour_their_regions():
    sk = build_skeleton(ROOT)
    groups = {g.name: g for g in human_groups(sk, Looks(shirt=(1.0, 0.0, 0.0), skin=(0.5, 0.5, 0.5)))}
    shirt = groups["human_shirt"].bsdf["reflectance"]["value"]
    assert shirt[0] > 0.9 and shirt[1] == 0.0 and shirt[2] == 0.0
    skin = groups["human_skin"].bsdf
    lobes = [skin["bsdf_0"]["diffuse_reflectance"]["value"], skin["bsdf_1"]["reflectance"]["value"]]
    assert lobes[0] == pytest.approx([0.214] * 3, abs=0.002)                # sRGB 0.5 in linear
    assert lobes[1][0] > lobes[1][2]                                       # the deeper lobe stays redder


def test_the_profile_body_field_is_validated(tmp_path, capsys):
    from mvrender.cli import main

    demo = data_dir("demo") / "demo.mid"
    bad = tmp_path / "robot.toml"
    bad.write_text('[profile]\nbody = "robot"\n')
    assert main(["check", str(demo), "--profile", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "robot.toml: profile.body.model: 'robot' is not allowed" in err
    assert "'mannequin' or 'human'" in err
    colour = tmp_path / "colour.toml"
    colour.write_text("[profile.looks]\nshirt = [1.2, 0, 0]\n")
    assert main(["check", str(demo), "--profile", str(colour)]) == 2
    assert "profile.looks.shirt.0: 1.2 is out of range 0..1" in capsys.readouterr().err
    for text, model in (('body = "mannequin"', "mannequin"), ('[profile.body]\nmodel = "human"\nheight = 1.8',
                                                             "human")):
        good = tmp_path / "good.toml"
        good.write_text(f"[profile]\n{text}\n")
        assert load_profile(good).spec.body.model == model
    assert load_profile("default").spec.body.model == "human"


# ---------------------------------------------------------------- a real render

@pytest.mark.slow
def test_a_tiny_render_of_the_human_differs_from_the_mannequin(tmp_path):
    from mvrender.pipeline import config_of, demo_request, frame_renderer, read_song

    mannequin = tmp_path / "wooden.toml"
    mannequin.write_text('[profile]\nbody = "mannequin"\n')
    overrides = ("render.width=64", "render.height=36", "render.spp=4", 'render.denoise="off"',
                 "render.motion_blur=0")
    images = {}
    for name, profile in (("human", "default"), ("mannequin", str(mannequin))):
        req = demo_request(config="draft", overrides=overrides)
        req = type(req)(**{**vars(req), "profile": profile})
        song = read_song(req)
        motion = song.motion(np.array([6.2]))
        linear, _ = frame_renderer(song, config_of(req), motion).render(0)
        images[name] = np.asarray(linear, dtype=np.float64)[..., :3]
    for img in images.values():
        assert img.shape == (36, 64, 3) and np.isfinite(img).all() and img.std() > 0.01
    diff = np.abs(images["human"] - images["mannequin"]).sum(axis=2)
    assert np.mean(diff > 0.05) > 0.02                                      # the drummer changed, not the kit
    assert np.mean(diff > 0.05) < 0.5
