"""From a MIDI file to a Performance (events + limbs + meter) and on to a Motion: the animation flow."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvrender.animation.hands import Assignment, assign_limbs
from mvrender.animation.kit import Kit
from mvrender.animation.midi import MidiRead, read_midi
from mvrender.animation.motion import Motion, Performance, compute_motion
from mvrender.animation.pose_files import pose_library
from mvrender.animation.poses import PoseLibrary


@dataclass(frozen=True)
class Reading:
    """What ``mvrender check`` reports and the render uses."""

    midi: MidiRead
    assignment: Assignment
    performance: Performance


def read_performance(midi_path: Path, kit: Kit, hands: str = "optimal", *,
                     drum_channel: int | str | tuple[int, ...] | None = None,
                     track: str | int | None = None, sequence: int | None = None) -> Reading:
    midi = read_midi(midi_path, kit.note_map, td11_overrides=kit.td11, drum_channel=drum_channel,
                     track=track, sequence=sequence)
    assignment = assign_limbs(midi.events, kit, hands)
    if assignment.dropped:
        played = [(e, limb) for e, limb in zip(midi.events, assignment.limbs) if limb is not None]
        events = tuple(e for e, _ in played)
        limbs = tuple(limb for _, limb in played)
    else:  # every event is played
        events, limbs = midi.events, assignment.limbs
    beats, strength = beat_track(midi, events, limbs)
    duration = max(midi.duration_s, events[-1].time_s + 0.5 if events else 0.0)
    perf = Performance(events=events, limbs=limbs, beats=beats, beat_strength=strength,
                       hihat_pedal=midi.hihat_pedal, duration_s=duration)
    return Reading(midi=midi, assignment=assignment, performance=perf)


def beat_track(midi: MidiRead, events, limbs) -> tuple[np.ndarray, np.ndarray]:
    """Beats to nod on and their strengths: the tempo map and meter, downbeats strongest; the paper's
    fallback (left-hand SNARE) when the file has no usable meter. Beats with nothing played near them
    get no nod."""
    times = np.array([e.time_s for e in events])
    if midi.meter_known and len(midi.beats):
        beats = np.asarray(midi.beats, dtype=np.float64)
        strength = np.full(len(beats), 0.55)
        if len(midi.downbeats):
            strength[_nearest_gap(beats, np.asarray(midi.downbeats, dtype=np.float64)) < 1e-3] = 1.0
    else:
        beats = np.array([e.time_s for e, limb in zip(events, limbs) if e.type == "SNARE" and limb == "L"])
        strength = np.full(len(beats), 0.8)
    if len(times) and len(beats):
        strength = np.where(_nearest_gap(beats, times) < 0.25, strength, 0.0)
    elif len(beats):
        strength = np.zeros(len(beats))
    return beats, strength


def _nearest_gap(t: np.ndarray, others: np.ndarray) -> np.ndarray:
    """For each time t (N,), the distance (N,) to the nearest of ``others`` (M,) s, M >= 1."""
    others = np.sort(others)
    k = np.searchsorted(others, t)
    after = others[np.minimum(k, len(others) - 1)]
    before = others[np.maximum(k - 1, 0)]
    return np.minimum(np.abs(t - after), np.abs(t - before))


def frame_times(duration_s: float, fps: float) -> np.ndarray:
    n = max(1, int(np.ceil(duration_s * fps - 1e-9)))
    return np.arange(n, dtype=np.float64) / fps


def animate(reading: Reading, kit: Kit, times: np.ndarray, library: PoseLibrary | None = None) -> Motion:
    lib = library or pose_library(kit)
    return compute_motion(reading.performance, kit, lib, times)


@dataclass(frozen=True)
class MotionSource:
    """The Motion of one performance at any times (T,) seconds: what a frame renderer samples its
    motion-blur sub-frames from. Plain data, so it pickles into render workers."""

    performance: Performance
    kit: Kit
    library: PoseLibrary

    def __call__(self, times: np.ndarray) -> Motion:
        return compute_motion(self.performance, self.kit, self.library, np.asarray(times, dtype=np.float64))
