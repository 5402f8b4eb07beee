"""Hits from the NMF activations: peaks of each component's activation that rise out of what came
before, their loudness as a MIDI velocity, and the hi-hat's open / closed / pedal from its sound.

    hits = pick_hits(h, song_level)  # (frame, piece index, activation peak) rows, sorted by frame
    notes(hits, raw, frame_s), velocities(hits)
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from mvrender.transcribe.pieces import CRASH, CRASH_RING_S, CRASH_SUSTAIN, HIHAT_PEDAL, PIECES

PEAK_FRAMES = 3           # a peak is the largest activation within ±30 ms
RISE = 1.6                # ... and at least RISE x the mean of the 100 ms before it
PAST_FRAMES = 10
LOUD_PERCENTILE = 95
OPEN_RING_S, OPEN_SUSTAIN = 0.15, 1 / 3
MIN_GAP = 4               # one hit per piece in 40 ms (frames)


def _rise(a: np.ndarray) -> np.ndarray:
    """(T,) how far activation ``a`` stands above its mean over the PAST_FRAMES frames that end
    PEAK_FRAMES before each frame (before the hit's own rise)."""
    c = np.concatenate([[0.0], np.cumsum(a, dtype=np.float64)])
    end = np.clip(np.arange(a.size) - PEAK_FRAMES, 0, a.size)
    start = np.clip(end - PAST_FRAMES, 0, a.size)
    return a - (c[end] - c[start]) / np.maximum(end - start, 1)


def _peaks(a: np.ndarray, rise: np.ndarray, level: float) -> np.ndarray:
    """Frames where activation ``a`` (T,) peaks: a local maximum over ±PEAK_FRAMES, above ``level`` and
    RISE x its own past mean; one per MIN_GAP_S."""
    is_max = a >= ndimage.maximum_filter1d(a, size=2 * PEAK_FRAMES + 1, mode="constant")
    past = a - rise
    idx = np.flatnonzero(is_max & (a > level) & (a > RISE * past) & (a > 0))
    keep, last = [], -10**9
    for k in idx:
        if k - last >= MIN_GAP:
            keep.append(k)
            last = k
    return np.asarray(keep, dtype=int)


def _onset_frame(a: np.ndarray, peak: int) -> float:
    """The frame (fractional) where the rise into ``peak`` is steepest: the hit's start, about
    half a window before the peak of the activation."""
    lo = max(1, peak - PEAK_FRAMES - 1)
    if peak < lo:        # a hit in the very first frame
        return float(peak)
    d = np.diff(a[lo - 1: peak + 1])
    return float(lo + int(np.argmax(d))) - 0.5


def loud_levels(h: np.ndarray) -> np.ndarray:
    """(K,) each component's loud level: the LOUD_PERCENTILE of its activation's peaks (local maxima
    over ±PEAK_FRAMES above 1% of its maximum), at least 1e-12. Peaks, not frames: a busy stretch (a
    roll, a fill) does not raise the level the song's other hits are measured against."""
    out = []
    for a in h:
        top = float(a.max()) if a.size else 0.0
        pk = a[(a >= ndimage.maximum_filter1d(a, size=2 * PEAK_FRAMES + 1)) & (a > 0.01 * top)]
        out.append(max(float(np.percentile(pk, LOUD_PERCENTILE)) if pk.size else 0.0, 1e-12))
    return np.array(out)


def pick_hits(h: np.ndarray, song_level: float) -> np.ndarray:
    """(N, 3) float64 rows (frame, piece index, activation peak), sorted by frame (fractional: the hit's
    start), from activations h (K, T); ``song_level`` the song's loud frame magnitude (all bands)."""
    rises = np.stack([_rise(a) for a in h]) if len(h) else np.zeros_like(h)
    louds = loud_levels(h)
    rel = rises / louds[:, None]          # each piece's rise in units of its own loud hits
    best = {}
    for g in {p.group for p in PIECES}:
        members = [k for k, p in enumerate(PIECES) if p.group == g]
        best[g] = ndimage.maximum_filter1d(rel[members].max(axis=0), size=2 * PEAK_FRAMES + 1)
    rows = []
    for k, piece in enumerate(PIECES):
        a = h[k]
        if a.size < 3 or not np.any(a > 0):
            continue
        level = max(piece.threshold * louds[k], piece.floor * song_level)
        for f in _peaks(a, rises[k], level):
            if rel[k, f] >= piece.share * best[piece.group][f]:
                rows.append((_onset_frame(a, f), k, float(a[f])))
    out = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    return out[np.argsort(out[:, 0], kind="stable")]


def merge_family(hits: np.ndarray, members: set[int], louds: np.ndarray) -> np.ndarray:
    """``hits`` without the weaker of two hits of one family (piece indices ``members``, e.g. closed and
    open hi-hat) less than MIN_GAP frames apart: one stick hits one hi-hat once. Strength is the peak in
    units of the piece's loud level ``louds`` (K,)."""
    fam = np.flatnonzero(np.isin(hits[:, 1].astype(int), list(members)))
    drop = set()
    for i, j in zip(fam[:-1], fam[1:]):
        if hits[j, 0] - hits[i, 0] < MIN_GAP and i not in drop:
            si, sj = (hits[x, 2] / louds[int(hits[x, 1])] for x in (i, j))
            drop.add(j if si >= sj else i)
    return np.delete(hits, sorted(drop), axis=0)


def velocities(hits: np.ndarray) -> np.ndarray:
    """(N,) int MIDI velocities 1..127 of ``hits`` rows (frame, piece, peak): 118 x sqrt(peak / loud),
    loud the piece's 95th-percentile peak in this song (a GM sound's amplitude goes with velocity²)."""
    vel = np.zeros(len(hits), dtype=int)
    for k in np.unique(hits[:, 1]).astype(int):
        sel = hits[:, 1] == k
        loud = float(np.percentile(hits[sel, 2], 95)) or 1.0
        vel[sel] = np.clip(np.round(118 * np.sqrt(hits[sel, 2] / loud)), 1, 127)
    return vel


def _top(raw: np.ndarray) -> np.ndarray:
    return raw[3 * raw.shape[0] // 4:].sum(axis=0)


def _at(raw: np.ndarray, frames: np.ndarray, offset: int = 0) -> np.ndarray:
    return np.clip(np.round(frames).astype(int) + offset, 0, raw.shape[1] - 1)


def notes(hits: np.ndarray, raw: np.ndarray, frame_s: float) -> np.ndarray:
    """(N,) GM notes of ``hits``: each piece's note, but a ride hit whose top bands (raw : (B, T) band
    magnitudes; the top quarter) still hold CRASH_SUSTAIN of its level CRASH_RING_S later is a crash,
    an open hi-hat hit whose top bands keep less than OPEN_SUSTAIN of its level OPEN_RING_S later is a
    closed one, and a closed hi-hat hit both soft and dark (centroid and level in the lowest fifth of the
    song's closed hats, 10 or more of them) is the pedal."""
    out = np.array([PIECES[int(k)].note for k in hits[:, 1]], dtype=int)
    if not len(hits):
        return out
    top = _top(raw)
    f = _at(raw, hits[:, 0] + 0.5)
    level = np.maximum(top[f], top[_at(raw, f, 1)])
    ride = np.flatnonzero(out == [p.note for p in PIECES if p.name == "ride"][0])
    later = _at(raw, f[ride], int(round(CRASH_RING_S / frame_s)))
    out[ride[top[later] > CRASH_SUSTAIN * level[ride]]] = CRASH
    closed = [p.note for p in PIECES if p.name == "hihat"][0]
    opened = np.flatnonzero(out == [p.note for p in PIECES if p.name == "hihat_open"][0])
    later = _at(raw, f[opened], int(round(OPEN_RING_S / frame_s)))
    out[opened[top[later] < OPEN_SUSTAIN * level[opened]]] = closed
    hats = np.flatnonzero(out == closed)
    if hats.size >= 10:
        spec = raw[:, f[hats]]
        centroid = (np.arange(raw.shape[0])[:, None] * spec).sum(axis=0) / np.maximum(spec.sum(axis=0), 1e-9)
        low = (centroid < np.percentile(centroid, 20)) & (level[hats] < np.percentile(level[hats], 20))
        out[hats[low]] = HIHAT_PEDAL
    return out
