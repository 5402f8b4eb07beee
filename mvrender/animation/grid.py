"""The song's meter as the camera, the director and the light cues count it: beats and bar starts.

Built from the MIDI file's tempo map and time signatures (``SongGrid.from_midi``), or guessed from the
onsets when there is no usable meter (``from_events``). Everything downstream counts bars and beats
through it; nothing else knows about ticks or tempo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SongGrid:
    """Beats and bar starts of the song, seconds. Positions extrapolate past both ends."""

    beats: np.ndarray       # (B,) float64, sorted
    downbeats: np.ndarray   # (D,) float64, sorted, a subset of the beats

    @classmethod
    def from_midi(cls, midi) -> "SongGrid":
        beats = np.asarray(midi.beats, dtype=np.float64)
        downbeats = np.asarray(midi.downbeats, dtype=np.float64)
        if len(beats) < 2 or len(downbeats) < 2:
            return cls.regular(0.5, 4)
        return cls(beats, downbeats)

    @classmethod
    def regular(cls, beat_s: float, per_bar: int, start: float = 0.0, bars: int = 512) -> "SongGrid":
        beats = start + beat_s * np.arange(bars * per_bar + 1, dtype=np.float64)
        return cls(beats, beats[::per_bar].copy())

    @classmethod
    def from_events(cls, times: np.ndarray) -> "SongGrid":
        """A 4/4 grid guessed from onsets (used when no MIDI meter is given): the most common
        inter-onset interval, doubled or halved into 0.35–0.8 s, is the beat; the first onset is bar 1."""
        t = np.unique(np.round(np.asarray(times, dtype=np.float64), 2))
        if len(t) < 4:
            return cls.regular(0.5, 4)
        ioi = np.diff(t)
        ioi = ioi[(ioi > 0.06) & (ioi < 2.0)]
        if not len(ioi):
            return cls.regular(0.5, 4, float(t[0]))
        hist, edges = np.histogram(ioi, bins=np.arange(0.06, 2.0, 0.01))
        beat = float(edges[np.argmax(hist)] + 0.005)
        while beat < 0.35:
            beat *= 2
        while beat > 0.8:
            beat /= 2
        start = float(t[0]) % (4 * beat)
        return cls.regular(beat, 4, start - 4 * beat if start > 0 else 0.0)

    def _pos(self, marks: np.ndarray, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        idx = np.arange(len(marks), dtype=np.float64)
        pos = np.interp(t, marks, idx)
        first, last = marks[1] - marks[0], marks[-1] - marks[-2]
        pos = np.where(t < marks[0], (t - marks[0]) / first, pos)
        return np.where(t > marks[-1], len(marks) - 1 + (t - marks[-1]) / last, pos)

    def bar_position(self, t) -> np.ndarray:
        """Fractional 0-based bar index at ``t`` seconds."""
        return self._pos(self.downbeats, t)

    def beat_position(self, t) -> np.ndarray:
        return self._pos(self.beats, t)

    def _time(self, marks: np.ndarray, pos) -> np.ndarray:
        pos = np.asarray(pos, dtype=np.float64)
        idx = np.arange(len(marks), dtype=np.float64)
        out = np.interp(pos, idx, marks)
        out = np.where(pos < 0, marks[0] + pos * (marks[1] - marks[0]), out)
        return np.where(pos > len(marks) - 1,
                        marks[-1] + (pos - len(marks) + 1) * (marks[-1] - marks[-2]), out)

    def time_of(self, bar: float, beat: float = 1.0) -> float:
        """Seconds at 1-based ``bar`` (may be fractional) and 1-based ``beat`` within it."""
        bar_start = float(self._time(self.downbeats, bar - 1.0))
        return float(self._time(self.beats, self.beat_position(bar_start) + (beat - 1.0)))

    def bar_length(self, t: float) -> float:
        b = float(self.bar_position(t))
        return float(self._time(self.downbeats, math.floor(b) + 1)
                     - self._time(self.downbeats, math.floor(b)))

    def beat_length(self, t: float) -> float:
        b = float(self.beat_position(t))
        return float(self._time(self.beats, math.floor(b) + 1) - self._time(self.beats, math.floor(b)))

    def bar_beat(self, t: float) -> tuple[int, float]:
        """(1-based bar, 1-based beat) at ``t``."""
        bar0 = math.floor(float(self.bar_position(t)) + 1e-6)
        start = float(self._time(self.downbeats, bar0))
        return bar0 + 1, float(self.beat_position(t) - self.beat_position(start)) + 1.0
