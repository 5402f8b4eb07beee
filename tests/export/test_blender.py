"""Blender itself imports the exports (glTF, USD, BVH) with its own importers: at every event time the
stick tips and the kick's beater are where our Motion's sites are, within 1 mm, and the frame rate and
the length are the song's."""

from __future__ import annotations

import numpy as np
import pytest

from mvrender.animation.kit import BEATER_RADIUS
from mvrender.export.usd import prim_name
from mvrender.pipeline import Request, read_song
from tests.export.conftest import blender_probe, ours_from_blender

pytestmark = pytest.mark.slow
TOLERANCE_M = 1e-3
SITES = ("stick_tip.L", "stick_tip.R", "beater.R")


def _events_and_sites(midi):
    """(event times (E,), {site: (E, 3) our Motion's positions at them})."""
    song = read_song(Request(midi=midi))
    times = np.array([e.time_s for e in song.reading.performance.events])
    motion = song.motion(times)
    return times, {s: motion.site(s).astype(np.float64) for s in SITES}


def _site_error(report: dict, names: dict[str, str], expect: dict[str, np.ndarray],
                shift: dict[str, np.ndarray]) -> dict[str, float]:
    """The worst distance (m) per site between Blender's object (``names[site]``) and ours."""
    worst = {}
    for site, obj in names.items():
        got = np.array([ours_from_blender(np.array(s["objects"][obj])[:3, 3]) for s in report["samples"]])
        worst[site] = float(np.max(np.linalg.norm(got + shift.get(site, 0.0) - expect[site], axis=1)))
    return worst


def _check_length(report: dict, res) -> None:
    """The keys span the song: frame 0 to the last frame (or a later event), at the export's fps."""
    assert report["key_first"] == pytest.approx(0.0, abs=1e-6)
    last_frame = res.frames - 1
    assert last_frame <= report["key_last"] < last_frame + 1


@pytest.mark.parametrize("suffix", [".glb", ".usda"])
def test_blender_imports_the_scene_and_the_sites_are_ours_at_every_event(exports, midi, suffix):
    """glTF at the default 60 fps, USD at 24: keyed at every event, so exactly there."""
    out, res = exports[suffix]
    fps = res.fps
    times, expect = _events_and_sites(midi)
    fmt = "gltf" if suffix == ".glb" else "usd"
    names = {s: f"site.{s}" if fmt == "gltf" else prim_name(f"site.{s}") for s in SITES}
    report = blender_probe(fmt, out, fps, times, objects=names.values())
    worst = _site_error(report, names, expect, {"beater.R": np.array([0.0, 0.0, -BEATER_RADIUS])})
    assert max(worst.values()) < TOLERANCE_M, worst
    _check_length(report, res)
    assert report["cameras"] and len(report["lights"]) >= 3
    assert len(report["images"]) >= 2          # the rock kit's sparkle wrap and its front-head logo
    if fmt == "usd":
        assert report["frame_start"] == 0 and report["frame_end"] == res.frames - 1


def test_blender_imports_the_bvh_at_its_frame_rate_and_the_stick_tips_are_ours(exports, midi):
    """BVH holds frames only: at the frame nearest each event, the grips' bones end at our stick tips."""
    out, res = exports[".bvh"]
    fps = res.fps
    song = read_song(Request(midi=midi))
    events = np.array([e.time_s for e in song.reading.performance.events])
    frames = np.round(events * fps) / fps
    motion = song.motion(frames)
    report = blender_probe("bvh", out, fps, frames, bone_tails=[("perf", "grip.L"), ("perf", "grip.R")])
    assert report["fps"] == pytest.approx(fps, rel=1e-6)
    assert report["key_last"] - report["key_first"] == res.frames - 1
    for k, side in enumerate("LR"):
        got = np.array([ours_from_blender(s["bone_tails"][k]) for s in report["samples"]])
        err = np.linalg.norm(got - motion.site(f"stick_tip.{side}"), axis=1)
        assert err.max() < TOLERANCE_M, (side, err.max())


@pytest.mark.parametrize("suffix", [".glb", ".usda"])
def test_blender_skins_the_human_as_the_export_says(exports, midi, suffix):
    """Blender's deformed human is the linear blend of the exported skin bones (within 1 mm, as point
    sets); against our dual quaternion skin it differs by a few centimetres at most where a joint bends."""
    from scipy.spatial import cKDTree

    from mvrender.scene.human import HumanBody

    out, res = exports[suffix]
    song = read_song(Request(midi=midi))
    times = np.array([e.time_s for e in song.reading.performance.events])[[2, 7]]
    report = blender_probe("gltf" if suffix == ".glb" else "usd", out, res.fps, times, meshes="human")
    body = HumanBody(song.library.skeleton)
    motion = song.motion(times)
    order = [list(motion.joint_names).index(n) for n in body.skeleton.names]
    v = body.rest_vertices.astype(np.float64)
    for f, sample in enumerate(report["samples"]):
        got = np.array([ours_from_blender(p) for p in sample["meshes"]])
        T = body.transforms(motion.joint_world[f, order].astype(np.float64))[body.bones]     # (V, 4, 4, 4)
        linear = np.einsum("vk,vkij,vj->vi", body.weights, T[..., :3, :3], v) \
            + np.einsum("vk,vki->vi", body.weights, T[..., :3, 3])
        assert len(got) >= len(v)
        assert cKDTree(got).query(linear)[0].max() < TOLERANCE_M
        assert cKDTree(got).query(body.pose(motion.joint_world[f, order])[0])[0].max() < 0.04
