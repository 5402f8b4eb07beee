"""`mvrender render --audio song.wav` with no MIDI file: the drums are transcribed first (said on stdout,
cached in the work dir), the song renders, and every stroke's contact frame is the frame where its sound
starts in the muxed MP4 — the sync test of tests/video/test_sync.py on transcribed input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvrender.video.audio import detect_onsets
from mvrender.video.mux import extract_audio, probe_video
from tests.transcribe.groove import groove_clip, render_clip
from tests.video.test_sync import FPS, SR, TINY, contact_frames

REPO = Path(__file__).resolve().parents[2]
FRAMES = 36                 # 1.5 s at 24 fps
TRANSCRIPTION_S = 0.012     # how far a transcribed hit may sit from its sound's start (measured: ≤ 8 ms)


def mvrender(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def song(tmp_path_factory):
    """Four seconds of the held-out gospel groove through FluidSynth, with a Freedoom song's bass and
    chords under it."""
    from tests.transcribe.conftest import HELD_OUT, _need_fluidsynth

    _need_fluidsynth()
    d = tmp_path_factory.mktemp("song")
    return render_clip(groove_clip(HELD_OUT, 10.0, 4.0), d, "freedoom_d_read_m.mid")


@pytest.mark.slow
def test_render_with_only_audio_transcribes_first_and_is_in_sync(song, tmp_path):
    out, work = tmp_path / "song.mp4", tmp_path / "frames"
    r = mvrender("render", "--audio", song, "-o", out, "--work-dir", work, "--frames", f"0:{FRAMES}", *TINY)
    assert r.returncode == 0, r.stderr
    assert "no MIDI file given; transcribed the drums:" in r.stdout and "kick" in r.stdout
    midi = work / "transcribed.mid"
    assert midi.is_file() and probe_video(out).n_frames == FRAMES

    from mvrender.pipeline import Request, plan_render

    plan = plan_render(Request(midi=midi, audio=song, overrides=[a for a in TINY if a.startswith("render.")],
                               force=True, output=Path("/nonexistent/unused.mp4")))
    onsets = detect_onsets(extract_audio(out, SR), SR)
    # the left foot's hi-hat pedal strokes are left out: the foot rests on the pedal, so the frame of least
    # height difference is not a contact frame (the sync test's measure is for sticks and beaters)
    strokes = [s for s in contact_frames(plan.job.motion, FRAMES / FPS - 0.1) if s[1] != "HIHATPEDAL"]
    assert len(strokes) >= 8
    for t, typ, frame in strokes:
        o = onsets[np.argmin(np.abs(onsets - t))]
        assert abs(o - t) < TRANSCRIPTION_S, f"{typ} transcribed at {t:.3f} s, its sound starts at {o:.4f} s"
        assert abs(frame - o * FPS) <= 0.5 + 0.03 + TRANSCRIPTION_S * FPS, (
            f"{typ} at {t:.3f} s: contact frame {frame}, sound starts at frame {o * FPS:.2f}")

    # the same command again: the transcription and the frames are reused
    stamps = {p.name: p.stat().st_mtime_ns for p in [midi, *work.glob("[0-9]*.png")]}
    r = mvrender("render", "--audio", song, "-o", out, "--work-dir", work, "--frames", f"0:{FRAMES}",
                 "--force", *TINY)
    assert r.returncode == 0, r.stderr
    assert "using the drums transcribed earlier" in r.stdout
    assert {p.name: p.stat().st_mtime_ns for p in [midi, *work.glob("[0-9]*.png")]} == stamps


def test_render_without_midi_or_audio_is_one_line_exit_2(tmp_path):
    r = mvrender("render", "-o", tmp_path / "x.mp4")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "no MIDI file given" in r.stderr and "--audio" in r.stderr
    assert not any(tmp_path.iterdir())


def test_render_from_audio_that_will_not_decode_writes_nothing(tmp_path):
    bad = tmp_path / "song.wav"
    bad.write_text("not a sound\n" * 100)
    r = mvrender("render", "--audio", bad, "-o", tmp_path / "out" / "x.mp4", "--work-dir", tmp_path / "w")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cannot decode audio" in r.stderr, r.stderr
    assert not (tmp_path / "w").exists() and not list((tmp_path / "out").glob("*.mp4"))


def test_render_from_audio_with_a_bad_kit_refuses_before_transcribing(song, tmp_path):
    r = mvrender("render", "--audio", song, "--kit", "no-such-kit", "-o", tmp_path / "x.mp4", "--work-dir",
                 tmp_path / "w")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no-such-kit" in r.stderr, r.stderr
    assert not (tmp_path / "w").exists()
