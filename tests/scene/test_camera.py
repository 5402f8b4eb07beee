"""Camera rigs, keyframed paths, the lens, and the camera part of the config."""

from pathlib import Path

import numpy as np
import pytest

from mvrender.config import RIG_NAMES, CameraConfig, Keyframe, load_config
from mvrender.errors import ConfigError
from mvrender.scene.camera import Framing
from mvrender.scene.director import SongGrid

REPO = Path(__file__).resolve().parents[2]
GRID = SongGrid.regular(0.5, 4)  # 120 bpm, 4/4: a bar is 2 s


@pytest.fixture(scope="module")
def subject():
    """Where the rock kit, the head and the hands are over the demo song: what the rigs frame."""
    from mvrender.pipeline import Request, read_song

    return read_song(Request(midi=REPO / "demo" / "demo.mid", kit="rock")).subject


def _project(to_world: np.ndarray, fov: float, p: np.ndarray, aspect: float = 16 / 9):
    """Normalised image coordinates (-1..1) of world point p, and its depth."""
    inv = np.linalg.inv(to_world)
    q = inv[:3, :3] @ p + inv[:3, 3]
    t = np.tan(np.radians(fov) / 2)
    return q[0] / (q[2] * t), q[1] / (q[2] * t / aspect), q[2]


@pytest.mark.parametrize("rig", RIG_NAMES)
def test_every_rig_looks_at_its_subject_from_the_audience_side(rig, subject):
    framing = Framing(CameraConfig(rig=rig), subject, 16 / 9, GRID)
    track = framing.track(np.array([0.0, 1.0, 3.0]))
    centre = subject.points(framing.frames(rig)).mean(axis=0)
    for m, fov in zip(track.to_world, track.fov):
        x, y, z = _project(m, fov, centre)
        assert z > 0.3 and abs(x) < 0.9 and abs(y) < 0.9, (rig, x, y, z)   # in frame
        R = m[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    if rig not in ("overhead", "orbit"):
        assert track.to_world[0, 2, 3] < centre[2]  # the drummer faces -Z


def test_orbit_turns_once_per_orbit_bars_and_follows_the_tempo(subject):
    cam = CameraConfig(rig="orbit", orbit_bars=4)
    bar = 2.0
    t = np.array([0.0, 2 * bar, 4 * bar])
    framing = Framing(cam, subject, 16 / 9, GRID)
    track = framing.track(t)
    start, half, full = track.to_world[:, :3, 3]
    np.testing.assert_allclose(full, start, atol=1e-9)
    centre = framing.placed("orbit", own=True).target
    assert start[2] < centre[2] < half[2]                 # half a turn: behind the kit
    # half the tempo: the same angle takes twice as long
    slow = Framing(cam, subject, 16 / 9, SongGrid.regular(1.0, 4))
    np.testing.assert_allclose(slow.track([4 * bar]).to_world[0], track.to_world[1], atol=1e-9)


def test_handheld_sways_smoothly_within_its_amplitude_and_is_deterministic(subject):
    cam = CameraConfig(rig="handheld", handheld=0.05)
    t = np.arange(0, 10, 1 / 30)
    framing = Framing(cam, subject, 16 / 9, GRID)
    a, b = framing.track(t), Framing(cam, subject, 16 / 9, GRID).track(t)
    np.testing.assert_array_equal(a.to_world, b.to_world)
    pos = a.to_world[:, :3, 3]
    off = pos - framing.placed("handheld", own=True).origin
    assert np.abs(off).max() <= 0.05 + 1e-9 and np.abs(off).max() > 0.02
    assert np.abs(np.diff(pos, axis=0)).max() < 0.01      # no jumps between frames
    still = Framing(CameraConfig(rig="handheld", handheld=0.0), subject, 16 / 9, GRID).track(t[:3])
    np.testing.assert_allclose(still.to_world[0], still.to_world[2])


def test_a_keyframed_path_in_seconds_and_in_bars(subject):
    keys = (Keyframe(time=0.0, position=(0, 1.5, -3), target=(0, 0.9, 0), fov=40),
            Keyframe(bar=2, beat=3, position=(1, 1.5, -3), target=(0, 0.9, 0), fov=30),   # 2 + 1 = 3 s
            Keyframe(time=5.0, position=(2, 2.0, -2), target=(0, 0.9, 0)))
    cam = CameraConfig(rig="path", path=keys, fov=50)
    track = Framing(cam, subject, 16 / 9, GRID).track(np.array([-1.0, 0.0, 3.0, 5.0, 9.0, 1.5]))
    pos = track.to_world[:, :3, 3]
    np.testing.assert_allclose(pos[0], [0, 1.5, -3])      # clamped before the first key
    np.testing.assert_allclose(pos[1], [0, 1.5, -3])
    np.testing.assert_allclose(pos[2], [1, 1.5, -3])      # bar 2 beat 3 = 3 s at 120 bpm
    np.testing.assert_allclose(pos[3], [2, 2.0, -2])
    np.testing.assert_allclose(pos[4], [2, 2.0, -2])      # clamped after the last
    assert 0.0 < pos[5][0] < 1.0
    np.testing.assert_allclose(track.fov[:5], [40, 40, 30, 50, 50])


def test_focus_distance_is_the_depth_of_the_focus_point(subject):
    cam = CameraConfig(rig="front", aperture=0.02, focus="snare")
    snare = np.array([-0.16, 0.7, -0.32])
    track = Framing(cam, subject, 16 / 9, GRID).track(np.array([0.0]), focus_points=snare)
    *_, depth = _project(track.to_world[0], track.fov[0], snare)
    assert track.focus_distance[0] == pytest.approx(depth)
    fixed = Framing(CameraConfig(rig="front", focus="distance", focus_distance=2.5), subject, 16 / 9,
                    GRID).track([0.0])
    assert fixed.focus_distance[0] == 2.5


def test_position_target_and_fov_overrides_win_for_the_configs_own_rig(subject):
    plain = Framing(CameraConfig(rig="front"), subject, 16 / 9, GRID)
    cam = CameraConfig(rig="front", position=(0.3, 1.4, -3.0))
    framing = Framing(cam, subject, 16 / 9, GRID)
    o, g, _, _ = framing.pose("front", 0.0, own=True)
    np.testing.assert_allclose(o, [0.3, 1.4, -3.0])
    np.testing.assert_allclose(g, plain.placed("front").target)          # it looks at the rig's target
    o, *_ = framing.pose("front", 0.0, own=False)                         # the director's front: its own
    np.testing.assert_allclose(o, plain.placed("front").origin)
    # a target alone: the camera stands back along the rig's direction as far as the framing needs
    aimed = Framing(CameraConfig(rig="front", target=(0.0, 1.0, -0.2)), subject, 16 / 9, GRID)
    o, g, _, f = aimed.pose("front", 0.0, own=True)
    np.testing.assert_allclose(g, [0.0, 1.0, -0.2])
    np.testing.assert_allclose((o - g) / np.linalg.norm(o - g), aimed.direction("front"), atol=1e-9)
    m = aimed.track([0.0]).to_world[0]
    assert all(abs(x) <= 0.9 + 1e-9 and abs(y) <= 0.9 + 1e-9 for x, y, _ in
               (_project(m, f, p) for p in subject.points(aimed.frames("front"))))
    # an explicit fov is every rig's fov; without one, each rig has its own lens
    assert Framing(CameraConfig(rig="kick-cam", fov=30), subject, 16 / 9, GRID).pose("kick-cam", 0.0)[3] == 30
    assert plain.pose("kick-cam", 0.0)[3] != plain.pose("hihat-close", 0.0)[3]


# -- config: every field validated, one line naming file, key path and what is allowed ---------------------
@pytest.mark.parametrize("override,needle", [
    ("camera.fov=260", "camera.fov: 260 is out of range 1..179"),
    ("camera.rig=dolly", "camera.rig: 'dolly' is not allowed (allowed: 'front'"),
    ("camera.aperture=-1", "camera.aperture: -1 is out of range 0..0.5"),
    ("camera.lens=1", "camera.lens: unknown key (allowed: aperture, director"),
    ("camera.fov=wide", "camera.fov: 'wide' is not a number"),
    ("camera.rig=path", "camera: rig 'path' needs at least one [[camera.path]] keyframe"),
    ("camera.focus=distance", "focus = 'distance' needs focus_distance"),
    ("camera.position=[1,2]", "camera.position: [1, 2] has too few elements"),
    ("camera.director.min_shot_bars=0.5", "camera.director.min_shot_bars: 0.5 is out of range 1..256"),
    ("camera.director.rigs=['front','front']", "a rig is listed twice"),
    ("camera.director.rigs=['front','crane']", "camera.director.rigs.1: 'crane' is not allowed"),
])
def test_camera_config_errors_name_the_file_and_the_key(override, needle):
    with pytest.raises(ConfigError) as err:
        load_config("preview", [override])
    text = str(err.value)
    assert text.startswith("configs/preview.toml (with --set): ") and needle in text, text
    assert "\n" not in text


def test_keyframes_in_a_config_file(tmp_path):
    p = tmp_path / "path.toml"
    p.write_text('extends = "draft"\n[camera]\nrig = "path"\n'
                 '[[camera.path]]\ntime = 0.0\nposition = [0, 1.5, -3]\ntarget = [0, 0.9, 0]\n'
                 '[[camera.path]]\nbar = 3\nposition = [1, 1.5, -3]\ntarget = [0, 0.9, 0]\nfov = 30\n')
    cfg = load_config(p)
    assert cfg.camera.rig == "path" and cfg.camera.path[1].bar == 3 and cfg.render.width == 320
    p.write_text('[camera]\nrig = "path"\n[[camera.path]]\ntime = 1.0\nbar = 2\nposition = [0, 1, 0]\n'
                 'target = [0, 1, 1]\n')
    with pytest.raises(ConfigError, match=r"path.toml: camera.path.0: give exactly one of time"):
        load_config(p)
    p.write_text('[camera]\nrig = "path"\n[[camera.path]]\ntime = 1.0\nposition = [0, 1, 0]\n'
                 'target = [0, 1, 1]\nfov = 200\n')
    with pytest.raises(ConfigError, match=r"camera.path.0.fov: 200 is out of range 1..179"):
        load_config(p)
