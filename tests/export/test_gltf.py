"""glTF exports: the Khronos validator finds no error in the export of any kit; what the file holds (the
skin, a track for every moving part, a key at every event, cameras, lights, materials)."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest

from mvrender.export.pbr import pbr_of
from mvrender.export.scene_data import SAME_TIME_S, sample_times
from mvrender.pipeline import Request, config_of, export, read_song, shot_list
from mvrender.resources import data_dir
from mvrender.scene.human import load_asset
from mvrender.scene.materials import MATERIALS
from tests.export.conftest import groove_midi, validate_gltf

KITS = sorted(p.stem for p in data_dir("kits").glob("*.toml") if p.stem != "notemap-gm")


@pytest.mark.slow
@pytest.mark.parametrize("kit", KITS)
def test_the_khronos_validator_finds_no_error_in_any_kit(tmp_path, midi, exports, kit):
    """rock: the shared 60 fps .glb; the others at 12 fps, jazz as a .gltf (JSON, embedded buffer)."""
    if kit == "rock":
        out = exports[".glb"][0]
    else:
        out = tmp_path / ("perf.gltf" if kit == "jazz" else "perf.glb")
        export(Request(midi=midi, kit=kit, output=out, no_audio=True), fps=12.0)
    report = validate_gltf(out)
    issues = report["issues"]
    errors = [m for m in issues["messages"] if m["severity"] == 0]
    assert issues["numErrors"] == 0, errors[:5]
    assert issues["numWarnings"] == 0, issues["messages"][:5]
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasSkins"]
    assert info["hasTextures"]              # every kit has a textured finish or a front-head image


def _doc(path):
    return pygltflib.GLTF2().load(str(path))


def test_every_moving_part_is_keyed_at_every_frame_and_event(exports, midi):
    out, res = exports[".glb"]
    doc = _doc(out)
    song = read_song(Request(midi=midi))
    motion = song.motion(np.zeros(1))
    names = [n.name for n in doc.nodes]
    animated = {doc.nodes[c.target.node].name for c in doc.animations[0].channels}
    assert set(map(str, motion.part_names)) <= animated          # sticks, beaters, pedals, cymbals, hat
    assert set(map(str, motion.joint_names)) <= animated
    assert {"stick.L", "stick.R", "hihat.top", "beater.kick", "human"} <= set(names)
    events = np.array([e.time_s for e in song.reading.performance.events])
    frames = np.arange(res.frames) / 60.0
    stick = names.index("stick.R")
    channel = next(c for c in doc.animations[0].channels if c.target.node == stick)
    acc = doc.accessors[doc.animations[0].samplers[channel.sampler].input]
    assert acc.count == res.keys == len(sample_times(frames, events))
    assert acc.min[0] == 0.0 and acc.max[0] == pytest.approx(max(frames[-1], events.max()), abs=1e-5)
    scene = doc.scenes[0].extras
    assert scene["fps"] == 60.0 and scene["frame_count"] == res.frames
    assert len(scene["events"]) == len(events)
    partial = int(np.sum(load_asset()["bone_twist"] < 1.0))     # skin bones with a share of a twist
    assert doc.skins and len(doc.skins[0].joints) == len(motion.joint_names) + partial


def test_sample_times_hold_every_frame_and_every_event_once():
    frames = np.arange(10) / 10.0
    events = np.array([0.25, 0.3 + SAME_TIME_S / 2, 0.3 + SAME_TIME_S / 2, 0.95])
    t = sample_times(frames, events)
    assert np.all(np.diff(t) > 0)
    assert set(events) <= set(t)
    assert 0.3 not in t and 0.2 in t and len(t) == 10 - 1 + 3


def test_the_directors_cuts_are_cameras_with_their_shots(tmp_path):
    """Twelve bars, four shots: a camera per shot, keyed over its shot only."""
    out = tmp_path / "perf.gltf"
    midi = groove_midi(tmp_path / "groove.mid")
    req = Request(midi=midi, output=out, no_audio=True, config="stage", overrides=("stage=club",))
    export(req, fps=2.0)
    doc = json.loads(out.read_text())
    cams = [n for n in doc["nodes"] if "camera" in n]
    shots = shot_list(read_song(req), config_of(req))
    assert [(n["extras"]["rig"], n["extras"]["start_s"]) for n in cams] == [(s.rig, s.start_s) for s in shots]
    assert len(cams) > 1 and all(n["name"].startswith("camera.") for n in cams)
    inputs = {c["target"]["node"]: doc["accessors"][doc["animations"][0]["samplers"][c["sampler"]]["input"]]
              for c in doc["animations"][0]["channels"]}
    for n, shot in zip(cams, shots):
        keys = inputs[doc["nodes"].index(n)]
        assert keys["min"][0] >= shot.start_s - 1e-6 and keys["max"][0] < shot.end_s
    lights = doc["extensions"]["KHR_lights_punctual"]["lights"]
    assert {li["name"] for li in lights} >= {"light.key", "spot.truss"}     # the club stage's


def test_a_finish_keeps_its_texture_and_a_logo_is_baked_over_its_head(tmp_path):
    from mvrender.animation.kit import load_kit
    from mvrender.scene.finishes import head_materials, shell_material

    kit = load_kit("jazz")
    wood = pbr_of(MATERIALS[shell_material(kit.pieces["kick"])])
    assert wood.texture is not None and wood.texture.shape[2] == 3
    assert wood.base_color == pytest.approx(tuple(wood.texture.reshape(-1, 3).mean(axis=0)), abs=1e-3)
    logo = pbr_of(MATERIALS[head_materials(kit, "kick")[1]])
    texels = logo.texture.reshape(-1, 3)
    assert texels.std(axis=0).max() > 0.05         # the image over the head, not a flat mean


def test_materials_are_metallic_roughness_from_ours():
    chrome, lacquer, clear = pbr_of(MATERIALS["chrome"]), pbr_of(MATERIALS["lacquer.red"]), \
        pbr_of(MATERIALS["head.clear"])
    assert chrome.metallic == 1.0 and chrome.roughness == pytest.approx(0.05 ** 0.5)
    assert lacquer.metallic == 0.0 and lacquer.base_color == pytest.approx((0.42, 0.025, 0.03))
    assert clear.transmission == pytest.approx(0.88)
    bronze = pbr_of(MATERIALS["bronze"])              # F0 of B20 from its complex IOR
    n, k = 0.24, 3.55
    assert bronze.base_color[0] == pytest.approx(((n - 1) ** 2 + k ** 2) / ((n + 1) ** 2 + k ** 2))


@pytest.mark.slow
def test_the_mannequin_is_rigid_parts_on_the_joints_and_valid(tmp_path, midi):
    """A mannequin drummer: no skin, its pieces are meshes on the joints' nodes."""
    import dataclasses

    from mvrender.export.gltf import write_gltf
    from mvrender.export.scene_data import gather
    from mvrender.pipeline import scene_plan

    req = Request(midi=midi)
    song, cfg = read_song(req), config_of(req)
    motion = song.motion(np.arange(12) / 6.0)
    plan = scene_plan(song, cfg, motion.events)
    plan = dataclasses.replace(plan, body=plan.body.model_copy(update={"model": "mannequin"}))
    out = write_gltf(gather(plan, motion, 6.0, 2.0), tmp_path / "mannequin.glb")
    doc = _doc(out)
    assert not doc.skins
    by_name = {n.name: n for n in doc.nodes}
    for joint in ("head", "elbow.R", "knee.L", "chest"):
        assert by_name[joint].mesh is not None, joint
    assert validate_gltf(out)["issues"]["numErrors"] == 0
