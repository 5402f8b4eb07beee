"""The auto-director's cuts, the song grid it stands on, and the music-driven light cues."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvrender.animation.kit import load_kit
from mvrender.animation.motion import EVENT_DTYPE
from mvrender.config import CameraConfig, CuesConfig, DirectorConfig
from mvrender.scene.camera import Framing
from mvrender.scene.director import SongGrid, _visibility, find_fills, format_cuts, plan_shots, shot_at
from mvrender.scene.lights import LightCues, section_starts

REPO = Path(__file__).resolve().parents[2]
GRID = SongGrid.regular(0.5, 4)     # 120 bpm 4/4: bar n (1-based) starts at 2(n-1) s
TOMS = ("HIGHTOM", "MIDTOM", "FLOORTOM")


def song() -> np.ndarray:
    """16 bars of a rock groove; a one-bar tom fill in bar 8 into a crash on bar 9, a two-beat fill at the
    end of bar 11 into a crash on bar 12, and a crash without a fill on bar 14 beat 3."""
    ev = []
    for bar in range(16):
        t0 = 2.0 * bar
        if bar == 7:
            ev += [(t0 + 0.125 * i, TOMS[i // 6], "R" if i % 2 else "L", 0.8) for i in range(16)]
            continue
        for i in range(8):
            if bar == 10 and i >= 4:
                ev.append((t0 + 0.25 * i, TOMS[(i - 4) // 2], "R", 0.8))
                ev.append((t0 + 0.25 * i + 0.125, TOMS[(i - 4) // 2], "L", 0.7))
                continue
            ev.append((t0 + 0.25 * i, "HIHATCLOSED", "R", 0.6))
        for beat in range(4):
            if bar == 10 and beat >= 2:
                continue
            ev.append((t0 + 0.5 * beat, "BASS" if beat % 2 == 0 else "SNARE", "RF" if beat % 2 == 0 else "L",
                       0.9))
    ev += [(16.0, "CRASH", "R", 1.0), (22.0, "CRASH", "R", 0.9), (27.0, "CRASH", "R", 0.7)]
    out = np.array(sorted(ev), dtype=EVENT_DTYPE)
    return out


@pytest.fixture(scope="module")
def kit():
    return load_kit("rock")


@pytest.fixture(scope="module")
def subject():
    """Where the rock kit, the head and the hands are over the demo song: what the rigs frame."""
    from mvrender.pipeline import Request, read_song

    return read_song(Request(midi=REPO / "demo" / "demo.mid", kit="rock")).subject


def framing(cam: CameraConfig, subject) -> Framing:
    return Framing(cam, subject, 16 / 9, GRID)


def test_song_grid_positions_and_times():
    assert GRID.time_of(3, 2) == pytest.approx(4.5)
    assert GRID.bar_beat(4.5) == (3, pytest.approx(2.0))
    assert float(GRID.bar_position(5.0)) == pytest.approx(2.5)
    assert GRID.bar_length(7.0) == pytest.approx(2.0) and GRID.beat_length(7.0) == pytest.approx(0.5)
    short = SongGrid(np.array([0.0, 0.5, 1.0, 1.5, 2.0]), np.array([0.0, 2.0]))
    assert float(short.bar_position(5.0)) == pytest.approx(2.5)        # extrapolates past the end
    assert short.time_of(3, 2) == pytest.approx(4.5)


def test_the_meter_is_guessed_from_onsets_when_no_midi_is_given():
    guess = SongGrid.from_events(song()["time_s"])
    assert guess.beat_length(3.0) == pytest.approx(0.5, abs=0.01)
    assert guess.bar_length(3.0) == pytest.approx(2.0, abs=0.04)


def test_fills_and_the_crashes_that_end_them():
    fills = find_fills(song(), GRID)
    assert [(round(f.start_s, 3), f.crash_s) for f in fills] == [(14.0, 16.0), (21.0, 22.0)]
    assert all(f.toms >= 4 for f in fills)


def test_cuts_fall_on_phrases_fills_and_crashes_never_two_within_a_bar(kit, subject):
    cam = CameraConfig(rig="auto")
    shots = plan_shots(song(), GRID, kit, framing(cam, subject))
    starts = [s.start_s for s in shots]
    assert starts == [0.0, 8.0, 14.0, 16.0, 22.0, 24.0]
    why = {s.start_s: s.reason for s in shots}
    assert why[8.0] == "phrase" and why[14.0] == "fill" and "crash after fill" in why[16.0]
    assert why[22.0] == "crash after fill"          # the 2-beat fill at 21 s is too close to hold a shot
    assert np.all(np.diff(starts) >= 2.0)            # one bar
    assert shots[0].rig == cam.director.rigs[0]
    assert all(a.rig != b.rig for a, b in zip(shots, shots[1:]))
    assert shots[-1].end_s == np.inf and shot_at(shots, 15.0).start_s == 14.0


def test_the_director_is_deterministic_and_honours_its_settings(kit, subject):
    cam = CameraConfig(rig="auto")
    first = plan_shots(song(), GRID, kit, framing(cam, subject))
    assert first == plan_shots(song(), GRID, kit, framing(cam, subject))
    two = CameraConfig(rig="auto", director=DirectorConfig(min_shot_bars=2))
    starts = [s.start_s for s in plan_shots(song(), GRID, kit, framing(two, subject))]
    assert np.all(np.diff(starts) >= 4.0)
    one = CameraConfig(rig="auto", director=DirectorConfig(rigs=("front",)))
    assert {s.rig for s in plan_shots(song(), GRID, kit, framing(one, subject))} == {"front"}
    plain = CameraConfig(rig="auto", director=DirectorConfig(crash_after_fill=False, fill_cut=False,
                                                             phrase_bars=8))
    assert [s.start_s for s in plan_shots(song(), GRID, kit, framing(plain, subject))] == [0.0, 16.0]


def test_a_tom_fill_gets_a_shot_that_shows_the_toms(kit, subject):
    cam = CameraConfig(rig="auto")
    shots = plan_shots(song(), GRID, kit, framing(cam, subject))
    fill_shot = shot_at(shots, 14.5)
    frame = framing(cam, subject)
    o, g, up, fov = frame.pose(fill_shot.rig, 14.5, since=fill_shot.start_s)
    for t in TOMS:
        diameter = kit.pieces[kit.events[t].piece].diameter
        assert _visibility(kit.hit_point(t), diameter, o, g, up, fov, frame.aspect) > 0, (fill_shot.rig, t)
    # and no rig it could have cut to (any but the groove's shot before it) shows them clearly better
    before = shot_at(shots, 10.0)
    score = lambda *pose: sum(_visibility(kit.hit_point(t), 0.3, *pose) for t in TOMS)  # noqa: E731
    others = [score(*frame.pose(r, 14.5, since=fill_shot.start_s)) for r in cam.director.rigs
              if r != before.rig]
    assert score(o, g, up, fov) >= max(others) - 0.04 * len(TOMS)


def test_format_cuts_prints_bar_and_beat(kit, subject):
    lines = format_cuts(plan_shots(song(), GRID, kit, framing(CameraConfig(rig="auto"), subject)), GRID)
    assert "bar.beat" in lines[0] and len(lines) == 7
    assert "8.1" in lines[3] and "fill" in lines[3] and "to end" in lines[-1]


def test_check_cuts_prints_the_demo_cut_list():
    r = subprocess.run([sys.executable, "-m", "mvrender", "check", REPO / "demo" / "demo.mid", "--cuts",
                        "--config", "stage"], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "crash after fill" in r.stdout and "phrase" in r.stdout and "three-quarter" in r.stdout


# -- light cues ------------------------------------------------------------------------------------------
def test_accent_flashes_with_the_crash_and_decays_like_the_cymbal(kit):
    cfg = CuesConfig(enabled=True)
    cues = LightCues(cfg, kit, song(), GRID)
    assert [s.name for s in cues.spots] == ["cue_accent_crash", "cue_wash_0", "cue_wash_1", "cue_wash_2"]
    eta = kit.cymbal_params("crash")[0]
    peak = cfg.accent.intensity * np.asarray(cfg.accent.colour)
    np.testing.assert_allclose(cues.at(15.99)["cue_accent_crash"][0], 0.0, atol=1e-9)
    np.testing.assert_allclose(cues.at(16.0)["cue_accent_crash"][0], peak * 1.0)
    np.testing.assert_allclose(cues.at(16.5)["cue_accent_crash"][0], peak * eta ** 0.5, rtol=1e-6)
    assert cues.at(16.5)["cue_accent_crash"][1] == pytest.approx(eta ** 0.5)   # sampling weight follows
    timed = LightCues(CuesConfig(enabled=True, accent={"decay_s": 0.25}), kit, song(), GRID)
    np.testing.assert_allclose(timed.at(16.25)["cue_accent_crash"][0], peak * np.exp(-1.0), rtol=1e-6)
    assert LightCues(CuesConfig(), kit, song(), GRID).spots == []               # off by default


def test_the_wash_changes_colour_per_section(kit):
    cfg = CuesConfig(enabled=True, wash={"section_bars": 4, "fade_beats": 1.0})
    assert list(section_starts(song(), GRID, 4)) == [0.0, 8.0, 16.0, 22.0, 24.0]
    cues = LightCues(cfg, kit, song(), GRID)
    cols = [np.asarray(c) for c in cfg.wash.colours]
    for k, t in enumerate([4.0, 12.0, 20.0, 23.0, 28.0]):
        np.testing.assert_allclose(cues.wash_colour(t), cols[k % len(cols)])
    mid = cues.wash_colour(8.25)                   # half-way through the one-beat crossfade
    np.testing.assert_allclose(mid, 0.5 * (cols[0] + cols[1]))
    rgb, weight = cues.at(12.0)["cue_wash_0"]
    np.testing.assert_allclose(rgb, cfg.wash.intensity * cols[1])
