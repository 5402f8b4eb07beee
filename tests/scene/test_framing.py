"""Shots that frame the player: every rig on every kit at 16:9, 9:16 and 1:1 keeps what it frames inside the
picture with a margin (from the projection that ``still --json`` prints), the default shot shows the face
(Mitsuba's rays through the loaded scene), and ``still --json`` through the real command."""

import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from mvrender.config import RIG_NAMES, load_config
from mvrender.scene.camera import RIGS, Framing, light_panels
from mvrender.scene.framing import fit_camera, frame_boxes, head_visible, image_box, project
from mvrender.scene.stage import load_stage, look_at_matrix
from mvrender.scene.view import staged_framing

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
KITS = ("rock", "jazz", "metal", "rock-lefty")
ASPECTS = {"16:9": 16 / 9, "9:16": 9 / 16, "1:1": 1.0}
SIZES = {"16:9": (320, 180), "9:16": (180, 320), "1:1": (240, 240)}
EDGE = 0.02          # what a rig frames stays this far (a fraction of the frame) inside every edge
TIMES = (0.6, 6.2, 11.6, 13.15)   # a groove, the ride section, the tom fill, the crash after it


@cache
def song(kit: str):
    from mvrender.pipeline import Request, read_song

    return read_song(Request(midi=DEMO_MID, kit=kit))


@cache
def framing_of(kit: str, aspect: str) -> Framing:
    """The rigs placed for the demo on ``kit`` in a frame of ``aspect``, as a render places them (the
    studio's lights kept out of the wide shots)."""
    w, h = SIZES[aspect]
    cfg = load_config("draft", [f"render.width={w}", f"render.height={h}"])
    return staged_framing(cfg, song(kit).subject, song(kit).grid)


def framed(framing: Framing, rig: str) -> list[str]:
    """The parts that must be inside the frame: the named subject of a close-up, else head, hands, kit."""
    if rig in ("hihat-close", "kick-cam"):
        return list(framing.frames(rig))
    return ["head", "hand.L", "hand.R", "kit"]


def inside(box, edge=EDGE) -> bool:
    return box is not None and box[0] >= edge and box[1] >= edge and box[2] <= 1 - edge and box[3] <= 1 - edge


def test_the_nearest_camera_that_frames_points_touches_the_margin_and_centres_them():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.5, 0.5, (200, 3)) + [0.0, 1.0, 0.0]
    for forward, aspect in (((0.2, -0.3, 1.0), 16 / 9), ((1.0, -0.1, 0.3), 9 / 16), ((0.0, -0.2, 1.0), 1.0)):
        origin, target = fit_camera(pts, forward, (0, 1, 0), 40.0, aspect, margin=0.05)
        m = look_at_matrix(origin, target)
        x0, y0, x1, y1 = image_box(pts, m, 40.0, aspect)
        assert min(x0, y0) >= 0.05 - 1e-9 and max(x1, y1) <= 0.95 + 1e-9
        # tight: one axis touches the margin on both sides, the other is centred
        assert (x0 == pytest.approx(0.05) and x1 == pytest.approx(0.95)) or \
               (y0 == pytest.approx(0.05) and y1 == pytest.approx(0.95))
        assert x0 + x1 == pytest.approx(1.0) and y0 + y1 == pytest.approx(1.0)
        nearer = origin + 0.02 * (target - origin)          # a step closer no longer frames them
        assert not inside(image_box(pts, look_at_matrix(nearer, target), 40.0, aspect), 0.05 - 1e-6)


@pytest.mark.parametrize("aspect", ASPECTS)
@pytest.mark.parametrize("kit", KITS)
@pytest.mark.parametrize("rig", RIG_NAMES)
def test_every_rig_frames_its_subject_on_every_kit_and_aspect(rig, kit, aspect):
    s, framing = song(kit), framing_of(kit, aspect)
    turn = np.linspace(0.0, 16 * 2.0, 33) if rig in ("orbit", "handheld") else np.array([0.0])
    track = framing.track(turn, [(rig, 0.0)] * len(turn))       # an orbit's whole turn, a handheld's sway
    for m, fov in zip(track.to_world, track.fov):
        # over the whole song: each part's bounds, which hold every frame of it
        for part in framed(framing, rig):
            points = s.subject.parts[part] if part != "head" else s.subject.points(["head"])
            assert inside(image_box(points, m, fov, ASPECTS[aspect])), (part, image_box(points, m, fov,
                                                                                         ASPECTS[aspect]))
    # and frame by frame, as `still --json` reports them
    motion = s.motion(np.array(TIMES))
    track = framing.track(np.array(TIMES), [(rig, 0.0)] * len(TIMES))
    for i in range(len(TIMES)):
        boxes = frame_boxes(s.subject, motion, i, track.to_world[i], track.fov[i], ASPECTS[aspect])
        if rig == "hihat-close":
            boxes = {framing.subject.hihat_hand: boxes[framing.subject.hihat_hand],
                     "hihat": image_box(s.subject.parts["hihat"], track.to_world[i], track.fov[i],
                                        ASPECTS[aspect])}
        elif rig == "kick-cam":
            boxes = {"pedals": image_box(s.subject.parts["pedals"], track.to_world[i], track.fov[i],
                                         ASPECTS[aspect])}
        assert all(inside(b) for b in boxes.values()), (TIMES[i], boxes)


@pytest.mark.parametrize("kit", KITS)
def test_wide_shots_fill_the_frame_show_no_light_and_close_ups_are_close(kit):
    """The framing is tight, not merely inside: a wide shot's subject spans most of the binding axis, no
    light panel of the studio is in its picture, and the close-ups stand nearer than the wide shots."""
    s = song(kit)
    panels = light_panels(load_stage("studio"))
    for name, aspect in ASPECTS.items():
        framing = framing_of(kit, name)
        for rig in ("front", "three-quarter", "overhead", "handheld"):
            m = framing.track([0.0], [(rig, 0.0)]).to_world[0]
            pts = s.subject.points(framing.frames(rig))
            fov = framing.placed(rig).fov
            x0, y0, x1, y1 = image_box(pts, m, fov, aspect)
            assert max(x1 - x0, y1 - y0) > (0.85 if rig != "handheld" else 0.7), (rig, aspect)
            xy, z = project(panels, m, fov, aspect)
            assert not np.any((z > 0) & np.all((xy >= 0) & (xy <= 1), axis=1)), (rig, aspect)
        dist = {r: np.linalg.norm(framing.placed(r).origin - framing.placed(r).target) for r in RIGS}
        assert dist["kick-cam"] < dist["hihat-close"] < min(dist["front"], dist["three-quarter"])


@pytest.mark.parametrize("kit", KITS)
def test_the_default_shot_looks_at_the_face_past_the_stands_and_cymbals(kit):
    """The default rig (three-quarter) stands on the side away from the hi-hat, and no shell, cymbal,
    stand or limb is between its camera and the face, on every kit and aspect."""
    s = song(kit)
    assert load_config("preview").camera.rig == "three-quarter"
    hat = next(p.position[0] for p in s.kit.pieces.values() if p.kind == "hihat")
    face = s.subject.sight_points("face")
    for aspect in ASPECTS:
        p = framing_of(kit, aspect).placed("three-quarter")
        assert np.sign(p.origin[0] - p.target[0]) == -np.sign(hat)
        assert np.mean(s.subject.sightlines.blocked(p.origin, face)) <= 0.1, aspect


@pytest.fixture(scope="module")
def face_reports():
    """shot_report (what `still --json` prints) of the default rig at the four times, each kit, 16:9, from
    the real loaded Mitsuba scene (rays only: no frame is rendered); "hidden": head_visible from behind a
    cymbal."""
    from mvrender.pipeline import frame_renderer, shot_report

    cfg = load_config("draft", ["render.width=64", "render.height=36", "render.detail=0.5"])
    out = {}
    for kit in KITS:
        s = song(kit)
        motion = s.motion(np.array(TIMES))
        renderer = frame_renderer(s, cfg, motion.frames(0, 1))
        out[kit] = [shot_report(renderer, motion.frames(i, i + 1), t) for i, t in enumerate(TIMES)]
        if kit == "rock":   # the control that head_visible can fail: a camera behind the crash2 cymbal
            head = motion.joint("head")[-1]
            crash = np.array(s.kit.pieces["crash2"].position)
            eye = head[:3, 3] + 2.2 * (crash - head[:3, 3])
            out["hidden"] = head_visible(renderer.scene.scene, eye, s.subject.head, head)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kit", KITS)
def test_the_face_is_visible_in_the_default_shot(kit, face_reports):
    for report in face_reports[kit]:
        assert report["rig"] == "three-quarter"
        assert report["head_visible"] >= 0.8, report
        assert inside(report["boxes"]["head"])


@pytest.mark.slow
def test_head_visible_sees_a_cymbal_in_front_of_the_face(face_reports):
    assert face_reports["hidden"] < 0.6


@pytest.mark.slow
def test_still_json_prints_the_camera_and_what_the_frame_shows(tmp_path):
    out = tmp_path / "s.png"
    sets = ["render.width=48", "render.height=64", "render.spp=1", "render.detail=0.5", "camera.rig=front"]
    r = subprocess.run([sys.executable, "-m", "mvrender", "still", str(DEMO_MID), "--time", "6.2", "--config",
                        "draft", *(a for k in sets for a in ("--set", k)), "-o", str(out), "--json"],
                       capture_output=True, text=True, cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert out.exists() and report["image"] == str(out) and report["rig"] == "front"
    assert (report["width"], report["height"]) == (48, 64)
    cam = report["camera"]
    assert set(report["boxes"]) == {"head", "hand.L", "hand.R", "kit"}
    assert all(inside(b) for b in report["boxes"].values()), report["boxes"]
    assert 0.8 <= report["head_visible"] <= 1.0
    # the same numbers as the projection in this process: the camera looks from position at target
    s = song("rock")
    framing = staged_framing(load_config("draft", sets), s.subject, s.grid)
    origin, target, up, fov = framing.pose("front", 6.2, own=True)
    np.testing.assert_allclose(cam["position"], origin, atol=1e-4)
    np.testing.assert_allclose(cam["target"], target, atol=1e-4)
    assert cam["fov"] == pytest.approx(fov, abs=1e-3)
    xy, _ = project(s.subject.parts["kit"], look_at_matrix(origin, target, up), fov, 48 / 64)
    np.testing.assert_allclose(report["boxes"]["kit"], [*xy.min(axis=0), *xy.max(axis=0)], atol=1e-4)
