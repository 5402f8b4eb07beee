"""Drum synthesiser, WAV writing, audio probing/decoding, onset detection, demo song."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import mido
import numpy as np
import pytest

from mvrender.animation.events import EVENT_TYPES, DrumEvent
from mvrender.errors import AudioError, MvrenderError
from mvrender.video import audio
from mvrender.video.audio import write_wav
from mvrender.video.ffmpeg import AudioInfo, decode_audio, ffmpeg_exe, probe_audio
from mvrender.video.onsets import detect_onsets
from mvrender.video.synth import VOICES, synthesize

SR = 44100


def ev(t, type_, vel=0.9):
    return (t, type_, vel)


def play(hits, duration_s, sr=SR):
    """synthesize() of (time, type, velocity) hits."""
    times, types, vels = zip(*hits) if hits else ((), (), ())
    return synthesize(times, types, vels, duration_s, sr)


def rms(x):
    return float(np.sqrt(np.mean(np.asarray(x, np.float64) ** 2)))


def centroid(x, sr=SR):
    x = np.asarray(x, np.float64)
    if x.ndim == 2:
        x = x.mean(axis=1)
    mag = np.abs(np.fft.rfft(x))
    f = np.fft.rfftfreq(x.size, 1.0 / sr)
    return float((mag * f).sum() / mag.sum())


# A groove-like test pattern touching every voice: (time, type, velocity). Hits at the same
# time make one onset; distinct onsets are >= 110 ms apart.
PATTERN = [
    (0.10, "BASS", 0.9), (0.10, "HIHATCLOSED", 0.9),
    (0.35, "HIHATCLOSED", 0.6),
    (0.60, "SNARE", 1.0), (0.60, "HIHATCLOSED", 0.85),
    (0.85, "HIHATOPEN", 0.7),
    (1.10, "BASS", 0.95), (1.10, "HIHATPEDAL", 0.8),
    (1.35, "RIM", 0.8),
    (1.60, "SNARE", 0.95), (1.60, "HIHATCLOSED", 0.9),
    (1.85, "SIDESTICK", 0.85),
    (2.10, "CRASH", 1.0), (2.10, "BASS", 1.0),
    (2.60, "HIGHTOM", 0.9),
    (2.75, "MIDTOM", 0.9),
    (2.90, "LOWTOM", 0.9),
    (3.05, "FLOORTOM", 0.95),
    (3.20, "FLOORTOM2", 1.0),
    (3.45, "RIDE", 0.8),
    (3.70, "RIDEBELL", 0.9),
    (3.95, "RIDE", 0.75), (3.95, "BASS", 0.8),
    (4.20, "COWBELL", 0.9),
    (4.45, "SPLASH", 0.9),
    (4.95, "CHINA", 0.95),
    (5.45, "CRASH2", 0.95), (5.45, "BASS", 0.9),
    (5.95, "TOMRIM", 0.9),
    (6.20, "WOODBLOCK", 0.9),  # unknown type: generic click
    (6.45, "SNARE", 0.7),
    (6.56, "SNARE", 0.8),
    (6.67, "SNARE", 0.9),
]


@pytest.fixture(scope="module")
def pattern_audio():
    return PATTERN, play(PATTERN, 7.5)


# ------------------------------------------------------------------ synthesiser


def test_synth_shape_dtype_range(pattern_audio):
    _, y = pattern_audio
    assert y.shape == (round(7.5 * SR), 2)
    assert y.dtype == np.float32
    assert np.all(np.isfinite(y))
    assert np.abs(y).max() <= 1.0
    assert rms(y) > 0.01


@pytest.mark.parametrize("type_", list(EVENT_TYPES) + ["SOMETHINGNEW"])
def test_every_voice_starts_on_its_exact_sample(type_):
    t = 0.123457  # not a whole number of samples
    y = play([ev(t, type_, 0.8)], 0.5, SR)
    start = round(t * SR)
    nz = np.flatnonzero(np.any(y != 0.0, axis=1))
    assert nz.size and nz[0] == start, (type_, nz[:3], start)
    assert np.abs(y[start: start + 64]).max() > 0.01  # a real transient, not a whisper


def test_detect_onsets_finds_every_onset_within_2ms(pattern_audio):
    hits, y = pattern_audio
    truth = np.unique([round(t * SR) / SR for t, _, _ in hits])
    onsets = detect_onsets(y, SR)
    err = np.array([np.min(np.abs(onsets - t)) for t in truth])
    assert np.all(err < 0.002), [(round(t, 3), round(e * 1000, 2)) for t, e in zip(truth, err) if e >= 0.002]
    assert len(onsets) == len(truth), (onsets, truth)


def test_detect_onsets_edge_cases():
    assert detect_onsets(np.zeros(SR, np.float32), SR).size == 0
    assert detect_onsets(np.zeros((0, 2), np.float32), SR).size == 0
    y = play([ev(0.0, "SNARE", 1.0)], 0.5, SR)  # a hit on the very first sample
    assert np.allclose(detect_onsets(y, SR), [0.0], atol=0.002)


@pytest.mark.parametrize("type_", ["BASS", "SNARE", "HIGHTOM", "FLOORTOM", "HIHATCLOSED", "CRASH", "RIDE",
                                   "COWBELL"])
def test_louder_and_brighter_with_velocity(type_):
    vels = [0.15, 0.35, 0.55, 0.75, 1.0]
    ys = [play([ev(0.01, type_, v)], 0.6, SR) for v in vels]
    levels = [rms(y) for y in ys]
    assert all(b > a * 1.1 for a, b in zip(levels, levels[1:])), levels
    assert levels[-1] > 4 * levels[0]
    assert centroid(ys[-1]) > centroid(ys[0]) * 1.05  # harder hits are brighter


def test_no_clipping_when_everything_hits_at_once():
    events = [ev(0.05 + 0.2 * k, ty, 1.0) for k in range(10) for ty in EVENT_TYPES]
    y = play(events, 3.0, SR)
    assert np.abs(y).max() <= 0.9
    assert np.abs(y).max() > 0.5  # limited, not silenced


def test_open_hihat_is_choked_by_the_next_hat():
    open_only = play([ev(0.1, "HIHATOPEN", 0.9)], 0.6, SR)
    for closer in ("HIHATCLOSED", "HIHATPEDAL"):
        choked = play([ev(0.1, "HIHATOPEN", 0.9), ev(0.2, closer, 0.9)], 0.6, SR)
        a, b = int(0.3 * SR), int(0.55 * SR)
        assert rms(open_only[a:b]) > 0.005
        assert np.abs(choked[a:b]).max() < 1e-6  # both hats silent: the open one was cut
        # before the choke both are identical
        assert np.array_equal(choked[: int(0.2 * SR)], open_only[: int(0.2 * SR)])


def test_stereo_pan_follows_the_drummer_view():
    def balance(type_):
        y = play([ev(0.01, type_, 0.9)], 0.5, SR)
        return rms(y[:, 0]) - rms(y[:, 1])  # > 0: left

    assert balance("HIHATCLOSED") > 0
    assert balance("FLOORTOM") < 0
    y = play([ev(0.01, "BASS", 0.9)], 0.5, SR)
    assert np.allclose(y[:, 0], y[:, 1])


def test_deterministic_and_sample_rate_aware():
    events = [ev(0.1, "SNARE"), ev(0.3, "CRASH"), ev(0.5, "HIHATCLOSED")]
    assert np.array_equal(play(events, 1.0, SR), play(events, 1.0, SR))
    y48 = play(events, 1.0, 48000)
    assert y48.shape == (48000, 2)
    assert np.flatnonzero(np.any(y48 != 0, axis=1))[0] == round(0.1 * 48000)


def test_empty_and_out_of_range():
    assert play([], 1.0, SR).shape == (SR, 2)
    assert not play([], 1.0, SR).any()
    assert play([ev(0.1, "SNARE")], 0.0, SR).shape == (0, 2)
    y = play([ev(2.0, "SNARE")], 1.0, SR)  # after the end: ignored
    assert not y.any()


def test_2000_events_synthesise_quickly():
    rng = np.random.default_rng(3)
    types = list(EVENT_TYPES)
    times = np.sort(rng.uniform(0.0, 240.0, 2000))
    events = [ev(float(t), types[i % len(types)], float(rng.uniform(0.1, 1.0))) for i, t in enumerate(times)]
    t0 = time.perf_counter()
    y = play(events, 241.0, SR)
    assert time.perf_counter() - t0 < 15.0  # typically ~1 s
    assert y.shape == (round(241.0 * SR), 2) and np.abs(y).max() <= 1.0


def test_every_event_type_has_a_voice():
    assert set(EVENT_TYPES) <= set(VOICES)


def test_takes_a_motions_events_and_drum_events():
    """The Motion's structured array plays as its arrays; DrumEvents through audio.synthesize, mixed in
    (time, type, note) order, as the arrays sorted so."""
    events = [DrumEvent(0.2, "SNARE", 100 / 127, 40), DrumEvent(0.1, "BASS", 0.5, 36),
              DrumEvent(0.2, "SNARE", 60 / 127, 38)]
    motion_events = np.zeros(3, dtype=[("time_s", "f8"), ("type", "U16"), ("limb", "U2"), ("velocity", "f4")])
    motion_events["time_s"] = [e.time_s for e in events]
    motion_events["type"] = [e.type for e in events]
    motion_events["velocity"] = [e.velocity01 for e in events]
    y = synthesize(motion_events["time_s"], motion_events["type"], motion_events["velocity"], 0.5, SR)
    assert y.shape == (round(0.5 * SR), 2) and np.abs(y).max() > 0.1
    by_note = sorted(events, key=lambda e: (e.time_s, e.note))
    expected = play([(e.time_s, e.type, e.velocity01) for e in by_note], 0.5)
    assert np.array_equal(audio.synthesize(events, 0.5, SR), expected)
    np.testing.assert_allclose(y, expected, atol=1e-6)  # float32 velocities: the last bits differ


def test_synthesize_checks_its_arrays():
    with pytest.raises(ValueError, match="differ in length: 2, 1, 1"):
        synthesize([0.1, 0.2], ["SNARE"], [1.0], 1.0, SR)
    with pytest.raises(ValueError, match="sample_rate"):
        synthesize([0.1], ["SNARE"], [1.0], 1.0, 0)


def test_synth_does_not_import_the_animation():
    code = ("import sys, mvrender.video.synth, mvrender.video.onsets, mvrender.video.ffmpeg; "
            "print([m for m in sys.modules if m.startswith('mvrender.animation')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------ WAV / probe / decode


@pytest.mark.parametrize("channels,sr,n", [(1, 44100, 44100), (2, 48000, 12345), (2, 22050, 1)])
def test_write_wav_probe_round_trip(tmp_path, channels, sr, n):
    rng = np.random.default_rng(0)
    x = (rng.uniform(-0.5, 0.5, (n, channels))).astype(np.float32)
    path = tmp_path / "a.wav"
    write_wav(path, x[:, 0] if channels == 1 else x, sr)
    assert sorted(os.listdir(tmp_path)) == ["a.wav"]  # no temp file left behind
    info = probe_audio(path)
    assert isinstance(info, AudioInfo)
    assert info.sample_rate == sr and info.channels == channels and info.codec == "pcm_s16le"
    assert abs(info.duration_s - n / sr) < 1e-3
    assert info.n_samples == n
    back = decode_audio(path, sample_rate=sr, channels=channels)
    assert back.dtype == np.float32
    assert back.shape == ((n,) if channels == 1 else (n, channels))
    assert np.abs(back.reshape(n, channels) - x).max() < 1.0 / 16000


def test_write_wav_clips_and_replaces(tmp_path):
    path = tmp_path / "c.wav"
    write_wav(path, np.full(100, 0.1), 8000)
    write_wav(path, np.array([2.0, -2.0, 0.0, np.nan]), 8000)  # replaced atomically
    back = decode_audio(path, sample_rate=8000)
    assert back.shape == (4,)
    assert back[0] == pytest.approx(32767 / 32768, abs=1e-4) and back[1] <= -0.999 and back[3] == 0.0


def _one_line(e):
    s = str(e)
    assert "\n" not in s
    return s


def test_probe_audio_errors_name_the_file(tmp_path):
    garbage = tmp_path / "notes.wav"
    garbage.write_text("this is not audio\n" * 50)
    with pytest.raises(AudioError, match=r"notes\.wav.*cannot decode") as ei:
        probe_audio(garbage)
    _one_line(ei.value)

    missing = tmp_path / "nope.wav"
    with pytest.raises(AudioError, match=r"nope\.wav.*not found") as ei:
        probe_audio(missing)
    _one_line(ei.value)
    assert isinstance(ei.value, MvrenderError) and ei.value.exit_code == 2

    with pytest.raises(AudioError, match="directory"):
        probe_audio(tmp_path)

    empty = tmp_path / "empty.wav"
    empty.write_bytes(b"")
    with pytest.raises(AudioError, match=r"empty\.wav"):
        probe_audio(empty)

    good = tmp_path / "good.wav"
    write_wav(good, np.zeros(1000), 44100)
    truncated = tmp_path / "truncated.wav"
    truncated.write_bytes(good.read_bytes()[:30])  # the header cut short
    with pytest.raises(AudioError, match=r"truncated\.wav") as ei:
        probe_audio(truncated)
    _one_line(ei.value)

    with pytest.raises(AudioError, match=r"notes\.wav"):
        decode_audio(garbage)


def test_probe_audio_video_without_audio_track(tmp_path):
    path = tmp_path / "silent.mp4"
    subprocess.run([ffmpeg_exe(), "-v", "error", "-f", "lavfi", "-i", "color=c=red:s=32x32:d=0.2",
                    "-c:v", "libx264", "-pix_fmt", "yuv420p", str(path)], check=True)
    with pytest.raises(AudioError, match="no audio stream"):
        probe_audio(path)


@pytest.fixture(scope="module")
def encoded(tmp_path_factory):
    d = tmp_path_factory.mktemp("enc")
    wav = d / "src.wav"
    t = np.arange(int(1.5 * SR)) / SR
    write_wav(wav, np.stack([np.sin(2 * np.pi * 440 * t), np.sin(2 * np.pi * 660 * t)], 1) * 0.3, SR)
    out = {"wav": wav}
    for ext, codec in (("flac", "flac"), ("mp3", "libmp3lame"), ("ogg", "libvorbis"), ("m4a", "aac")):
        p = d / f"src.{ext}"
        subprocess.run([ffmpeg_exe(), "-v", "error", "-i", str(wav), "-c:a", codec, str(p)], check=True)
        out[ext] = p
    return out


def test_probe_flac_exact(encoded):
    info = probe_audio(encoded["flac"])
    assert info.codec == "flac" and info.sample_rate == SR and info.channels == 2
    assert abs(info.duration_s - 1.5) < 1e-3


@pytest.mark.parametrize("ext,codec", [("mp3", "mp3"), ("ogg", "vorbis"), ("m4a", "aac")])
def test_probe_lossy_formats(encoded, ext, codec):
    info = probe_audio(encoded[ext])
    assert info.codec == codec and info.sample_rate == SR and info.channels == 2
    assert abs(info.duration_s - 1.5) < 0.06


def test_decode_resamples_and_mixes(encoded):
    y = decode_audio(encoded["flac"], sample_rate=22050, channels=1)
    assert y.shape == (round(1.5 * 22050),) and y.dtype == np.float32
    y2 = decode_audio(encoded["mp3"], sample_rate=SR, channels=2)
    assert y2.ndim == 2 and y2.shape[1] == 2 and abs(y2.shape[0] / SR - 1.5) < 0.06


# ------------------------------------------------------------------ demo song


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from mvrender.demo_song import make_demo_assets

    return make_demo_assets(tmp_path_factory.mktemp("demo"))


def test_demo_midi_layout(demo):
    from mvrender.demo_song import BPM, read_demo_events

    midi_path, _ = demo
    mid = mido.MidiFile(str(midi_path))
    assert mid.type == 1 and len(mid.tracks) == 2
    assert 12.0 <= mid.length <= 16.0
    metas = [m for m in mid.tracks[0] if m.is_meta]
    assert any(m.type == "set_tempo" and round(mido.tempo2bpm(m.tempo)) == BPM for m in metas)
    assert any(m.type == "time_signature" and (m.numerator, m.denominator) == (4, 4) for m in metas)
    notes = [m for m in mid.tracks[1] if m.type == "note_on" and m.velocity > 0]
    assert notes and all(m.channel == 9 for m in notes)
    assert {36, 38, 42, 46, 44, 48, 43, 49, 51, 53} <= {m.note for m in notes}
    assert {47, 45} & {m.note for m in notes}
    assert len({m.velocity for m in notes if m.note == 42}) >= 4  # hi-hat dynamics vary

    events = read_demo_events(midi_path)
    types = {e.type for e in events}
    assert {"BASS", "SNARE", "HIHATCLOSED", "HIHATOPEN", "HIHATPEDAL", "HIGHTOM", "MIDTOM",
            "FLOORTOM", "CRASH", "RIDE", "RIDEBELL"} <= types
    ghosts = [e for e in events if e.type == "SNARE" and e.velocity01 < 0.4]
    assert ghosts
    last = max(e.time_s for e in events)
    assert {e.type for e in events if e.time_s == last} == {"CRASH", "BASS"}
    # tom fill (bar 7) goes high -> mid -> floor with a crescendo
    toms = [e for e in events if e.type in ("HIGHTOM", "MIDTOM", "FLOORTOM")]
    assert len(toms) == 16
    order = {"HIGHTOM": 0, "MIDTOM": 1, "FLOORTOM": 2}
    assert [order[e.type] for e in toms] == sorted(order[e.type] for e in toms)
    assert all(b.velocity01 >= a.velocity01 for a, b in zip(toms, toms[1:]))


def test_demo_wav_duration_and_sync(demo):
    from mvrender.demo_song import DEMO_RING_OUT_S, read_demo_events

    midi_path, wav_path = demo
    events = read_demo_events(midi_path)
    info = probe_audio(wav_path)
    assert info.sample_rate == SR and info.channels == 2
    assert abs(info.duration_s - (max(e.time_s for e in events) + DEMO_RING_OUT_S)) < 1e-3
    y = decode_audio(wav_path, SR, 2)
    assert np.abs(y).max() < 0.95
    onsets = detect_onsets(y, SR)
    truth = np.unique([round(e.time_s * SR) / SR for e in events])
    hits = np.array([np.min(np.abs(onsets - t)) < 0.002 for t in truth])
    assert hits.mean() > 0.95  # a ride stroke under the crash may be masked
    assert all(np.min(np.abs(truth - o)) < 0.002 for o in onsets)  # nothing spurious


def test_demo_song_main(tmp_path):
    from mvrender.demo_song import main

    assert main([str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "demo.mid").is_file() and (tmp_path / "out" / "demo.wav").is_file()


def test_simultaneous_hat_does_not_choke():
    alone = play([ev(0.1, "HIHATOPEN", 0.9)], 0.6, SR)
    both = play([ev(0.1, "HIHATOPEN", 0.9), ev(0.1, "HIHATPEDAL", 0.9)], 0.6, SR)
    a, b = int(0.3 * SR), int(0.55 * SR)
    assert rms(both[a:b]) == pytest.approx(rms(alone[a:b]), rel=1e-3)
