"""The transcriber's view of the sound: a magnitude spectrogram on log-spaced bands, its harmonic part
removed (median-filter HPSS, Fitzgerald 2010), so that bass and chords weigh less than the drums.

    bands = BandSpectrogram.of(samples, sample_rate)     # bands.v : (n_bands, n_frames) magnitude
    bands.frame(t)                                       # the frame of t seconds

Frame k is centred on sample ``k * HOP`` (10 ms hops at 44.1 kHz).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import ndimage

SAMPLE_RATE = 44100
N_FFT = 2048
HOP = 441                 # 10 ms
F_MIN, F_MAX = 30.0, 16000.0
HPSS_MAX_HZ = 8000.0      # above this everything counts as percussive (chords and bass hardly reach it)
HPSS_FRAMES = 17          # the harmonic median runs over 170 ms of one bin
HPSS_BINS = 17            # the percussive median over 365 Hz of one frame
HPSS_STRIDE = 2           # both read every second frame or bin of their span (9 of 17: 3x faster)
CHUNK = 3000              # frames per STFT chunk (30 s): bounded memory on long songs


@lru_cache(maxsize=4)
def band_matrix(sample_rate: int = SAMPLE_RATE, n_fft: int = N_FFT) -> np.ndarray:
    """(n_fft // 2 + 1, n_bands) float32 triangular filters, centres log-spaced from F_MIN to F_MAX Hz
    (96 steps, rounded to FFT bins, so low bands are one bin apart: about 60 bands at 44.1 kHz); each
    bin's weights sum to at most 1 (below the lowest centre a bin counts fully in band 0)."""
    freqs = np.fft.rfftfreq(n_fft, 1.0 / sample_rate)
    df = freqs[1]
    centres = np.unique(np.round(np.geomspace(F_MIN, min(F_MAX, 0.45 * sample_rate), 96) / df)) * df
    n_bands = centres.size
    m = np.zeros((freqs.size, n_bands), np.float32)
    for b in range(n_bands):
        lo = centres[b - 1] if b else 0.0
        hi = centres[b + 1] if b + 1 < n_bands else centres[b]
        up = (freqs - lo) / max(centres[b] - lo, 1e-9)
        down = (hi - freqs) / max(hi - centres[b], 1e-9) if hi > centres[b] else (freqs <= hi).astype(float)
        m[:, b] = np.clip(np.minimum(up, down), 0.0, 1.0)
    m[freqs <= centres[0], 0] = 1.0
    return m


def _stft_mag(x: np.ndarray, a: int, b: int) -> np.ndarray:
    """|STFT| of frames a..b-1 of x (x already padded by N_FFT // 2 on both sides): (n_bins, b - a)."""
    win = np.hanning(N_FFT).astype(np.float32)
    frames = np.lib.stride_tricks.sliding_window_view(x, N_FFT)[a * HOP: b * HOP: HOP]
    return np.abs(np.fft.rfft(frames * win, axis=1)).T.astype(np.float32)


def _taps(span: int) -> np.ndarray:
    """(span,) bool: every HPSS_STRIDE-th of ``span`` neighbours, the centre among them."""
    return np.arange(span) % HPSS_STRIDE == (span // 2) % HPSS_STRIDE


def percussive(mag: np.ndarray, n_bins: int) -> np.ndarray:
    """The percussive part of a magnitude spectrogram (n_all_bins, T): a soft Wiener mask P²/(P² + H²)
    on its first ``n_bins`` bins, P and H the medians across bins and across frames (every second one of
    the span); the bins above are kept whole."""
    out = mag.copy()
    mag = mag[:n_bins]
    harm = ndimage.median_filter(mag, footprint=_taps(HPSS_FRAMES)[None, :], mode="nearest")
    perc = ndimage.median_filter(mag, footprint=_taps(HPSS_BINS)[:, None], mode="nearest")
    p2, h2 = perc * perc, harm * harm
    out[:n_bins] = mag * (p2 / (p2 + h2 + 1e-12))
    return out


@dataclass(frozen=True)
class BandSpectrogram:
    """v : (n_bands, n_frames) float32 band magnitudes of the percussive part; raw : the same of the whole
    sound (the network reads both; the hits' loudness and the toms' pitch come from raw); sample_rate,
    hop in samples."""

    v: np.ndarray
    raw: np.ndarray
    sample_rate: int
    hop: int = HOP

    @classmethod
    def of(cls, samples: np.ndarray, sample_rate: int = SAMPLE_RATE, progress=None) -> "BandSpectrogram":
        """``samples`` (N,) float mono at ``sample_rate`` (44.1 kHz expected: the network's bands).
        ``progress(n)`` is told of every n frames done."""
        x = np.asarray(samples, dtype=np.float32)
        n_frames = 1 + x.size // HOP
        pad = np.concatenate([np.zeros(N_FFT // 2, np.float32), x, np.zeros(N_FFT, np.float32)])
        fb = band_matrix(int(sample_rate))
        v = np.zeros((fb.shape[1], n_frames), np.float32)
        n_hpss = int(HPSS_MAX_HZ * N_FFT / sample_rate)
        raw = np.zeros_like(v)
        margin = HPSS_FRAMES
        for a in range(0, n_frames, CHUNK):
            b = min(n_frames, a + CHUNK)
            lo, hi = max(0, a - margin), min(n_frames, b + margin)
            mag = _stft_mag(pad, lo, hi)
            raw[:, a:b] = (fb.T @ mag)[:, a - lo: b - lo]
            v[:, a:b] = (fb.T @ percussive(mag, n_hpss))[:, a - lo: b - lo]
            if progress is not None:
                progress(b - a)
        return cls(v=v, raw=raw, sample_rate=int(sample_rate))

    def frame(self, time_s) -> np.ndarray:
        return np.round(np.asarray(time_s, dtype=np.float64) * self.sample_rate / self.hop).astype(int)
