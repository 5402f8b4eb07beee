"""Hits from the onset network's activations: the peaks of each class's activation above its pick level,
one hi-hat stroke per moment, the toms told apart by pitch, and each hit's loudness as a MIDI velocity.

    hits = pick_hits(act, thresholds)      # (N, 3) rows (frame, class index, activation), sorted by frame
    rise = flux(raw, hits[:, 0])           # (B, N) how much each band rises over each hit
    notes(hits, rise), velocities(hits, rise)
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from mvrender.transcribe.network import CLASSES

PEAK_FRAMES, MIN_GAP = 2, 3   # a hit: the activation's maximum within ±20 ms; one per class in 30 ms
HIHAT_FAMILY = tuple(i for i, (name, _) in enumerate(CLASSES) if name.startswith("hihat"))
TOM = next(i for i, (name, _) in enumerate(CLASSES) if name == "tom")
TOM_NOTES = (43, 47, 50)      # floor, mid, high: the toms of a transcription, low to high
LOUD_PERCENTILE = 95
FLUX_FRAMES = (-2, 3)         # a hit's loudness: the rise of its bands from 20 ms before to 30 ms after


def peak_frames(a: np.ndarray, level: float) -> np.ndarray:
    """Frames where activation ``a`` (T,) is a local maximum over ±PEAK_FRAMES at or above ``level``; of
    maxima closer than MIN_GAP frames (a flat top: such maxima lie in each other's window, so they are
    equal) the first."""
    is_max = a >= ndimage.maximum_filter1d(a, size=2 * PEAK_FRAMES + 1, mode="constant")
    k = np.flatnonzero(is_max & (a >= level))
    return k[np.concatenate([[True], np.diff(k) >= MIN_GAP])] if k.size else k


def refined(a: np.ndarray, f: int) -> float:
    """Peak ``f`` of ``a`` to a fraction of an index, by a parabola through it and its neighbours."""
    if 0 < f < a.size - 1:
        before, at, after = (float(v) for v in a[f - 1: f + 2])
        den = before - 2 * at + after
        if den < 0:
            return f + float(np.clip(0.5 * (before - after) / den, -0.5, 0.5))
    return float(f)


def pick_hits(act: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """(N, 3) float64 rows (frame, class index, activation) sorted by frame, from activations ``act``
    (T, C); two hi-hat classes within MIN_GAP frames of each other are one stroke (the likelier kept,
    each later hit compared with the last one kept)."""
    rows = [(refined(act[:, c], f), c, float(act[f, c]))
            for c in range(act.shape[1]) for f in peak_frames(act[:, c], float(thresholds[c]))]
    out = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    out = out[np.argsort(out[:, 0], kind="stable")]
    keep, last = np.ones(len(out), dtype=bool), -1
    for j in np.flatnonzero(np.isin(out[:, 1].astype(int), HIHAT_FAMILY)):
        if last >= 0 and out[j, 1] != out[last, 1] and out[j, 0] - out[last, 0] < MIN_GAP:
            if out[j, 2] <= out[last, 2]:
                keep[j] = False
                continue
            keep[last] = False
        last = j
    return out[keep]


def flux(raw: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(B, N) how much each band rises over each hit: the most in FLUX_FRAMES after it less before it."""
    t = np.clip(np.round(frames).astype(int), 0, raw.shape[1] - 1)
    before = raw[:, np.clip(t + FLUX_FRAMES[0], 0, raw.shape[1] - 1)]
    after = np.max([raw[:, np.clip(t + k, 0, raw.shape[1] - 1)] for k in range(FLUX_FRAMES[1] + 1)], axis=0)
    return np.maximum(after - before, 0.0)


def notes(hits: np.ndarray, rise: np.ndarray) -> np.ndarray:
    """(N,) GM notes of ``hits``: each class's note; the toms floor, mid or high by the centroid of
    their rise (``rise`` : (B, N) their flux()) below 1/3 of the bands, split at the song's tom
    centroids' thirds (one tom note when fewer than 6 toms)."""
    out = np.array([CLASSES[int(c)][1][0] for c in hits[:, 1]], dtype=int)
    toms = np.flatnonzero(hits[:, 1] == TOM)
    if toms.size >= 6:
        low = rise[: rise.shape[0] // 3, toms]
        centroid = (np.arange(low.shape[0])[:, None] * low).sum(axis=0) / np.maximum(low.sum(axis=0), 1e-9)
        cuts = np.percentile(centroid, [100 / 3, 200 / 3])
        out[toms] = np.take(TOM_NOTES, np.searchsorted(cuts, centroid))
    return out


def velocities(hits: np.ndarray, rise: np.ndarray) -> np.ndarray:
    """(N,) int MIDI velocities 1..127: 118 x sqrt(loudness / the class's loud hits' loudness in this song,
    the LOUD_PERCENTILE) (a GM sound's amplitude goes with velocity²). A hit's loudness is its bands'
    rise (``rise`` : (B, N) their flux()) weighted by the class's mean rise over its likelier half of
    hits in the song, so that a hi-hat played with a kick is measured in the hi-hat's bands."""
    vel = np.zeros(len(hits), dtype=int)
    for c in np.unique(hits[:, 1]).astype(int):
        sel = np.flatnonzero(hits[:, 1] == c)
        sure = sel[hits[sel, 2] >= np.median(hits[sel, 2])]
        profile = rise[:, sure].mean(axis=1)
        level = profile @ rise[:, sel] / max(float(profile @ profile), 1e-12)   # rises >= 0: so is it
        loud = float(np.percentile(level, LOUD_PERCENTILE)) or 1.0
        vel[sel] = np.clip(np.round(118 * np.sqrt(level / loud)), 1, 127)
    return vel
