"""Audio and sync, end to end: the contact frame of every stroke is the frame in which its sound starts
(± half a frame) in the muxed MP4; --audio-offset; the video lasts as long as the audio in every format
(or the MIDI when there is none); synthesised drums when no audio is given, silence with --no-audio."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvrender.video.audio import decode_audio, detect_onsets, ffmpeg_exe, probe_audio, synthesize, write_wav
from mvrender.video.mux import extract_audio, probe_video

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
DEMO_WAV = REPO / "demo" / "demo.wav"
FPS = 24
TINY = ["--set", "render.width=64", "--set", "render.height=36", "--set", "render.spp=1",
        "--set", "render.detail=0.5", "--set", f"render.fps={FPS}", "--quiet"]
SR = 44100
CLIP = 48  # frames: two seconds of the demo


def mvrender(*args):
    return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, timeout=600)


def contact_frames(motion, t_max: float) -> list[tuple[float, str, int]]:
    """(event time, type, contact frame) for every stroke before t_max: the frame where the limb's
    effector (stick tip, beater, foot) is nearest the event's hit point, among the frames nearer this
    stroke than the same limb's strokes before and after it (after a soft tap the stick rests near the
    drum, and that rest belongs to the tap, not to the accent that follows it)."""
    sites = list(motion.site_names)
    effector = {"L": "stick_tip.L", "R": "stick_tip.R", "RF": "beater.R", "LF": "foot.L"}
    times = {limb: np.sort([float(e["time_s"]) for e in motion.events if str(e["limb"]) == limb])
             for limb in effector}
    out = []
    for ev in motion.events:
        t, typ, limb = float(ev["time_s"]), str(ev["type"]), str(ev["limb"])
        if t >= t_max or effector.get(limb) not in sites or f"hit.{typ}" not in sites:
            continue
        near = np.arange(max(0, int(t * FPS) - 3), min(len(motion.frame_times), int(t * FPS) + 5))
        own = times[limb]
        before, after = own[own < t - 1e-6], own[own > t + 1e-6]
        lo = (before[-1] + t) / 2 if before.size else -np.inf
        hi = (after[0] + t) / 2 if after.size else np.inf
        ft = np.asarray(motion.frame_times)[near]
        ours = (ft >= lo) & (ft <= hi)   # none when the limb's strokes are under a frame apart: the nearest
        near = near[ours] if ours.any() else near[[np.argmin(np.abs(ft - t))]]
        eff = motion.site_world[near, sites.index(effector[limb])]
        hit = motion.site_world[near, sites.index(f"hit.{typ}")]
        if limb == "LF":  # the foot presses the pedal: compare heights only
            d = np.abs(eff[:, 1] - hit[:, 1])
        else:
            d = np.linalg.norm(eff - hit, axis=1)
        out.append((t, typ, int(near[np.argmin(d)])))
    return out


def song_motion(overrides=()):
    from mvrender.pipeline import Request, plan_render

    plan = plan_render(Request(midi=DEMO_MID, audio=DEMO_WAV,
                       overrides=[a for a in TINY if a.startswith("render.")], force=True,
                       output=Path("/nonexistent/unused.mp4")))
    return plan.job.motion


def assert_in_sync(mp4: Path, motion, frames: int, shift_s: float = 0.0):
    """Every stroke's contact frame is the frame in which an onset of the muxed audio starts (± ½ frame)."""
    audio = extract_audio(mp4, SR)
    onsets = detect_onsets(audio, SR) - shift_s
    strokes = contact_frames(motion, frames / FPS - 0.1 - max(shift_s, 0.0))  # (sounds the cut left in)
    assert len(strokes) >= 8
    worst = 0.0
    for t, typ, frame in strokes:
        o = onsets[np.argmin(np.abs(onsets - t))]
        assert abs(o - t) < 0.005, f"{typ} at {t:.3f} s: the nearest onset in the MP4 is at {o:.4f} s"
        err = abs(frame - o * FPS)
        worst = max(worst, err)
        assert err <= 0.5 + 0.03, (f"{typ} at {t:.3f} s: contact frame {frame}, sound starts at frame "
                                   f"{o * FPS:.2f}")
    return worst


@pytest.fixture(scope="module")
def synced(tmp_path_factory):
    """Two seconds of the demo with the synthesised drums (no --audio)."""
    d = tmp_path_factory.mktemp("sync")
    out = d / "s.mp4"
    r = mvrender("render", DEMO_MID, "-o", out, "--frames", f"0:{CLIP}", "--work-dir", d / "frames", *TINY)
    assert r.returncode == 0, r.stderr
    return d, out


@pytest.mark.slow
def test_contact_frames_are_the_frames_where_the_sound_starts(synced):
    d, out = synced
    info = probe_video(out)
    assert info.n_frames == CLIP and info.has_audio
    assert info.audio_duration_s == pytest.approx(CLIP / FPS, abs=0.01)
    worst = assert_in_sync(out, song_motion(), CLIP)
    print(f"worst |contact frame - onset frame| = {worst:.3f} frames")


@pytest.mark.slow
def test_audio_offset_puts_a_late_song_back_in_sync(synced, tmp_path):
    """A recording whose drums start 0.3 s late, rendered with --audio-offset -0.3, is in sync; the frames of
    the first render are reused (a frame does not depend on the audio)."""
    d, first = synced
    motion = song_motion()
    from mvrender.animation.kit import load_kit
    from mvrender.animation.perform import read_performance

    reading = read_performance(DEMO_MID, load_kit("rock"), "optimal")
    late = synthesize(reading.performance.events, 4.0, SR)
    late = np.concatenate([np.zeros((int(0.3 * SR), 2), np.float32), late])
    wav = write_wav(tmp_path / "late.wav", late, SR)
    out = tmp_path / "late.mp4"
    stamps = {p.name: p.stat().st_mtime_ns for p in (d / "frames").glob("[0-9]*.png")}
    r = mvrender("render", DEMO_MID, "--audio", wav, "--audio-offset", "-0.3", "-o", out,
                 "--frames", f"0:{CLIP}", "--work-dir", d / "frames", *TINY)
    assert r.returncode == 0, r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in (d / "frames").glob("[0-9]*.png")} == stamps
    assert probe_video(out).n_frames == CLIP
    assert_in_sync(out, motion, CLIP)
    # and without the offset the same file is 0.3 s late: the check sees it
    out2 = tmp_path / "unshifted.mp4"
    r = mvrender("render", DEMO_MID, "--audio", wav, "-o", out2, "--frames", f"0:{CLIP}", "--work-dir",
                 d / "frames", *TINY)
    assert r.returncode == 0, r.stderr
    with pytest.raises(AssertionError):
        assert_in_sync(out2, motion, CLIP)
    assert_in_sync(out2, motion, CLIP, shift_s=0.3)


@pytest.mark.slow
@pytest.mark.parametrize("offset", [0.0, 0.25, -0.25])
def test_the_video_lasts_as_long_as_the_audio_in_every_format(tmp_path_factory, offset):
    """WAV, FLAC, MP3, OGG, M4A (decoded by imageio-ffmpeg's ffmpeg): the video and its audio track last
    as long as the audio (shifted by --audio-offset), within one frame."""
    d = tmp_path_factory.getbasetemp() / "formats"
    d.mkdir(exist_ok=True)
    src = d / "clip.wav"
    if not src.exists():
        write_wav(src, decode_audio(DEMO_WAV, SR, 2)[: int(0.77 * SR)], SR)
    formats = (("wav", None), ("flac", "flac"), ("mp3", "libmp3lame"), ("ogg", "libvorbis"), ("m4a", "aac"))
    for ext, codec in formats if offset == 0 else formats[::4]:  # shifted: WAV and M4A (its encoder delay)
        path = src if codec is None else d / f"clip.{ext}"
        if not path.exists():
            subprocess.run([ffmpeg_exe(), "-v", "error", "-i", str(src), "-c:a", codec, str(path)],
                           check=True)
        out = d / f"{ext}{offset:+}.mp4"
        r = mvrender("render", DEMO_MID, "--audio", path, "--audio-offset", offset, "-o", out, "--work-dir",
                     d / "frames", "--force", *TINY)  # (--force: frames are reused unless an input changed)
        assert r.returncode == 0, (ext, r.stderr)
        length = probe_audio(path).duration_s + offset
        info = probe_video(out)
        assert 0 <= info.duration_s - length < 1 / FPS, (ext, info.duration_s, length)
        assert info.n_frames == int(np.ceil(length * FPS - 1e-9))
        assert info.audio_duration_s == pytest.approx(info.duration_s, abs=0.005), ext


def _short_midi(path: Path) -> Path:
    import mido

    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    tr.append(mido.MetaMessage("set_tempo", tempo=500000, time=0))
    for k, note in enumerate((36, 38, 42, 38)):
        tr.append(mido.Message("note_on", channel=9, note=note, velocity=100, time=0 if k == 0 else 240))
        tr.append(mido.Message("note_off", channel=9, note=note, velocity=0, time=0))
    mid.tracks.append(tr)
    mid.save(path)
    return path


@pytest.mark.slow
def test_without_audio_the_drums_are_synthesised_and_no_audio_is_silent(tmp_path):
    """No --audio: the drum synthesiser plays the part, so the video has sound, as long as the MIDI plus
    its ring-out; --no-audio: no audio track, the same length."""
    from mvrender.animation.kit import load_kit
    from mvrender.animation.perform import read_performance
    from mvrender.pipeline import RING_OUT_S

    mid = _short_midi(tmp_path / "short.mid")
    perf = read_performance(mid, load_kit("rock"), "optimal").performance
    fps = 12  # fewer frames: this test is about the sound
    expect = int(np.ceil((perf.duration_s + RING_OUT_S) * fps - 1e-9))
    tiny = [*TINY, "--set", f"render.fps={fps}"]
    out = tmp_path / "synth.mp4"
    r = mvrender("render", mid, "-o", out, "--work-dir", tmp_path / "frames", *tiny)
    assert r.returncode == 0, r.stderr
    info = probe_video(out)
    assert info.has_audio and info.n_frames == expect
    assert info.audio_duration_s == pytest.approx(info.duration_s, abs=0.005)
    onsets = detect_onsets(extract_audio(out, SR), SR)
    np.testing.assert_allclose(onsets, [e.time_s for e in perf.events][: len(onsets)], atol=0.003)
    assert len(onsets) == len({round(e.time_s, 3) for e in perf.events})
    silent = tmp_path / "silent.mp4"
    r = mvrender("render", mid, "--no-audio", "-o", silent, "--work-dir", tmp_path / "frames", *tiny)
    assert r.returncode == 0, r.stderr
    info = probe_video(silent)
    assert not info.has_audio and info.n_frames == expect
