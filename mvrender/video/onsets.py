"""Onset detection: the times of percussive hits in audio (the sync test checks a soundtrack with it).

detect_onsets(samples, sample_rate, ...) -> onset times in seconds
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, signal

__all__ = ["detect_onsets"]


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
       of the preceding 3 ms; the next 3 ms must hold at least half that rise), measured on
       the signal high-passed at 2 kHz (every drum hit starts with a broadband transient;
       low ringing and beating are ignored). A candidate with no such rise (a decay, a
       choke, beating) is dropped.
    3. Onsets closer than ``min_gap_s`` are merged (the earliest kept).

    Sample-accurate to well under 2 ms on clean drum audio (e.g. ``synth.synthesize`` output);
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
    cand = _candidates(_band_flux(x, sr, n_fft, hop), sr, hop, min_gap_s, threshold, floor)
    onsets = _refine(x, sr, cand, n_fft, hop, rise) if cand.size else []
    if not onsets:
        return np.zeros(0, dtype=np.float64)
    onsets.sort()
    merged = [onsets[0]]
    min_gap = min_gap_s * sr
    for s_ in onsets[1:]:
        if s_ - merged[-1] >= min_gap:
            merged.append(s_)
    return np.asarray(merged, dtype=np.float64) / sr


def _candidates(flux: np.ndarray, sr: int, hop: int, min_gap_s: float, threshold: float,
                floor: float) -> np.ndarray:
    """Frames where the flux peaks (one per min_gap_s) above threshold x its local median
    plus floor x its maximum."""
    ctx = max(3, int(round(0.15 * sr / hop)))
    med = ndimage.median_filter(flux, size=2 * ctx + 1, mode="nearest")
    thr = threshold * med + floor * float(flux.max())
    gap = max(1, int(round(min_gap_s * sr / hop)))
    is_max = flux >= ndimage.maximum_filter1d(flux, size=gap | 1, mode="constant")
    return np.flatnonzero(is_max & (flux > thr))


def _refine(x: np.ndarray, sr: int, cand: np.ndarray, n_fft: int, hop: int, rise: float) -> list[int]:
    """The sample of each candidate frame's hit (candidates without a sharp rise are dropped)."""
    # The fine search looks at the high-passed signal only: every drum hit starts with a
    # broadband transient, while low ringing (kick/tom bodies, beating) would fool
    # short-window energy ratios.
    sos = signal.butter(4, min(2000.0, 0.2 * sr) / (0.5 * sr), btype="highpass", output="sos")
    hp = signal.sosfilt(sos, x)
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
    return onsets
