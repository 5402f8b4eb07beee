"""What the transcriber listens for: one row per drum sound it separates (an NMF component), the GM note
it writes, the project's synthesiser voice whose spectrum starts its template, and its pick threshold.

Thresholds are fractions of the component's loud hits (the 95th percentile of its peaks); they were
chosen on the files named in tests/transcribe/groove.py ``TUNED_ON``, and are measured on the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class Piece:
    """name: the component; note: the GM note written (hi-hat: closed, open or pedal by its decay);
    voice: the synthesiser voice (video.synth.VOICES) that starts the template; threshold: a hit's
    activation peak must reach threshold x the component's loud level, and floor x the song's loud level
    (all bands); group: pieces whose sounds overlap: a hit of this piece must rise by at least share x the
    largest rise of its group at that moment (a snare hit's leak into a tom is no tom hit); beat_weight:
    how much its hits count when the beats are tracked."""

    name: str
    note: int
    voice: str
    threshold: float
    floor: float
    group: str
    share: float
    beat_weight: float = 0.2


PIECES: tuple[Piece, ...] = (
    Piece("kick", 36, "BASS", 0.25, 0.01, "drums", 0.0, 1.0),
    Piece("snare", 38, "SNARE", 0.16, 0.02, "drums", 0.5, 1.0),
    Piece("hihat", 42, "HIHATCLOSED", 0.1, 0.01, "metal", 0.3),
    Piece("hihat_open", 46, "HIHATOPEN", 0.1, 0.01, "metal", 0.3),
    Piece("tom_high", 50, "HIGHTOM", 0.5, 0.3, "drums", 0.8),
    Piece("tom_mid", 47, "MIDTOM", 0.5, 0.3, "drums", 0.8),
    Piece("tom_floor", 43, "FLOORTOM", 0.5, 0.3, "drums", 0.8),
    # The toms are strict: looser thresholds found more of the tuning files' toms but put ten false toms
    # on each real one (on the accompaniment's notes above all).
    # One component for ride and crash: a hit that still rings after CRASH_RING_S is a crash. A crash
    # component of its own took the hi-hat's hits on the tuning files (hi-hat F 0.70 against 0.81).
    Piece("ride", 51, "RIDE", 0.4, 0.2, "metal", 0.3),
)
CRASH, CRASH_RING_S, CRASH_SUSTAIN = 49, 0.3, 0.5
GM_NAMES = {36: "kick", 38: "snare", 42: "closed hi-hat", 44: "hi-hat pedal", 46: "open hi-hat",
            50: "high tom", 47: "mid tom", 43: "floor tom", 49: "crash", 51: "ride"}
HIHAT_PEDAL = 44
TEMPLATE_S = 0.05         # a template is the mean spectrum of the first 50 ms of its voice


@lru_cache(maxsize=2)
def templates(sample_rate: int) -> np.ndarray:
    """(n_bands, len(PIECES)) float32, each column summing to 1: the band spectrum of each piece's
    synthesiser voice (one hit at velocity 0.8) over its first TEMPLATE_S seconds."""
    from mvrender.transcribe.spectrum import HOP, BandSpectrogram
    from mvrender.video.synth import synthesize

    cols = []
    n = int(round(TEMPLATE_S * sample_rate / HOP))
    for p in PIECES:
        hit = synthesize([0.1], [p.voice], [0.8], 0.6, sample_rate).mean(axis=1)
        bands = BandSpectrogram.of(hit, sample_rate, harmonic=False)
        k = int(bands.frame(0.1))
        col = bands.v[:, k: k + n].mean(axis=1)
        cols.append(col / col.sum())
    return np.stack(cols, axis=1).astype(np.float32)
