"""A small numpy drum synthesiser: drum hits → stereo audio.

    synthesize(times_s, types, velocities, duration_s, sample_rate=44100) -> (N, 2) float32 in [-1, 1]

Each drum voice is one row of ``VOICES``: the sound family that makes it (kick, snare, stick, tom, hat,
cymbal, ride, bell, cowbell; a click for a type not in the table), the family's parameters for this voice,
its level and its pan. A family builds the velocity-independent layers once per voice and sample rate
(cached; all noise seeded by the voice's name) and renders a hit from them at a brightness b in [0, 1].
"""

from __future__ import annotations

import bisect
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Sequence

import numpy as np
from scipy import ndimage, signal

__all__ = ["synthesize", "VOICES", "Voice", "Sound", "VELOCITY_LEVELS"]

VELOCITY_LEVELS = 16  # timbre (brightness) is rendered at this many velocity levels;
#                       loudness is applied exactly per event.
_MASTER = 0.65
_LIMIT = 0.89  # limiter threshold (about -1 dBFS)

# The classic six inharmonic square-wave oscillators of an analogue hi-hat/cymbal.
_METAL_HZ = np.array([205.3, 304.4, 369.6, 522.7, 540.0, 800.0])


# ---------------------------------------------------------------------- signal helpers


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


def _blend(x: np.ndarray, lp: np.ndarray, b: float, soft: float) -> np.ndarray:
    """Velocity brightness: w x + (1 - w) lp with w = soft + (1 - soft) b, lp a low-passed copy of x."""
    w = soft + (1.0 - soft) * b
    return w * x + (1.0 - w) * lp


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


def _decays(t: np.ndarray, terms: tuple[tuple[float, float], ...]) -> np.ndarray:
    """An envelope: the sum of amplitude x exp(-t / tau) over (amplitude, tau) terms."""
    return sum(a * np.exp(-t / tau) for a, tau in terms)


def _stick(t: np.ndarray, rng: np.random.Generator, sr: int, hp: float, tau: float) -> np.ndarray:
    """A stick's click: high-passed noise under a short decay, peak 1."""
    return _unit(_filt(rng.standard_normal(t.size), "highpass", hp, sr) * np.exp(-t / tau))


# ---------------------------------------------------------------------- sound families
# layers(rng, sr, **params) -> dict of velocity-independent signals; hit(layers, b, sr, **params) -> one hit


def _kick_layers(rng, sr):
    t = _T(0.6, sr)
    click = _stick(t, rng, sr, 1500.0, 0.0025)
    blip = np.cos(2.0 * np.pi * 1800.0 * t) * np.exp(-t / 0.0015)
    return {"t": t, "click": click, "blip": blip}


def _kick_hit(layers, b, sr):
    """The pitch drop deepens and the beater click hardens with b."""
    t = layers["t"]
    f = 50.0 + (100.0 + 25.0 * b) * np.exp(-t / 0.035)
    body = np.sin(_phase(f, sr)) * np.exp(-t / 0.3) * (1.0 - np.exp(-t / 0.0015))
    x = body + (0.25 + 0.35 * b) * layers["click"] + (0.15 + 0.25 * b) * layers["blip"]
    return _blend(x, _filt(x, "lowpass", 3000.0, sr), b, 0.4)


def _snare_layers(rng, sr):
    t = _T(0.4, sr)
    tone = (
        0.65 * np.sin(_phase(190.0 * (1.0 + 0.12 * np.exp(-t / 0.01)), sr))
        + 0.3 * np.sin(2.0 * np.pi * 330.0 * t)
    ) * np.exp(-t / 0.07)
    tone[:1] += 0.3 / 0.55  # stick transient
    snap = _unit(_filt(rng.standard_normal(t.size), "bandpass", (1000.0, 9000.0), sr))
    snap = snap * _decays(t, ((0.75, 0.04), (0.25, 0.14)))
    return {"tone": tone, "tone_lp": _filt(tone, "lowpass", 2500.0, sr),
            "snap": snap, "snap_lp": _filt(snap, "lowpass", 2500.0, sr)}


def _snare_hit(layers, b, sr):
    """The snares get louder with b."""
    tone = _blend(layers["tone"], layers["tone_lp"], b, 0.2)
    return 0.55 * tone + (0.6 + 0.3 * b) * _blend(layers["snap"], layers["snap_lp"], b, 0.2)


def _tom_layers(rng, sr, pitch_hz, decay_s):
    t = _T(decay_s * 3.2, sr)
    att = _unit(_filt(rng.standard_normal(t.size), "bandpass", (700.0, 9000.0), sr) * np.exp(-t / 0.005))
    return {"t": t, "att": att}


def _tom_hit(layers, b, sr, pitch_hz, decay_s):
    """The pitch drop deepens and the stick attack hardens with b."""
    t = layers["t"]
    f = pitch_hz * (1.0 + (0.35 + 0.35 * b) * np.exp(-t / 0.05))
    ph = _phase(f, sr)
    body = (np.sin(ph) + 0.25 * np.sin(1.59 * ph) * np.exp(-t / (0.35 * decay_s))) * np.exp(-t / decay_s)
    x = body + (0.4 + 0.35 * b) * layers["att"]
    return _blend(x, _filt(x, "lowpass", 1800.0, sr), b, 0.4)


def _stick_layers(rng, sr, click_hz, knock_hz):
    """A rim or cross-stick: a high click, a lower knock, a burst of noise."""
    t = _T(0.1, sr)
    return (
        0.6 * np.cos(2.0 * np.pi * click_hz * t) * np.exp(-t / 0.007)
        + 0.5 * np.sin(2.0 * np.pi * knock_hz * t) * np.exp(-t / 0.018)
        + 0.35 * _filt(rng.standard_normal(t.size), "bandpass", (2000.0, 8000.0), sr) * np.exp(-t / 0.004)
    )


def _hat_layers(rng, sr, duration_s, highpass_hz, envelope, lowpass_hz=None):
    t = _T(duration_s, sr)
    m = _metal(t, rng, scale=1.0)
    src = 0.6 * _filt(m, "highpass", highpass_hz, sr) + 0.12 * _filt(
        rng.standard_normal(t.size), "highpass", highpass_hz - 1000.0, sr)
    if lowpass_hz is not None:
        src = _filt(src, "lowpass", lowpass_hz, sr)
    return src * _decays(t, envelope)


def _cymbal_layers(rng, sr, duration_s, decay_s, scale, highpass_hz=None, band_hz=None, ring_hz=None):
    """Metal and noise, high-passed (or band-passed), a ring modulation for a china's trash."""
    t = _T(duration_s, sr)
    m = _metal(t, rng, scale=scale, extra=10)
    if ring_hz is not None:
        m = m * (0.6 + 0.4 * np.sin(2.0 * np.pi * ring_hz * t))
    noisy = m + 0.15 * rng.standard_normal(t.size)
    if band_hz is None:
        src = _filt(noisy, "highpass", highpass_hz, sr)
    else:
        src = _filt(noisy, "bandpass", band_hz, sr)
    x = src * _decays(t, ((0.45, 0.02), (0.55, decay_s)))
    return x + 0.6 * np.max(np.abs(x)) * _stick(t, rng, sr, 2500.0, 0.0025)


def _ride_layers(rng, sr):
    t = _T(2.2, sr)
    ping_f = np.array([2950.0, 4210.0, 5620.0, 7340.0])
    ping = sum(np.cos(2.0 * np.pi * f * t + i) for i, f in enumerate(ping_f)) / ping_f.size
    ping = ping * np.exp(-t / 0.12)
    wash = _filt(_metal(t, rng, scale=1.6, extra=8), "highpass", 5000.0, sr) * np.exp(-t / 1.0)
    stick = _filt(rng.standard_normal(t.size), "highpass", 3000.0, sr) * np.exp(-t / 0.003)
    return 0.6 * ping + 0.35 * wash + 0.4 * stick


def _bell_layers(rng, sr):
    t = _T(1.8, sr)
    f0 = 740.0
    x = np.zeros_like(t)
    for r, a in zip((1.0, 2.02, 2.76, 4.07, 5.42), (1.0, 0.6, 0.5, 0.3, 0.2)):
        x += a * np.cos(2.0 * np.pi * f0 * r * t) * np.exp(-t / (0.7 / r ** 0.5))
    x /= 2.6
    stick = _stick(t, rng, sr, 3000.0, 0.002)
    wash = _filt(_metal(t, rng, scale=1.6, extra=8), "highpass", 5000.0, sr) * np.exp(-t / 0.8)
    return x + 0.3 * stick + 0.15 * wash


def _cowbell_layers(rng, sr):
    t = _T(0.45, sr)
    sq = np.sign(np.cos(2.0 * np.pi * 540.0 * t)) + 0.8 * np.sign(np.cos(2.0 * np.pi * 800.0 * t))
    x = _filt(sq, "bandpass", (450.0, 2600.0), sr) * _decays(t, ((0.6, 0.015), (0.4, 0.12)))
    return x + 0.5 * _stick(t, rng, sr, 2500.0, 0.002)


def _click_layers(rng, sr):
    t = _T(0.06, sr)
    return (
        0.6 * _filt(rng.standard_normal(t.size), "bandpass", (1000.0, 6000.0), sr) * np.exp(-t / 0.005)
        + 0.5 * np.cos(2.0 * np.pi * 1000.0 * t) * np.exp(-t / 0.01)
    )


@dataclass(frozen=True)
class Sound:
    """A family of voices. ``layers(rng, sr, **params)`` makes what does not depend on velocity;
    ``hit(layers, b, sr, **params)`` one hit at brightness b in [0, 1]. A family without its own ``hit``
    is a single signal blended with its copy low-passed at ``cutoff_hz`` (None: no brightness change)
    by w = soft + (1 - soft) b."""

    layers: Callable[..., object]
    hit: Callable[..., np.ndarray] | None = None
    soft: float = 1.0
    cutoff_hz: float | None = None


KICK = Sound(_kick_layers, _kick_hit)
SNARE = Sound(_snare_layers, _snare_hit)
TOM = Sound(_tom_layers, _tom_hit)
STICK = Sound(_stick_layers, soft=0.2, cutoff_hz=2000.0)
HAT = Sound(_hat_layers, soft=0.3, cutoff_hz=6000.0)
CYMBAL = Sound(_cymbal_layers, soft=0.3, cutoff_hz=5000.0)
RIDE = Sound(_ride_layers, soft=0.3, cutoff_hz=5000.0)
BELL = Sound(_bell_layers, soft=0.35, cutoff_hz=3000.0)
COWBELL = Sound(_cowbell_layers, soft=0.35, cutoff_hz=2500.0)
CLICK = Sound(_click_layers)


@dataclass(frozen=True)
class Voice:
    """One drum voice: its sound family with this voice's parameters, its relative peak level at full
    velocity, and its pan in [-1, 1] (-1 = left, from the drummer's perspective; kept slight)."""

    sound: Sound
    level: float
    pan: float
    params: dict = field(default_factory=dict)


VOICES: dict[str, Voice] = {
    "BASS": Voice(KICK, 0.95, 0.0),
    "SNARE": Voice(SNARE, 0.8, -0.12),
    "RIM": Voice(STICK, 0.5, -0.12, {"click_hz": 1900.0, "knock_hz": 900.0}),
    "SIDESTICK": Voice(STICK, 0.5, -0.12, {"click_hz": 1500.0, "knock_hz": 650.0}),
    "TOMRIM": Voice(STICK, 0.5, 0.05, {"click_hz": 1300.0, "knock_hz": 520.0}),
    "HIGHTOM": Voice(TOM, 0.72, -0.15, {"pitch_hz": 220.0, "decay_s": 0.24}),
    "MIDTOM": Voice(TOM, 0.74, 0.08, {"pitch_hz": 170.0, "decay_s": 0.28}),
    "LOWTOM": Voice(TOM, 0.76, 0.2, {"pitch_hz": 135.0, "decay_s": 0.33}),
    "FLOORTOM": Voice(TOM, 0.8, 0.4, {"pitch_hz": 102.0, "decay_s": 0.4}),
    "FLOORTOM2": Voice(TOM, 0.82, 0.5, {"pitch_hz": 82.0, "decay_s": 0.48}),
    "HIHATCLOSED": Voice(HAT, 0.4, -0.45, {"duration_s": 0.06, "highpass_hz": 7000.0,
                                           "envelope": ((1.0, 0.012),)}),
    "HIHATOPEN": Voice(HAT, 0.38, -0.45, {"duration_s": 0.45, "highpass_hz": 6500.0,
                                          "envelope": ((0.3, 0.01), (0.7, 0.17))}),
    "HIHATPEDAL": Voice(HAT, 0.3, -0.4, {"duration_s": 0.04, "highpass_hz": 3500.0,
                                         "envelope": ((1.0, 0.008),), "lowpass_hz": 9000.0}),
    "CRASH": Voice(CYMBAL, 0.45, -0.35, {"duration_s": 2.8, "decay_s": 0.9, "scale": 1.0,
                                         "highpass_hz": 3000.0}),
    "CRASH2": Voice(CYMBAL, 0.45, 0.3, {"duration_s": 2.5, "decay_s": 0.8, "scale": 1.13,
                                        "highpass_hz": 3300.0}),
    "SPLASH": Voice(CYMBAL, 0.4, -0.2, {"duration_s": 1.1, "decay_s": 0.3, "scale": 1.4,
                                        "highpass_hz": 4500.0}),
    "CHINA": Voice(CYMBAL, 0.45, 0.55, {"duration_s": 2.0, "decay_s": 0.6, "scale": 0.8,
                                        "band_hz": (1200.0, 8000.0), "ring_hz": 430.0}),
    "RIDE": Voice(RIDE, 0.42, 0.45),
    "RIDEBELL": Voice(BELL, 0.4, 0.45),
    "COWBELL": Voice(COWBELL, 0.4, 0.25),
}
UNKNOWN = Voice(CLICK, 0.45, 0.0)  # a type not in VOICES: a generic click, its noise seeded by its name

_HATS = ("HIHATCLOSED", "HIHATOPEN", "HIHATPEDAL")  # an open hi-hat is choked by the next of these


# ---------------------------------------------------------------------- rendering one voice


@lru_cache(maxsize=64)
def _voice_layers(kind: str, sr: int):
    """The velocity-independent layers of a voice, cached: its sound's own layers, or for a blended
    sound {"x": signal, "lp": its low-passed copy}. All noise is seeded by the voice name."""
    voice = VOICES.get(kind, UNKNOWN)
    layers = voice.sound.layers(np.random.default_rng(_seed(kind, sr)), sr, **voice.params)
    if voice.sound.hit is not None:
        return layers
    cutoff = voice.sound.cutoff_hz
    return {"x": layers, "lp": layers if cutoff is None else _filt(layers, "lowpass", cutoff, sr)}


def _voice_raw(kind: str, b: float, sr: int) -> np.ndarray:
    """One hit of `kind` at brightness b in [0, 1] (mono float64, un-normalised)."""
    voice = VOICES.get(kind, UNKNOWN)
    layers = _voice_layers(kind, sr)
    if voice.sound.hit is not None:
        return voice.sound.hit(layers, b, sr, **voice.params)
    return _blend(layers["x"], layers["lp"], b, voice.sound.soft)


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
    x = _fade_tail(x, sr) * (VOICES.get(kind, UNKNOWN).level / _voice_norm(kind, sr))
    x = x.astype(np.float32)
    x.setflags(write=False)
    return x


def _velocity_gain(v: float) -> float:
    """Loudness curve: 1.0 at full velocity, about -9 dB at half, -17 dB at a quarter."""
    return float((0.1 + 0.9 * v) ** 1.7)


def _pan_gains(kind: str) -> tuple[float, float]:
    th = (VOICES.get(kind, UNKNOWN).pan + 1.0) * np.pi / 4.0
    return float(np.cos(th) * np.sqrt(2.0)), float(np.sin(th) * np.sqrt(2.0))


# ---------------------------------------------------------------------- the mix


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


def _choke_points(types: list[str], starts: list[int]) -> dict[int, int]:
    """Hit index → the sample where an open hi-hat stops: the next hi-hat hit that starts later
    (a hit on the same sample does not choke it)."""
    hat_starts = sorted(s for kind, s in zip(types, starts) if kind in _HATS)
    choke: dict[int, int] = {}
    for i, (kind, s) in enumerate(zip(types, starts)):
        if kind == "HIHATOPEN":
            j = bisect.bisect_right(hat_starts, s)
            if j < len(hat_starts):
                choke[i] = hat_starts[j]
    return choke


def synthesize(times_s: Sequence[float], types: Sequence[str], velocities: Sequence[float],
               duration_s: float, sample_rate: int = 44100) -> np.ndarray:
    """Render drum hits to stereo audio, shape (N, 2) float32 in [-1, 1], N = round(duration_s * sample_rate).

    times_s    : (E,) seconds from the song's start
    types      : (E,) event types (VOICES' keys; another type sounds as a click)
    velocities : (E,) in (0, 1], used as float64 (a Motion's float32 velocities sound the same but differ
                 from the float64 velocity01 of the DrumEvents they came from in the last bits)

    Every hit starts exactly at sample round(time_s * sample_rate) (sample-accurate). Hits are mixed in
    (time, type) order, hits at the same time and of the same type in the order given. Velocity scales
    loudness (exactly, per hit) and brightness (at VELOCITY_LEVELS levels). An open hi-hat is choked by
    the next hi-hat hit (closed, pedal or open). Deterministic: all noise is seeded. A look-ahead
    limiter keeps every sample below about -1 dBFS.
    """
    sr = int(sample_rate)
    if sr <= 0:
        raise ValueError("sample_rate must be positive")
    times = np.asarray(times_s, dtype=np.float64).tolist()
    kinds = [str(k) for k in types]
    vels = np.asarray(velocities, dtype=np.float64).tolist()
    if not len(times) == len(kinds) == len(vels):
        raise ValueError(f"times_s, types and velocities differ in length: "
                         f"{len(times)}, {len(kinds)}, {len(vels)}")
    n = max(0, int(round(float(duration_s) * sr)))
    buf = np.zeros((2, n), dtype=np.float32)
    if n == 0 or not times:
        return np.ascontiguousarray(buf.T)

    order = sorted(range(len(times)), key=lambda i: (times[i], kinds[i]))
    times, kinds, vels = [times[i] for i in order], [kinds[i] for i in order], [vels[i] for i in order]
    starts = [int(round(t * sr)) for t in times]
    choke = _choke_points(kinds, starts)
    choke_fade = max(1, int(0.006 * sr))

    pans: dict[str, tuple[float, float]] = {}
    for i, (kind, vel, s) in enumerate(zip(kinds, vels, starts)):
        if s >= n:
            continue
        level = min(VELOCITY_LEVELS - 1, max(1, int(round(vel * (VELOCITY_LEVELS - 1)))))
        v = _voice(kind, level, sr)
        length = min(v.size, n - s)
        seg = v[:length] * np.float32(_velocity_gain(vel) * _MASTER)
        c = choke.get(i)
        if c is not None and c - s < length:
            k = c - s
            fade_n = min(choke_fade, length - k)
            seg[k: k + fade_n] *= np.linspace(1.0, 0.0, fade_n, dtype=np.float32)
            seg[k + fade_n:] = 0.0
            length = k + fade_n
            seg = seg[:length]
        if kind not in pans:
            pans[kind] = _pan_gains(kind)
        gl, gr = pans[kind]
        buf[0, s: s + length] += seg * np.float32(gl)
        buf[1, s: s + length] += seg * np.float32(gr)

    # voices still sounding at the end are cut: fade the last 10 ms instead of clicking
    k = min(n, int(0.01 * sr))
    buf[:, n - k:] *= np.linspace(1.0, 0.0, k, dtype=np.float32)[None, :]
    _limit(buf, sr)
    np.clip(buf, -1.0, 1.0, out=buf)
    return np.ascontiguousarray(buf.T)
