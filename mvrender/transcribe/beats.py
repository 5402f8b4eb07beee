"""The song's beats from its drums: tempo by the autocorrelation of an onset envelope, weighted towards
120 bpm, then the beat times by dynamic programming (Ellis, "Beat tracking by dynamic programming",
2007), and which beat starts the bar (the one the kick plays most).

    beats = track_beats(envelope, frame_s)       # (B,) seconds
    phase = bar_phase(beats, kick_times)         # 0..3: beats[phase::4] are the downbeats
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from mvrender.transcribe.hits import refined

MIN_BPM, MAX_BPM = 60.0, 200.0
PRIOR_BPM, PRIOR_OCTAVES = 120.0, 1.0     # the tempo prior: log-Gaussian around 120 bpm, σ one octave
TIGHTNESS = 100.0                          # how strongly beats keep the tempo (Ellis' α)
BEATS_PER_BAR = 4


def envelope(act: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(T,) onset envelope from the classes' onset activations ``act`` (C, T): their sum weighted by
    ``weights`` (C,) (kick and snare carry the beat; hi-hats and cymbals play between the beats as often
    as on them), its local mean (±0.5 s at 10 ms frames) removed, scaled to unit standard deviation."""
    env = np.asarray(weights, dtype=np.float64) @ np.asarray(act, dtype=np.float64)
    env = np.maximum(env - ndimage.uniform_filter1d(env, 101, mode="constant"), 0.0)
    return env / max(float(env.std()), 1e-12)


def tempo_period(env: np.ndarray, frame_s: float) -> float:
    """The beat period in frames (fractional): the lag of the largest prior-weighted autocorrelation."""
    n = env.size
    spec = np.fft.rfft(env - env.mean(), 2 * n)
    ac = np.fft.irfft(spec * np.conj(spec))[:n]
    lo, hi = int(60.0 / MAX_BPM / frame_s), min(n - 2, int(np.ceil(60.0 / MIN_BPM / frame_s)))
    if hi <= lo + 2:
        return 0.5 / frame_s
    lags = np.arange(lo, hi + 1)
    bpm = 60.0 / (lags * frame_s)
    weight = np.exp(-0.5 * (np.log2(bpm / PRIOR_BPM) / PRIOR_OCTAVES) ** 2)
    score = ac[lags] * weight
    return float(lags[0] + refined(score, int(np.argmax(score))))


def track_beats(env: np.ndarray, frame_s: float) -> np.ndarray:
    """(B,) beat times in seconds: the path through the envelope ``env`` (T,) that collects the most
    onset strength while its steps stay near the tempo period (a log-squared penalty)."""
    n = env.size
    period = tempo_period(env, frame_s)
    if n < 2 * period:
        return np.arange(0.0, n * frame_s, period * frame_s)
    offs = np.arange(int(round(period / 2)), int(round(2 * period)) + 1)
    penalty = -TIGHTNESS * np.log(offs / period) ** 2
    score = env.astype(np.float64).copy()
    back = np.full(n, -1, dtype=int)
    for t in range(offs[0], n):
        prev = t - offs
        ok = prev >= 0
        cand = score[prev[ok]] + penalty[ok]
        j = int(np.argmax(cand))
        if cand[j] > 0:
            score[t] += cand[j]
            back[t] = prev[ok][j]
    tail = np.arange(max(0, n - int(round(period))), n)
    t = int(tail[np.argmax(score[tail])])
    path = [t]
    while back[path[-1]] >= 0:
        path.append(back[path[-1]])
    return np.asarray(path[::-1], dtype=np.float64) * frame_s


def bar_phase(beats: np.ndarray, kicks: np.ndarray, tolerance_s: float = 0.07) -> int:
    """0..BEATS_PER_BAR-1: which beats (beats[phase::BEATS_PER_BAR]) start the bars: the ones with the
    most kicks within ``tolerance_s`` (0 without kicks)."""
    if beats.size == 0 or kicks.size == 0:
        return 0
    near = np.abs(kicks[None, :] - beats[:, None]).min(axis=1) < tolerance_s
    counts = [int(near[p::BEATS_PER_BAR].sum()) for p in range(BEATS_PER_BAR)]
    return int(np.argmax(counts))
