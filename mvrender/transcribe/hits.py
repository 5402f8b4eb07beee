"""Hits from the onset network's activations: the peaks of each class's activation above its pick level,
one hi-hat stroke per moment, the toms told apart by pitch, and each hit's loudness as a MIDI velocity.

    hits = pick_hits(act, thresholds)      # (N, 3) rows (frame, class index, activation), sorted by frame
    notes(hits, raw), velocities(hits, raw)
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
    """Frames where activation ``a`` (T,) is a local maximum over ±PEAK_FRAMES at or above ``level``, at
    most one in MIN_GAP frames (the larger wins; the earlier on a tie)."""
    is_max = a >= ndimage.maximum_filter1d(a, size=2 * PEAK_FRAMES + 1, mode="constant")
    keep: list[int] = []
    for k in np.flatnonzero(is_max & (a >= level)):
        if keep and k - keep[-1] < MIN_GAP:
            if a[k] > a[keep[-1]]:
                keep[-1] = int(k)
            continue
        keep.append(int(k))
    return np.asarray(keep, dtype=int)


def _refined(a: np.ndarray, f: int) -> float:
    """The peak's frame to a fraction, by a parabola through it and its neighbours."""
    if 0 < f < a.size - 1:
        before, at, after = (float(v) for v in a[f - 1: f + 2])
        den = before - 2 * at + after
        if den < 0:
            return f + float(np.clip(0.5 * (before - after) / den, -0.5, 0.5))
    return float(f)


def pick_hits(act: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """(N, 3) float64 rows (frame, class index, activation) sorted by frame, from activations ``act``
    (T, C); two hi-hat classes within MIN_GAP frames are one stroke (the likelier kept)."""
    rows = [(_refined(act[:, c], f), c, float(act[f, c]))
            for c in range(act.shape[1]) for f in peak_frames(act[:, c], float(thresholds[c]))]
    out = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    out = out[np.argsort(out[:, 0], kind="stable")]
    fam = np.flatnonzero(np.isin(out[:, 1].astype(int), HIHAT_FAMILY))
    drop = set()
    for i, j in zip(fam[:-1], fam[1:]):
        if out[j, 0] - out[i, 0] < MIN_GAP and i not in drop:
            drop.add(j if out[i, 2] >= out[j, 2] else i)
    return np.delete(out, sorted(drop), axis=0)


def _flux(raw: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(B, N) how much each band rises over each hit: the most in FLUX_FRAMES after it less before it."""
    t = np.clip(np.round(frames).astype(int), 0, raw.shape[1] - 1)
    before = raw[:, np.clip(t + FLUX_FRAMES[0], 0, raw.shape[1] - 1)]
    after = np.max([raw[:, np.clip(t + k, 0, raw.shape[1] - 1)] for k in range(FLUX_FRAMES[1] + 1)], axis=0)
    return np.maximum(after - before, 0.0)


def notes(hits: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """(N,) GM notes of ``hits``: each class's note; the toms floor, mid or high by the centroid of
    their rise below 1/3 of the bands (raw : (B, T) band magnitudes), split at the song's tom
    centroids' thirds (one tom note when fewer than 6 toms)."""
    out = np.array([CLASSES[int(c)][1][0] for c in hits[:, 1]], dtype=int)
    toms = np.flatnonzero(hits[:, 1] == TOM)
    if toms.size >= 6:
        low = _flux(raw, hits[toms, 0])[: raw.shape[0] // 3]
        centroid = (np.arange(low.shape[0])[:, None] * low).sum(axis=0) / np.maximum(low.sum(axis=0), 1e-9)
        cuts = np.percentile(centroid, [100 / 3, 200 / 3])
        out[toms] = np.take(TOM_NOTES, np.searchsorted(cuts, centroid))
    return out


def velocities(hits: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """(N,) int MIDI velocities 1..127: 118 x sqrt(loudness / the class's loud hits' loudness in this song,
    the LOUD_PERCENTILE) (a GM sound's amplitude goes with velocity²). A hit's loudness is its bands'
    rise (raw : (B, T)) weighted by the class's mean rise over its likelier half of hits in the song,
    so that a hi-hat played with a kick is measured in the hi-hat's bands."""
    vel = np.zeros(len(hits), dtype=int)
    flux = _flux(raw, hits[:, 0]) if len(hits) else np.zeros((raw.shape[0], 0))
    for c in np.unique(hits[:, 1]).astype(int):
        sel = np.flatnonzero(hits[:, 1] == c)
        sure = sel[hits[sel, 2] >= np.median(hits[sel, 2])]
        profile = flux[:, sure].mean(axis=1)
        level = profile @ flux[:, sel] / max(float(profile @ profile), 1e-12)
        loud = float(np.percentile(level, LOUD_PERCENTILE)) or 1.0
        vel[sel] = np.clip(np.round(118 * np.sqrt(np.maximum(level, 0.0) / loud)), 1, 127)
    return vel
