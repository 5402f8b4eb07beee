"""Audio: a small numpy drum synthesiser, audio probing/decoding through ffmpeg, WAV writing,
and an onset detector (used to check audio/video sync).

Everything that touches an audio file goes through the ffmpeg binary bundled with
imageio-ffmpeg (``imageio_ffmpeg.get_ffmpeg_exe()``); there is no ffprobe.

Public API
----------
synthesize(events, duration_s, sample_rate=44100) -> (N, 2) float32 in [-1, 1]
write_wav(path, samples, sample_rate)             16-bit PCM, written atomically
probe_audio(path) -> AudioInfo                    exact duration (decodes and counts samples)
decode_audio(path, sample_rate=44100, channels=1) float32, (N,) for mono else (N, C)
detect_onsets(samples, sample_rate, ...)          onset times in seconds
"""

from __future__ import annotations

import bisect
import os
import re
import secrets
import subprocess
import tempfile
import wave
import zlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy import ndimage, signal

from mvrender.animation.events import DrumEvent
from mvrender.errors import AudioError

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

# --------------------------------------------------------------------------------------
# ffmpeg helpers
# --------------------------------------------------------------------------------------


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary bundled with imageio-ffmpeg."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def _check_input_file(path: str | os.PathLike, what: str = "audio file") -> str:
    p = os.fspath(path)
    if not os.path.exists(p):
        raise AudioError(f"{what} not found", path=p)
    if os.path.isdir(p):
        raise AudioError(f"is a directory, not an {what}", path=p)
    if not os.path.isfile(p):
        raise AudioError(f"is not a regular file ({what} expected)", path=p)
    if os.path.getsize(p) == 0:
        raise AudioError(f"is empty (0 bytes), not an {what}", path=p)
    return p


def _ffmpeg_reason(stderr: str, path: str) -> str:
    """The most useful one-line reason from ffmpeg's stderr."""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    if any("matches no streams" in ln for ln in lines):
        return "contains no audio stream"
    bad = [
        ln
        for ln in lines
        if not ln.startswith(("Input #", "Output #", "Stream #", "Duration:", "Metadata:", "size="))
        and not ln.startswith("[out#")
    ]
    reason = bad[-1] if bad else (lines[-1] if lines else "ffmpeg failed")
    # ffmpeg prefixes messages with the file name ("demo.wav: Invalid data ..."); drop it.
    for prefix in (path + ":", os.path.basename(path) + ":"):
        if reason.startswith(prefix):
            reason = reason[len(prefix):].strip()
    reason = re.sub(r"^\[[^\]]*\]\s*", "", reason)  # "[wav @ 0x...] ..." -> "..."
    reason = re.sub(r"^(Error opening input files?|Error opening input):\s*", "", reason)
    return reason or "ffmpeg failed"


_CHANNEL_LAYOUTS = {
    "mono": 1, "stereo": 2, "downmix": 2, "quad": 4, "hexagonal": 6, "octagonal": 8,
    "hexadecagonal": 16, "cube": 8,
}


def _parse_channels(text: str) -> int:
    text = text.strip()
    m = re.match(r"(\d+)\s+channels", text)
    if m:
        return int(m.group(1))
    base = text.split("(")[0].strip()
    if base in _CHANNEL_LAYOUTS:
        return _CHANNEL_LAYOUTS[base]
    m = re.fullmatch(r"(\d+)\.(\d+)(?:\.(\d+))?", base)
    if m:
        return sum(int(g) for g in m.groups() if g)
    return 0


def _input_section(stderr: str) -> str:
    """The part of ffmpeg's stderr describing the input (stream lines of outputs excluded)."""
    i = stderr.find("Output #0")
    return stderr if i < 0 else stderr[:i]


_AUDIO_STREAM_RE = re.compile(r"Stream #\d+:\d+[^:]*: Audio: (?P<rest>.*)")


def _parse_audio_stream(stderr: str) -> tuple[str, int, int] | None:
    """(codec, sample_rate, channels) of the first audio stream of input #0."""
    for line in _input_section(stderr).splitlines():
        m = _AUDIO_STREAM_RE.search(line)
        if not m:
            continue
        rest = m.group("rest")
        codec = rest.split(",")[0].split()[0] if rest.split() else "unknown"
        sr_m = re.search(r"(\d+) Hz", rest)
        sr = int(sr_m.group(1)) if sr_m else 0
        channels = 0
        if sr_m:
            after = rest[sr_m.end():].split(",")
            if len(after) > 1:
                channels = _parse_channels(after[1])
        return codec, sr, channels
    return None


# --------------------------------------------------------------------------------------
# probing and decoding
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AudioInfo:
    """What probe_audio found. duration_s is exact (decoded samples / sample_rate)."""

    duration_s: float
    sample_rate: int
    channels: int
    codec: str
    n_samples: int = 0


def probe_audio(path: str | os.PathLike) -> AudioInfo:
    """Probe an audio file with ffmpeg: duration (exact: decodes and counts samples),
    sample rate, channel count, codec. Raises AudioError (one line, naming the file)
    if it is missing, a directory, or ffmpeg cannot decode any audio from it."""
    p = _check_input_file(path)
    cmd = [
        ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-i", p,
        "-map", "0:a:0", "-vn", "-sn", "-dn", "-ac", "1", "-c:a", "pcm_s16le", "-f", "s16le", "pipe:1",
    ]
    n_bytes = 0
    with tempfile.TemporaryFile() as err:
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err)
        except OSError as e:  # pragma: no cover - ffmpeg missing
            raise AudioError(f"cannot run ffmpeg ({e})", path=p) from None
        assert proc.stdout is not None
        try:
            while True:
                chunk = proc.stdout.read(1 << 20)
                if not chunk:
                    break
                n_bytes += len(chunk)
        finally:
            proc.stdout.close()
            rc = proc.wait()
        err.seek(0)
        stderr = err.read().decode("utf-8", "replace")
    if rc != 0:
        raise AudioError(f"cannot decode audio: {_ffmpeg_reason(stderr, p)}", path=p)
    stream = _parse_audio_stream(stderr)
    if stream is None:
        raise AudioError("contains no audio stream", path=p)
    codec, sr, channels = stream
    if sr <= 0:
        raise AudioError("cannot determine the audio sample rate", path=p)
    n_samples = n_bytes // 2
    if n_samples == 0:
        raise AudioError("no audio samples could be decoded", path=p)
    return AudioInfo(
        duration_s=n_samples / sr, sample_rate=sr, channels=max(channels, 1), codec=codec,
        n_samples=n_samples,
    )


def decode_audio(path: str | os.PathLike, sample_rate: int = 44100, channels: int = 1) -> np.ndarray:
    """Decode (and resample) an audio file to float32 through an ffmpeg pipe.

    Returns shape (N,) for channels == 1, else (N, channels). AudioError on failure.
    """
    p = _check_input_file(path)
    if int(sample_rate) <= 0 or int(channels) <= 0:
        raise ValueError("sample_rate and channels must be positive")
    cmd = [
        ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-v", "error", "-i", p,
        "-map", "0:a:0", "-vn", "-sn", "-dn", "-ac", str(int(channels)), "-ar", str(int(sample_rate)),
        "-c:a", "pcm_f32le", "-f", "f32le", "pipe:1",
    ]
    try:
        proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True)
    except OSError as e:  # pragma: no cover
        raise AudioError(f"cannot run ffmpeg ({e})", path=p) from None
    if proc.returncode != 0:
        reason = _ffmpeg_reason(proc.stderr.decode("utf-8", "replace"), p)
        raise AudioError(f"cannot decode audio: {reason}", path=p)
    data = np.frombuffer(proc.stdout, dtype="<f4")
    n = data.size // int(channels)
    if n == 0:
        raise AudioError("no audio samples could be decoded", path=p)
    data = data[: n * int(channels)].astype(np.float32)
    return data if channels == 1 else data.reshape(n, int(channels))


# --------------------------------------------------------------------------------------
# WAV writing
# --------------------------------------------------------------------------------------


def write_wav(path: str | os.PathLike, samples: np.ndarray, sample_rate: int) -> Path:
    """Write 16-bit PCM WAV (mono for (N,), else (N, C)) atomically: a temp file in the
    same directory, then os.replace. Float input is clipped to [-1, 1]; int16 is kept."""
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
    path.parent.mkdir(parents=True, exist_ok=True)
    # a unique temp name in the same directory (opened "x": never clobbers; honours umask)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part")
    fh = open(tmp, "xb")
    try:
        with fh:
            with wave.open(fh, "wb") as w:
                w.setnchannels(pcm.shape[1])
                w.setsampwidth(2)
                w.setframerate(int(sample_rate))
                w.writeframes(pcm.tobytes())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


# --------------------------------------------------------------------------------------
# drum synthesiser
# --------------------------------------------------------------------------------------

VELOCITY_LEVELS = 16  # timbre (brightness) is rendered at this many velocity levels;
#                       loudness is applied exactly per event.

# Pan in [-1, 1] (-1 = left) from the drummer's perspective: hi-hat left, floor tom right.
# Kept slight.
_PAN = {
    "HIHATCLOSED": -0.45, "HIHATOPEN": -0.45, "HIHATPEDAL": -0.4,
    "SNARE": -0.12, "RIM": -0.12, "SIDESTICK": -0.12,
    "BASS": 0.0,
    "HIGHTOM": -0.15, "MIDTOM": 0.08, "LOWTOM": 0.2, "TOMRIM": 0.05,
    "FLOORTOM": 0.4, "FLOORTOM2": 0.5,
    "CRASH": -0.35, "CRASH2": 0.3, "SPLASH": -0.2, "CHINA": 0.55,
    "RIDE": 0.45, "RIDEBELL": 0.45, "COWBELL": 0.25,
}

# Relative peak level of each voice at full velocity.
_LEVEL = {
    "BASS": 0.95, "SNARE": 0.8, "RIM": 0.5, "SIDESTICK": 0.5, "TOMRIM": 0.5,
    "HIGHTOM": 0.72, "MIDTOM": 0.74, "LOWTOM": 0.76, "FLOORTOM": 0.8, "FLOORTOM2": 0.82,
    "HIHATCLOSED": 0.4, "HIHATOPEN": 0.38, "HIHATPEDAL": 0.3,
    "CRASH": 0.45, "CRASH2": 0.45, "SPLASH": 0.4, "CHINA": 0.45,
    "RIDE": 0.42, "RIDEBELL": 0.4, "COWBELL": 0.4,
}
_DEFAULT_LEVEL = 0.45
_MASTER = 0.65
_LIMIT = 0.89  # limiter threshold (about -1 dBFS)

_HATS = ("HIHATCLOSED", "HIHATOPEN", "HIHATPEDAL")

_TOM_PITCH = {"HIGHTOM": 220.0, "MIDTOM": 170.0, "LOWTOM": 135.0, "FLOORTOM": 102.0, "FLOORTOM2": 82.0}
_TOM_DECAY = {"HIGHTOM": 0.24, "MIDTOM": 0.28, "LOWTOM": 0.33, "FLOORTOM": 0.4, "FLOORTOM2": 0.48}

# The classic six inharmonic square-wave oscillators of an analogue hi-hat/cymbal.
_METAL_HZ = np.array([205.3, 304.4, 369.6, 522.7, 540.0, 800.0])


def _seed(*parts) -> int:
    return zlib.crc32("|".join(str(p) for p in parts).encode())


def _sos(kind: str, freq, sr: int, order: int = 2):
    nyq = 0.5 * sr
    if isinstance(freq, (tuple, list)):
        lo, hi = freq
        hi = min(hi, 0.45 * sr)
        lo = min(lo, 0.9 * hi)
        return signal.butter(order, [lo / nyq, hi / nyq], btype="bandpass", output="sos")
    f = min(freq, 0.45 * sr)
    return signal.butter(order, f / nyq, btype=kind, output="sos")


def _filt(x: np.ndarray, kind: str, freq, sr: int, order: int = 2) -> np.ndarray:
    return signal.sosfilt(_sos(kind, freq, sr, order), x)


def _shelf(x: np.ndarray, b: float, fc: float, sr: int, soft: float = 0.2) -> np.ndarray:
    """Velocity brightness: blend of the full signal and a low-passed copy; b in [0, 1]."""
    w = soft + (1.0 - soft) * b
    return w * x + (1.0 - w) * _filt(x, "lowpass", fc, sr)


def _metal(t: np.ndarray, rng: np.random.Generator, scale: float = 1.0, extra: int = 0) -> np.ndarray:
    freqs = _METAL_HZ * scale
    if extra:
        freqs = np.concatenate([freqs, rng.uniform(900.0, 6500.0, extra) * scale])
    phases = rng.uniform(0.0, 2.0 * np.pi, freqs.size)
    out = np.zeros_like(t)
    for f, ph in zip(freqs, phases):
        out += np.sign(np.sin(2.0 * np.pi * f * t + ph))
    return out / freqs.size


def _phase(freq: np.ndarray, sr: int) -> np.ndarray:
    """Phase of a time-varying frequency, zero at sample 0."""
    ph = np.cumsum(freq) * (2.0 * np.pi / sr)
    return ph - ph[0]


def _T(dur: float, sr: int) -> np.ndarray:
    return np.arange(int(round(dur * sr))) / sr


def _unit(x: np.ndarray) -> np.ndarray:
    return x / (np.max(np.abs(x)) + 1e-12)


@lru_cache(maxsize=64)
def _voice_base(kind: str, sr: int) -> dict:
    """The velocity-independent layers of a voice (noise, metal, partials), cached.

    Brightness-only voices return {"x": signal, "lp": low-passed signal}; the pitched
    drums return their noise layers and _voice_raw renders the pitched part per velocity.
    All noise is seeded by the voice name: deterministic.
    """
    rng = np.random.default_rng(_seed(kind, sr))

    def noise(n):
        return rng.standard_normal(n)

    def shelf_parts(x, fc):
        return {"x": x, "lp": _filt(x, "lowpass", fc, sr), "fc": fc}

    if kind == "BASS":
        t = _T(0.6, sr)
        click = _unit(_filt(noise(t.size), "highpass", 1500.0, sr) * np.exp(-t / 0.0025))
        blip = np.cos(2.0 * np.pi * 1800.0 * t) * np.exp(-t / 0.0015)
        return {"t": t, "click": click, "blip": blip}

    if kind == "SNARE":
        t = _T(0.4, sr)
        tone = (
            0.65 * np.sin(_phase(190.0 * (1.0 + 0.12 * np.exp(-t / 0.01)), sr))
            + 0.3 * np.sin(2.0 * np.pi * 330.0 * t)
        ) * np.exp(-t / 0.07)
        tone[:1] += 0.3 / 0.55  # stick transient
        snap = _unit(_filt(noise(t.size), "bandpass", (1000.0, 9000.0), sr))
        snap = snap * (0.75 * np.exp(-t / 0.04) + 0.25 * np.exp(-t / 0.14))
        return {"tone": tone, "tone_lp": _filt(tone, "lowpass", 2500.0, sr),
                "snap": snap, "snap_lp": _filt(snap, "lowpass", 2500.0, sr)}

    if kind in ("RIM", "SIDESTICK", "TOMRIM"):
        hi, lo = {"RIM": (1900.0, 900.0), "SIDESTICK": (1500.0, 650.0), "TOMRIM": (1300.0, 520.0)}[kind]
        t = _T(0.1, sr)
        x = (
            0.6 * np.cos(2.0 * np.pi * hi * t) * np.exp(-t / 0.007)
            + 0.5 * np.sin(2.0 * np.pi * lo * t) * np.exp(-t / 0.018)
            + 0.35 * _filt(noise(t.size), "bandpass", (2000.0, 8000.0), sr) * np.exp(-t / 0.004)
        )
        return shelf_parts(x, 2000.0) | {"soft": 0.2}

    if kind in _TOM_PITCH:
        tau = _TOM_DECAY[kind]
        t = _T(tau * 3.2, sr)
        att = _unit(_filt(noise(t.size), "bandpass", (700.0, 9000.0), sr) * np.exp(-t / 0.005))
        return {"t": t, "att": att}

    if kind in _HATS:
        dur, fc = {"HIHATCLOSED": (0.06, 7000.0), "HIHATOPEN": (0.45, 6500.0), "HIHATPEDAL": (0.04, 3500.0)}[kind]
        t = _T(dur, sr)
        m = _metal(t, rng, scale=1.0)
        src = 0.6 * _filt(m, "highpass", fc, sr) + 0.12 * _filt(noise(t.size), "highpass", fc - 1000.0, sr)
        if kind == "HIHATCLOSED":
            env = np.exp(-t / 0.012)
        elif kind == "HIHATOPEN":
            env = 0.3 * np.exp(-t / 0.01) + 0.7 * np.exp(-t / 0.17)
        else:
            src = _filt(src, "lowpass", 9000.0, sr)
            env = np.exp(-t / 0.008)
        return shelf_parts(src * env, 6000.0) | {"soft": 0.3}

    if kind in ("CRASH", "CRASH2", "SPLASH", "CHINA"):
        dur, tau, scale, hp = {
            "CRASH": (2.8, 0.9, 1.0, 3000.0),
            "CRASH2": (2.5, 0.8, 1.13, 3300.0),
            "SPLASH": (1.1, 0.3, 1.4, 4500.0),
            "CHINA": (2.0, 0.6, 0.8, 1200.0),
        }[kind]
        t = _T(dur, sr)
        m = _metal(t, rng, scale=scale, extra=10)
        if kind == "CHINA":
            m = m * (0.6 + 0.4 * np.sin(2.0 * np.pi * 430.0 * t))  # trashy ring modulation
            src = _filt(m + 0.15 * noise(t.size), "bandpass", (hp, 8000.0), sr)
        else:
            src = _filt(m + 0.15 * noise(t.size), "highpass", hp, sr)
        x = src * (0.45 * np.exp(-t / 0.02) + 0.55 * np.exp(-t / tau))
        stick = _unit(_filt(noise(t.size), "highpass", 2500.0, sr) * np.exp(-t / 0.0025))
        x = x + 0.6 * np.max(np.abs(x)) * stick
        return shelf_parts(x, 5000.0) | {"soft": 0.3}

    if kind == "RIDE":
        t = _T(2.2, sr)
        ping_f = np.array([2950.0, 4210.0, 5620.0, 7340.0])
        ping = sum(np.cos(2.0 * np.pi * f * t + i) for i, f in enumerate(ping_f)) / ping_f.size
        ping = ping * np.exp(-t / 0.12)
        wash = _filt(_metal(t, rng, scale=1.6, extra=8), "highpass", 5000.0, sr) * np.exp(-t / 1.0)
        stick = _filt(noise(t.size), "highpass", 3000.0, sr) * np.exp(-t / 0.003)
        return shelf_parts(0.6 * ping + 0.35 * wash + 0.4 * stick, 5000.0) | {"soft": 0.3}

    if kind == "RIDEBELL":
        t = _T(1.8, sr)
        f0 = 740.0
        x = np.zeros_like(t)
        for r, a in zip((1.0, 2.02, 2.76, 4.07, 5.42), (1.0, 0.6, 0.5, 0.3, 0.2)):
            x += a * np.cos(2.0 * np.pi * f0 * r * t) * np.exp(-t / (0.7 / r ** 0.5))
        x /= 2.6
        stick = _unit(_filt(noise(t.size), "highpass", 3000.0, sr) * np.exp(-t / 0.002))
        wash = _filt(_metal(t, rng, scale=1.6, extra=8), "highpass", 5000.0, sr) * np.exp(-t / 0.8)
        return shelf_parts(x + 0.3 * stick + 0.15 * wash, 3000.0) | {"soft": 0.35}

    if kind == "COWBELL":
        t = _T(0.45, sr)
        sq = np.sign(np.cos(2.0 * np.pi * 540.0 * t)) + 0.8 * np.sign(np.cos(2.0 * np.pi * 800.0 * t))
        x = _filt(sq, "bandpass", (450.0, 2600.0), sr) * (0.6 * np.exp(-t / 0.015) + 0.4 * np.exp(-t / 0.12))
        stick = _unit(_filt(noise(t.size), "highpass", 2500.0, sr) * np.exp(-t / 0.002))
        return shelf_parts(x + 0.5 * stick, 2500.0) | {"soft": 0.35}

    # unknown type: a generic click (no brightness change)
    t = _T(0.06, sr)
    x = (
        0.6 * _filt(noise(t.size), "bandpass", (1000.0, 6000.0), sr) * np.exp(-t / 0.005)
        + 0.5 * np.cos(2.0 * np.pi * 1000.0 * t) * np.exp(-t / 0.01)
    )
    return {"x": x, "lp": x, "soft": 1.0}


def _voice_raw(kind: str, b: float, sr: int) -> np.ndarray:
    """One hit of `kind` at brightness b in [0, 1] (mono float64, un-normalised).

    Brightness blends the voice with a low-passed copy of itself (w = soft + (1-soft) b);
    the kick and toms also get a deeper pitch drop and a harder stick click with b."""
    base = _voice_base(kind, sr)

    if kind == "BASS":
        t = base["t"]
        f = 50.0 + (100.0 + 25.0 * b) * np.exp(-t / 0.035)
        body = np.sin(_phase(f, sr)) * np.exp(-t / 0.3) * (1.0 - np.exp(-t / 0.0015))
        x = body + (0.25 + 0.35 * b) * base["click"] + (0.15 + 0.25 * b) * base["blip"]
        return _shelf(x, b, 3000.0, sr, soft=0.4)

    if kind == "SNARE":
        w = 0.2 + 0.8 * b
        g = 0.6 + 0.3 * b
        return 0.55 * (w * base["tone"] + (1 - w) * base["tone_lp"]) + g * (
            w * base["snap"] + (1 - w) * base["snap_lp"])

    if kind in _TOM_PITCH:
        f0, tau = _TOM_PITCH[kind], _TOM_DECAY[kind]
        t = base["t"]
        f = f0 * (1.0 + (0.35 + 0.35 * b) * np.exp(-t / 0.05))
        ph = _phase(f, sr)
        body = (np.sin(ph) + 0.25 * np.sin(1.59 * ph) * np.exp(-t / (0.35 * tau))) * np.exp(-t / tau)
        x = body + (0.4 + 0.35 * b) * base["att"]  # stick attack
        return _shelf(x, b, 1800.0, sr, soft=0.4)

    w = base["soft"] + (1.0 - base["soft"]) * b
    return w * base["x"] + (1.0 - w) * base["lp"]


def _fade_tail(x: np.ndarray, sr: int, ms: float = 5.0) -> np.ndarray:
    k = min(x.size, max(1, int(sr * ms / 1000.0)))
    x[-k:] *= np.linspace(1.0, 0.0, k)
    return x


@lru_cache(maxsize=32)
def _voice_norm(kind: str, sr: int) -> float:
    """Peak of the full-velocity render: brightness changes timbre, not the level scale."""
    return float(np.max(np.abs(_voice_raw(kind, 1.0, sr)))) or 1.0


@lru_cache(maxsize=1024)
def _voice(kind: str, level: int, sr: int) -> np.ndarray:
    """Cached mono voice (float32) at a quantised velocity level, peak ~ its mix level."""
    b = level / (VELOCITY_LEVELS - 1)
    x = _voice_raw(kind, b, sr)
    x = _fade_tail(x, sr) * (_LEVEL.get(kind, _DEFAULT_LEVEL) / _voice_norm(kind, sr))
    x = x.astype(np.float32)
    x.setflags(write=False)
    return x


def _velocity_gain(v: float) -> float:
    """Loudness curve: 1.0 at full velocity, about -9 dB at half, -17 dB at a quarter."""
    return float((0.1 + 0.9 * v) ** 1.7)


def _pan_gains(kind: str) -> tuple[float, float]:
    p = _PAN.get(kind, 0.0)
    th = (p + 1.0) * np.pi / 4.0
    return float(np.cos(th) * np.sqrt(2.0)), float(np.sin(th) * np.sqrt(2.0))


def _limit(buf: np.ndarray, sr: int, threshold: float = _LIMIT) -> np.ndarray:
    """Look-ahead peak limiter (in place on a (2, N) buffer): no sample exceeds threshold.

    The gain is the running minimum of threshold/|peak| over +-hold, smoothed over 10 ms
    (hold > smoothing/2, so the smoothed gain never exceeds the needed one): it dips
    ~15 ms before a loud hit and recovers ~15 ms after. Only regions near loud samples
    are processed."""
    n = buf.shape[1]
    if n == 0:
        return buf
    peak = np.maximum(np.abs(buf[0]), np.abs(buf[1]))
    loud = np.flatnonzero(peak > threshold)
    if loud.size == 0:
        return buf
    smooth = max(1, int(0.010 * sr)) | 1  # 10 ms smoothing (odd)
    hold = smooth + int(0.005 * sr)
    pad = hold + smooth
    # clusters of loud samples closer than 2*pad are processed together
    breaks = np.flatnonzero(np.diff(loud) > 2 * pad)
    starts = np.concatenate([[loud[0]], loud[breaks + 1]])
    ends = np.concatenate([loud[breaks], [loud[-1]]])
    for s0, e0 in zip(starts, ends):
        a, b = max(0, int(s0) - pad), min(n, int(e0) + pad + 1)
        target = np.minimum(1.0, threshold / np.maximum(peak[a:b], 1e-12)).astype(np.float32)
        g = ndimage.minimum_filter1d(target, size=2 * hold + 1, mode="constant", cval=1.0)
        g = ndimage.uniform_filter1d(g, size=smooth, mode="constant", cval=1.0)
        g = np.minimum(g, target)  # float rounding guard
        buf[:, a:b] *= g[None, :]
    return buf


def synthesize(events: Sequence[DrumEvent], duration_s: float, sample_rate: int = 44100) -> np.ndarray:
    """Render drum events to stereo audio, shape (N, 2) float32 in [-1, 1],
    N = round(duration_s * sample_rate).

    Every hit starts exactly at sample round(time_s * sample_rate) (sample-accurate).
    Velocity scales loudness (exactly, per event) and brightness (at VELOCITY_LEVELS
    levels). An open hi-hat is choked by the next hi-hat hit (closed, pedal or open).
    Deterministic: all noise is seeded. A look-ahead limiter keeps every sample below
    about -1 dBFS.
    """
    sr = int(sample_rate)
    if sr <= 0:
        raise ValueError("sample_rate must be positive")
    n = max(0, int(round(float(duration_s) * sr)))
    buf = np.zeros((2, n), dtype=np.float32)
    if n == 0 or not events:
        return np.ascontiguousarray(buf.T)

    evs = sorted(events, key=lambda e: (e.time_s, e.type, e.note))
    starts = [int(round(e.time_s * sr)) for e in evs]

    # Hi-hat choke: an open hat stops at the next hi-hat hit that starts later (a hit on
    # the same sample does not choke it).
    hat_starts = sorted(s for e, s in zip(evs, starts) if e.type in _HATS)
    choke: dict[int, int] = {}
    for i, (e, s) in enumerate(zip(evs, starts)):
        if e.type == "HIHATOPEN":
            j = bisect.bisect_right(hat_starts, s)
            if j < len(hat_starts):
                choke[i] = hat_starts[j]
    choke_fade = max(1, int(0.006 * sr))

    pans: dict[str, tuple[float, float]] = {}
    for i, (ev, s) in enumerate(zip(evs, starts)):
        if s >= n:
            continue
        level = min(VELOCITY_LEVELS - 1, max(1, int(round(ev.velocity01 * (VELOCITY_LEVELS - 1)))))
        v = _voice(ev.type, level, sr)
        length = min(v.size, n - s)
        seg = v[:length] * np.float32(_velocity_gain(ev.velocity01) * _MASTER)
        c = choke.get(i)
        if c is not None and c - s < length:
            k = c - s
            fade_n = min(choke_fade, length - k)
            seg[k: k + fade_n] *= np.linspace(1.0, 0.0, fade_n, dtype=np.float32)
            seg[k + fade_n:] = 0.0
            length = k + fade_n
            seg = seg[:length]
        if ev.type not in pans:
            pans[ev.type] = _pan_gains(ev.type)
        gl, gr = pans[ev.type]
        buf[0, s: s + length] += seg * np.float32(gl)
        buf[1, s: s + length] += seg * np.float32(gr)

    # voices still sounding at the end are cut: fade the last 10 ms instead of clicking
    k = min(n, int(0.01 * sr))
    buf[:, n - k:] *= np.linspace(1.0, 0.0, k, dtype=np.float32)[None, :]
    _limit(buf, sr)
    np.clip(buf, -1.0, 1.0, out=buf)
    return np.ascontiguousarray(buf.T)


# --------------------------------------------------------------------------------------
# onset detection
# --------------------------------------------------------------------------------------


def _band_flux(x: np.ndarray, sr: int, n_fft: int, hop: int, n_bands: int = 40, lag: int = 2,
               gamma: float = 100.0) -> np.ndarray:
    """Log band-energy flux (SuperFlux-style: the reference frame is `lag` hops back and
    max-filtered across neighbouring bands, which suppresses the flux of steady noise).
    Frame k covers samples [k*hop - n_fft, k*hop) of x (x is zero-padded on both sides)."""
    pad = np.concatenate([np.zeros(n_fft, np.float32), x.astype(np.float32), np.zeros(n_fft, np.float32)])
    n_frames = 1 + (pad.size - n_fft) // hop
    frames = np.lib.stride_tricks.sliding_window_view(pad, n_fft)[::hop][:n_frames]
    win = np.hanning(n_fft).astype(np.float32)
    freqs = np.fft.rfftfreq(n_fft, 1.0 / sr)
    edges = np.geomspace(40.0, min(18000.0, 0.49 * sr), n_bands + 1)
    band = np.searchsorted(edges, freqs) - 1
    keep = (band >= 0) & (band < n_bands)
    # (n_bins, n_bands) summing matrix
    agg = np.zeros((freqs.size, n_bands), np.float32)
    agg[np.flatnonzero(keep), band[keep]] = 1.0
    flux = np.zeros(n_frames, dtype=np.float64)
    hist = np.zeros((lag, n_bands), np.float32)  # the last `lag` frames of the previous chunk
    chunk = 4096
    for a in range(0, n_frames, chunk):
        spec = np.fft.rfft(frames[a: a + chunk] * win, axis=1)
        power = (spec.real ** 2 + spec.imag ** 2).astype(np.float32)
        lb = np.log1p(gamma * np.sqrt(power @ agg))
        ext = np.vstack([hist, lb])
        ref = ndimage.maximum_filter1d(ext[:-lag], size=3, axis=1, mode="nearest")
        flux[a: a + lb.shape[0]] = np.maximum(lb - ref, 0.0).sum(axis=1)
        hist = ext[-lag:]
    return flux


def _energy_rise(sig: np.ndarray, lo: int, hi: int, w: int, past: tuple[int, ...]):
    """For n in [lo, hi): the mean energy of sig[n : n+w] (the future), and for each
    length p in `past` the mean energy of sig[n-p : n] (the backgrounds)."""
    pmax = max(past)
    a0 = max(0, lo - pmax)
    b0 = min(sig.size, hi + w)
    e = np.concatenate([[0.0], np.cumsum(sig[a0:b0] ** 2)])
    n = np.arange(max(lo, 0), min(hi, sig.size)) - a0  # sample offsets into e
    fut_hi = np.minimum(n + w, b0 - a0)
    fut = (e[fut_hi] - e[n]) / np.maximum(fut_hi - n, 1)
    bgs = []
    for p in past:
        p_lo = np.maximum(n - p, 0)
        bgs.append((e[n] - e[p_lo]) / np.maximum(n - p_lo, 1))
    return fut, bgs


def detect_onsets(
    samples: np.ndarray,
    sample_rate: int,
    min_gap_s: float = 0.03,
    threshold: float = 1.3,
    floor: float = 0.02,
    rise: float = 4.0,
    n_fft: int = 512,
    hop: int = 128,
) -> np.ndarray:
    """Onset times (seconds, ascending) of percussive hits.

    1. Coarse: log band-energy flux, peak-picked (one peak per ``min_gap_s``) against an
       adaptive threshold: ``threshold`` x the local median over ~0.3 s, plus ``floor`` x
       the global maximum flux.
    2. Fine: around each candidate, the onset is where the energy of the next 0.5 ms first
       exceeds ``rise`` x the mean energy of the preceding 15 ms (and 0.75 ``rise`` x that
       of the preceding 3 ms; the next 3 ms must hold at least half that rise), measured on the signal high-passed at 2 kHz (every drum hit
       starts with a broadband transient; low ringing and beating are ignored). A
       candidate with no such rise (a decay, a choke, beating) is dropped.
    3. Onsets closer than ``min_gap_s`` are merged (the earliest kept).

    Sample-accurate to well under 2 ms on clean drum audio (e.g. ``synthesize`` output);
    very soft hits masked by loud cymbal wash may be missed.
    """
    sr = int(sample_rate)
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if x.ndim != 1:
        raise ValueError("samples must be (N,) or (N, C)")
    if x.size == 0 or not np.any(x):
        return np.zeros(0, dtype=np.float64)
    x = np.nan_to_num(x)

    flux = _band_flux(x, sr, n_fft, hop)
    ctx = max(3, int(round(0.15 * sr / hop)))
    med = ndimage.median_filter(flux, size=2 * ctx + 1, mode="nearest")
    thr = threshold * med + floor * float(flux.max())
    gap = max(1, int(round(min_gap_s * sr / hop)))
    is_max = flux >= ndimage.maximum_filter1d(flux, size=gap | 1, mode="constant")
    cand = np.flatnonzero(is_max & (flux > thr))
    if cand.size == 0:
        return np.zeros(0, dtype=np.float64)

    # The fine search looks at the high-passed signal only: every drum hit starts with a
    # broadband transient, while low ringing (kick/tom bodies, beating) would fool
    # short-window energy ratios.
    hp = signal.sosfilt(_sos("highpass", min(2000.0, 0.2 * sr), sr, order=4), x)
    w = max(2, int(round(0.0005 * sr)))  # 0.5 ms look-ahead energy
    past = (int(round(0.015 * sr)), int(round(0.003 * sr)))  # long and short backgrounds
    e_floor = 10.0 ** (-3.5) * float(ndimage.uniform_filter1d(hp * hp, size=w).max())  # -35 dB
    tiny = 1e-3 * e_floor + 1e-30
    onsets: list[int] = []
    for k in cand:
        end = int(k) * hop  # frame k covers [end - n_fft, end)
        lo = max(0, end - n_fft - 2 * hop)
        hi = min(x.size, end + hop)
        if hi - lo < 2:
            continue
        fut, (bg_long, bg_short) = _energy_rise(hp, lo, hi, w, past)
        sustained, _ = _energy_rise(hp, lo, hi, 6 * w, past[:1])
        ok = np.flatnonzero(
            (fut > rise * (bg_long + tiny))
            & (fut > 0.75 * rise * (bg_short + tiny))
            & (sustained > 0.5 * rise * (bg_long + tiny))
            & (fut > e_floor)
        )
        if ok.size:
            # the strongest rise in the window: where the look-ahead window just starts the hit
            onsets.append(lo + int(ok[np.argmax(fut[ok] / (bg_long[ok] + tiny))]))
    if not onsets:
        return np.zeros(0, dtype=np.float64)
    onsets.sort()
    merged = [onsets[0]]
    min_gap = min_gap_s * sr
    for s_ in onsets[1:]:
        if s_ - merged[-1] >= min_gap:
            merged.append(s_)
    return np.asarray(merged, dtype=np.float64) / sr
