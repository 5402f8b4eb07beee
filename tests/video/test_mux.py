"""The MP4 writer and the MP4 probing helpers."""

from __future__ import annotations

import os

import numpy as np
import pytest

from mvrender.errors import AudioError, ConfigError
from mvrender.video.audio import write_wav
from mvrender.video.mux import (
    VideoError,
    VideoSizeError,
    VideoWriter,
    extract_audio,
    part_path,
    probe_video,
    read_video_frames,
)
from mvrender.video.onsets import detect_onsets
from mvrender.video.synth import synthesize

SR = 44100
W, H, FPS = 64, 36, 24


def frames(n, w=W, h=H):
    for i in range(n):
        f = np.zeros((h, w, 3), np.uint8)
        f[..., 0] = (i * 10) % 256
        f[..., 1] = 128
        f[: h // 2, : w // 2, 2] = 255
        yield f


@pytest.fixture(scope="module")
def wavs(tmp_path_factory):
    d = tmp_path_factory.mktemp("wav")
    out = {}
    for name, dur in (("one", 1.0), ("half", 0.5), ("two", 2.0)):
        times, types = [0.25, 0.75], ["SNARE", "HIHATCLOSED"]
        if dur > 1.0:
            times, types = [*times, 1.5], [*types, "SNARE"]
        out[name] = write_wav(d / f"{name}.wav", synthesize(times, types, [1.0] * len(times), dur, SR), SR)
    return out


def write(path, n=FPS, w=W, h=H, **kw):
    with VideoWriter(path, w, h, FPS, **kw) as vw:
        for f in frames(n, w, h):
            vw.write(f)
    return path


def test_writes_h264_with_audio(tmp_path, wavs):
    path = write(tmp_path / "out.mp4", audio_path=wavs["one"])
    assert sorted(os.listdir(tmp_path)) == ["out.mp4"]
    info = probe_video(path)
    assert (info.width, info.height) == (W, H)
    assert info.n_frames == 24 and info.fps == 24.0
    assert info.duration_s == pytest.approx(1.0)
    assert info.video_codec == "h264" and info.pix_fmt == "yuv420p"
    assert info.has_audio and info.audio_codec == "aac"
    assert abs(info.audio_duration_s - 1.0) < 0.03
    back = read_video_frames(path)
    assert back.shape == (24, H, W, 3) and back.dtype == np.uint8
    ref = np.stack(list(frames(24)))
    assert np.abs(back.astype(int) - ref).mean() < 6


def test_audio_is_in_sync(tmp_path, wavs):
    path = write(tmp_path / "sync.mp4", audio_path=wavs["one"])
    on = detect_onsets(extract_audio(path, SR), SR)
    assert np.allclose(on[:2], [0.25, 0.75], atol=0.003), on


@pytest.mark.parametrize("offset", [0.1, -0.1])
def test_audio_offset(tmp_path, wavs, offset):
    path = write(tmp_path / "off.mp4", audio_path=wavs["one"], audio_offset_s=offset)
    info = probe_video(path)
    assert abs(info.audio_duration_s - 1.0) < 0.03  # still exactly the video's length
    on = detect_onsets(extract_audio(path, SR), SR)
    assert np.allclose(on[:2], [0.25 + offset, 0.75 + offset], atol=0.003), on


def test_audio_shorter_is_padded_longer_is_cut(tmp_path, wavs):
    short = probe_video(write(tmp_path / "short.mp4", audio_path=wavs["half"]))
    assert short.n_frames == 24 and abs(short.audio_duration_s - 1.0) < 0.03
    long = probe_video(write(tmp_path / "long.mp4", audio_path=wavs["two"]))
    assert long.n_frames == 24 and abs(long.audio_duration_s - 1.0) < 0.03


def test_no_audio_and_other_small_size(tmp_path):
    path = write(tmp_path / "silent.mp4", n=10, w=96, h=54)
    info = probe_video(path)
    assert (info.width, info.height, info.n_frames) == (96, 54, 10)
    assert not info.has_audio and info.audio_codec is None and info.audio_duration_s == 0.0


def test_ntsc_frame_rate(tmp_path):
    path = tmp_path / "ntsc.mp4"
    with VideoWriter(path, W, H, 30000 / 1001) as vw:
        for f in frames(12):
            vw.write(f)
    info = probe_video(path)
    assert info.n_frames == 12 and info.fps == pytest.approx(30000 / 1001)
    assert info.duration_s == pytest.approx(12 * 1001 / 30000)


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_exception_leaves_nothing(tmp_path, wavs, exc):
    path = tmp_path / "broken.mp4"
    with pytest.raises(exc):
        with VideoWriter(path, W, H, FPS, audio_path=wavs["one"]) as vw:
            for f in frames(5):
                vw.write(f)
            raise exc("stop")
    assert not path.exists()
    assert not part_path(path).exists()
    assert os.listdir(tmp_path) == []


def test_existing_output_survives_a_failed_rewrite(tmp_path):
    path = write(tmp_path / "keep.mp4", n=3)
    before = path.read_bytes()
    with pytest.raises(ValueError):
        with VideoWriter(path, W, H, FPS) as vw:
            vw.write(np.zeros((H, W + 2, 3), np.uint8))  # wrong shape
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["keep.mp4"]


def test_odd_size_is_a_clear_error(tmp_path):
    with pytest.raises(VideoSizeError, match="odd") as ei:
        VideoWriter(tmp_path / "x.mp4", 65, 36, FPS)
    assert isinstance(ei.value, ConfigError) and isinstance(ei.value, ValueError)
    assert "\n" not in str(ei.value) and "x.mp4" in str(ei.value)
    with pytest.raises(VideoSizeError, match="odd"):
        VideoWriter(tmp_path / "x.mp4", 64, 35, FPS)
    with pytest.raises(VideoSizeError):
        VideoWriter(tmp_path / "x.mp4", 0, 36, FPS)
    assert os.listdir(tmp_path) == []


def test_bad_frames_and_no_frames(tmp_path):
    with pytest.raises(TypeError):
        with VideoWriter(tmp_path / "f.mp4", W, H, FPS) as vw:
            vw.write(np.zeros((H, W, 3), np.float32))
    with pytest.raises(VideoError, match="no frames"):
        with VideoWriter(tmp_path / "empty.mp4", W, H, FPS):
            pass
    assert os.listdir(tmp_path) == []


def test_bad_audio_is_an_audio_error(tmp_path):
    bad = tmp_path / "bad.wav"
    bad.write_text("not audio at all\n" * 20)
    with pytest.raises(AudioError, match=r"bad\.wav"):
        VideoWriter(tmp_path / "v.mp4", W, H, FPS, audio_path=bad)
    with pytest.raises(AudioError, match="not found"):
        VideoWriter(tmp_path / "v.mp4", W, H, FPS, audio_path=tmp_path / "missing.wav")
    assert sorted(os.listdir(tmp_path)) == ["bad.wav"]


def test_probe_video_errors(tmp_path):
    with pytest.raises(VideoError, match="not found"):
        probe_video(tmp_path / "none.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(VideoError, match=r"junk\.mp4: cannot read video: Invalid data found when processing"):
        probe_video(junk)


def test_probe_video_of_audio_only(wavs):
    with pytest.raises(VideoError, match=r"one\.wav: cannot read video: contains no video stream$"):
        probe_video(wavs["one"])
