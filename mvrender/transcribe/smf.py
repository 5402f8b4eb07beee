"""The transcription as a Standard MIDI File: a type-0 file, the drums on channel 10, a tempo change
at every beat (so the beats are quarter notes), 4/4 with a pickup bar before the first downbeat, and a
text event naming the audio it came from (what a render's cache compares).

    write_drums(path, times_s, notes, velocities, beats, phase, source="…")
    read_source(path) -> str | None
"""

from __future__ import annotations

from pathlib import Path

import mido
import numpy as np

from mvrender.fsio import atomic_path

PPQ = 480
NOTE_S = 0.05             # every hit is a 50 ms note
SOURCE_PREFIX = "mvrender transcription: "


def beat_grid(beats: np.ndarray, duration_s: float) -> np.ndarray:
    """(G,) the quarter-note times of the file, from 0: lead-in beats at the first beat's tempo (at least
    one when the first beat is after 0), the beats, and beats at the last tempo past ``duration_s``."""
    b = np.asarray(beats, dtype=np.float64)
    b = b[b > 0.0]
    if b.size < 2:
        b = np.arange(0.5, max(duration_s, 1.0) + 1.0, 0.5)
    period = float(np.median(np.diff(b)))
    k = max(1, int(round(b[0] / period)))
    lead = np.linspace(0.0, b[0], k + 1)[:-1]
    n_tail = int(np.ceil(max(duration_s + NOTE_S - b[-1], 0.0) / (b[-1] - b[-2]))) + 1
    tail = b[-1] + (b[-1] - b[-2]) * np.arange(1, n_tail + 1)
    return np.concatenate([lead, b, tail])


def write_drums(path: Path, times_s: np.ndarray, notes: np.ndarray, velocities: np.ndarray,
                beats: np.ndarray, phase: int, duration_s: float, source: str) -> Path:
    """Write the drum part atomically: hits at ``times_s`` (N,) seconds with GM ``notes`` and
    ``velocities`` (N,) int; ``beats`` (B,) seconds, all > 0; ``beats[phase::4]`` the downbeats."""
    grid = beat_grid(beats, duration_s)
    beats = np.asarray(beats, dtype=np.float64)
    n_lead = int(np.searchsorted(grid, beats[0] - 1e-9)) if beats.size >= 2 and beats[0] > 0 else 0
    pickup = (n_lead + (phase % 4)) % 4      # beats before the first downbeat
    events: list[tuple[int, int, mido.Message | mido.MetaMessage]] = []   # (tick, order, message)
    events.append((0, 0, mido.MetaMessage("text", text=SOURCE_PREFIX + source)))
    if pickup:
        events.append((0, 0, mido.MetaMessage("time_signature", numerator=pickup, denominator=4)))
    events.append((pickup * PPQ, 0, mido.MetaMessage("time_signature", numerator=4, denominator=4)))
    for i, (a, b) in enumerate(zip(grid[:-1], grid[1:])):
        events.append((i * PPQ, 0, mido.MetaMessage("set_tempo", tempo=int(round((b - a) * 1e6)))))

    def tick(t):
        return np.round(np.interp(t, grid, np.arange(grid.size) * PPQ)).astype(int)

    on, off = tick(np.asarray(times_s)), tick(np.asarray(times_s) + NOTE_S)
    for a, b, n, v in zip(on, off, notes, velocities):
        events.append((int(a), 2, mido.Message("note_on", channel=9, note=int(n), velocity=int(v))))
        events.append((int(max(b, a + 1)), 1, mido.Message("note_off", channel=9, note=int(n), velocity=0)))
    events.sort(key=lambda e: (e[0], e[1]))
    track, last = mido.MidiTrack(), 0
    for t, _, msg in events:
        track.append(msg.copy(time=t - last))
        last = t
    mid = mido.MidiFile(type=0, ticks_per_beat=PPQ)
    mid.tracks.append(track)
    with atomic_path(Path(path)) as tmp:
        mid.save(tmp)
    return Path(path)


def read_source(path: Path) -> str | None:
    """The source text a transcription was written with, or None (not one, or unreadable)."""
    try:
        mid = mido.MidiFile(path)
    except (OSError, EOFError, ValueError, IndexError, KeyError):
        return None
    for msg in mid.tracks[0] if mid.tracks else ():
        if msg.type == "text" and msg.text.startswith(SOURCE_PREFIX):
            return msg.text[len(SOURCE_PREFIX):]
    return None
