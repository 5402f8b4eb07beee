"""The user's commands, run as a user runs them: real renders, real encodes, real errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvrender.video.mux import probe_video

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
DEMO_WAV = REPO / "demo" / "demo.wav"
CORPUS = REPO / "tests" / "data" / "corpus"   # vendored, with its licences
TINY = ["--set", "render.width=64", "--set", "render.height=36", "--set", "render.spp=2",
        "--set", "render.detail=0.5", "--quiet"]


def mvrender(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or REPO, timeout=600)


@pytest.mark.slow
def test_render_one_second_of_the_demo(tmp_path):
    out = tmp_path / "demo.mp4"
    r = mvrender("render", DEMO_MID, "--audio", DEMO_WAV, "-o", out, "--frames", "0:24",
                 "--config", "preview", "--set", "render.fps=24", *TINY)
    assert r.returncode == 0, r.stderr
    info = probe_video(out)
    assert (info.width, info.height) == (64, 36)
    assert info.n_frames == 24
    assert info.duration_s == pytest.approx(1.0, abs=1 / 24)
    assert info.has_audio and info.audio_codec == "aac" and info.video_codec == "h264"
    assert info.pix_fmt == "yuv420p"
    assert info.audio_duration_s == pytest.approx(1.0, abs=0.05)
    assert not list(tmp_path.glob(".*part*"))  # no temporary left behind


@pytest.mark.slow
def test_whole_song_length_follows_the_audio_and_resume_skips_frames(tmp_path):
    """Without --frames the video is as long as the audio; a second run reuses every frame."""

    from mvrender.video.audio import decode_audio, write_wav

    clip = tmp_path / "clip.wav"
    samples = decode_audio(DEMO_WAV, 44100, 2)[: int(0.5 * 44100)]
    write_wav(clip, samples, 44100)
    out = tmp_path / "o.mp4"
    r = mvrender("render", DEMO_MID, "--audio", clip, "-o", out, "--set", "render.fps=24", *TINY)
    assert r.returncode == 0, r.stderr
    assert probe_video(out).n_frames == 12
    frames = sorted((tmp_path / "o.frames").glob("*.png"))
    assert len(frames) == 12
    stamp = [f.stat().st_mtime_ns for f in frames]
    r = mvrender("render", DEMO_MID, "--audio", clip, "-o", out, "--set", "render.fps=24", "--force", *TINY)
    assert r.returncode == 0, r.stderr
    assert [f.stat().st_mtime_ns for f in frames] == stamp  # resumed: nothing re-rendered
    # a changed input refuses to mix frames
    r = mvrender("render", DEMO_MID, "--audio", clip, "-o", out, "--set", "render.fps=24", "--force",
                 "--hands", "simple", *TINY)
    assert r.returncode == 0, r.stderr  # --force starts over


def _one_line_error(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [line for line in r.stderr.splitlines() if line.strip() and not line.startswith("warning:")]
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.mark.parametrize("name,needle", [
    ("js_test-not-a-midi-file.mid", "MThd"),
    ("js_test-empty-file.mid", "empty file"),
    ("js_test-illegal-message-all.mid", "illegal status byte"),
    ("js_test-empty.mid", "no notes"),
])
def test_bad_midi_one_line_exit_2_no_output(tmp_path, name, needle):
    path = CORPUS / "tricky" / name
    out = tmp_path / "x.mp4"
    r = mvrender("render", path, "-o", out, *TINY)
    _one_line_error(r, name)
    assert needle.lower() in r.stderr.lower()
    assert not out.exists() and not list(tmp_path.iterdir())


def test_missing_midi_and_bad_audio(tmp_path):
    r = mvrender("render", tmp_path / "nope.mid", "-o", tmp_path / "x.mp4", *TINY)
    _one_line_error(r, "nope.mid")
    bad = tmp_path / "song.wav"
    bad.write_text("this is not audio")
    r = mvrender("render", DEMO_MID, "--audio", bad, "-o", tmp_path / "x.mp4", *TINY)
    _one_line_error(r, "song.wav")
    assert not (tmp_path / "x.mp4").exists()
    assert not (tmp_path / "x.frames").exists() or not list((tmp_path / "x.frames").glob("*.png"))


def test_no_percussion_is_a_clear_error(tmp_path):
    import mido

    mid = mido.MidiFile()
    tr = mido.MidiTrack([mido.Message("note_on", channel=0, note=60, velocity=90, time=0),
                         mido.Message("note_off", channel=0, note=60, velocity=0, time=480)])
    mid.tracks.append(tr)
    p = tmp_path / "piano.mid"
    mid.save(p)
    r = mvrender("check", p)
    _one_line_error(r, "piano.mid", "no percussion")


def test_config_typo_names_file_and_key(tmp_path):
    r = mvrender("render", DEMO_MID, "-o", tmp_path / "x.mp4", "--set", "camera.fov=260")
    _one_line_error(r, "camera.fov", "260")
    cfg = tmp_path / "mine.toml"
    cfg.write_text("[render]\nwidht = 640\n")
    r = mvrender("render", DEMO_MID, "-o", tmp_path / "x.mp4", "--config", cfg)
    _one_line_error(r, "mine.toml", "render.widht", "unknown key")


def test_existing_output_is_not_overwritten(tmp_path):
    out = tmp_path / "x.mp4"
    out.write_bytes(b"precious")
    r = mvrender("render", DEMO_MID, "-o", out, *TINY)
    _one_line_error(r, "x.mp4", "--force")
    assert out.read_bytes() == b"precious"


def test_check_json_and_motion_times(tmp_path):
    r = mvrender("check", DEMO_MID, "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["events_played"] == rep["events_read"] > 100 and rep["dropped"] == []
    assert rep["per_limb"]["RF"] == rep["per_type"]["BASS"]
    times = tmp_path / "t.txt"
    times.write_text("0.5\n1.25\n3.0\n")
    out = tmp_path / "m.npz"
    r = mvrender("motion", DEMO_MID, "--times", times, "-o", out)
    assert r.returncode == 0, r.stderr
    z = np.load(out)
    np.testing.assert_allclose(z["frame_times"], [0.5, 1.25, 3.0])
    assert z["joint_world"].shape[0] == 3


@pytest.mark.slow
def test_still_renders_in_the_scalar_variant_without_llvm(tmp_path):
    """Where drjit's LLVM backend cannot start, mvrender falls back to scalar_rgb: the same still, with a
    warning (its buffers are other types, so every vertex write must use the variant's own)."""
    from PIL import Image

    env = {**os.environ, "MVRENDER_VARIANT": "scalar_rgb"}
    args = [sys.executable, "-m", "mvrender", "still", str(DEMO_MID), "--time", "3", *TINY[:6]]
    scalar = subprocess.run([*args, "-o", str(tmp_path / "s.png")], capture_output=True, text=True,
                            cwd=REPO, timeout=600, env=env)
    assert scalar.returncode == 0, scalar.stderr
    assert "scalar_rgb" in scalar.stderr
    r = mvrender("still", DEMO_MID, "--time", "3", *TINY[:6], "-o", tmp_path / "l.png")
    assert r.returncode == 0, r.stderr
    a = np.asarray(Image.open(tmp_path / "s.png"), dtype=float)
    b = np.asarray(Image.open(tmp_path / "l.png"), dtype=float)
    assert a.shape == b.shape == (36, 64, 3)
    # 2 spp each: per-pixel noise differs, the picture (where the kit and drummer are) does not
    assert abs(a.mean() - b.mean()) < 0.05 * b.mean()
    assert np.abs(a - b).mean() < 16
