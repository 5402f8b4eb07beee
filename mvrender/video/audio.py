"""The audio track: 16-bit PCM WAV writing; the video stage's other audio names, re-exported.

write_wav(path, samples, sample_rate)            16-bit PCM, written atomically
synthesize(events, duration_s, sample_rate)      DrumEvent-like objects → synth.synthesize

The synthesiser is mvrender.video.synth, probing and decoding mvrender.video.ffmpeg, the onset detector
mvrender.video.onsets; AudioInfo, probe_audio, decode_audio, ffmpeg_exe, detect_onsets and
VELOCITY_LEVELS are importable from here as before.
"""

from __future__ import annotations

import os
import wave
from pathlib import Path

import numpy as np

from mvrender.fsio import atomic_path
from mvrender.video import synth
from mvrender.video.ffmpeg import AudioInfo, decode_audio, ffmpeg_exe, probe_audio
from mvrender.video.onsets import detect_onsets
from mvrender.video.synth import VELOCITY_LEVELS

__all__ = [
    "AudioInfo",
    "synthesize",
    "write_wav",
    "probe_audio",
    "decode_audio",
    "detect_onsets",
    "ffmpeg_exe",
    "VELOCITY_LEVELS",
]


def write_wav(path: str | os.PathLike, samples: np.ndarray, sample_rate: int) -> Path:
    """Write 16-bit PCM WAV (mono for (N,), else (N, C)) atomically (fsio.atomic_path, synced
    before the rename). Float input is clipped to [-1, 1]; int16 is kept."""
    path = Path(path)
    a = np.asarray(samples)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] < 1:
        raise ValueError(f"samples must be (N,) or (N, C), got shape {np.asarray(samples).shape}")
    if int(sample_rate) <= 0:
        raise ValueError("sample_rate must be positive")
    if a.dtype == np.int16:
        pcm = a
    else:
        f = np.nan_to_num(a.astype(np.float64), nan=0.0, posinf=1.0, neginf=-1.0)
        pcm = np.round(np.clip(f, -1.0, 1.0) * 32767.0).astype(np.int16)
    pcm = np.ascontiguousarray(pcm.astype("<i2"))
    with atomic_path(path) as tmp, open(tmp, "xb") as fh:
        with wave.open(fh, "wb") as w:
            w.setnchannels(pcm.shape[1])
            w.setsampwidth(2)
            w.setframerate(int(sample_rate))
            w.writeframes(pcm.tobytes())
        fh.flush()
        os.fsync(fh.fileno())
    return path


def synthesize(events, duration_s: float, sample_rate: int = 44100) -> np.ndarray:
    """``synth.synthesize`` of DrumEvent-like objects (``time_s``, ``type``, ``velocity01``, ``note``),
    mixed in (time, type, note) order; (N, 2) float32. New code passes arrays to synth.synthesize."""
    evs = sorted(events, key=lambda e: (e.time_s, e.type, e.note))
    return synth.synthesize([e.time_s for e in evs], [e.type for e in evs], [e.velocity01 for e in evs],
                            duration_s, sample_rate)
