"""Benchmark: the animation engine's cost against merely parsing the same MIDI file with mido.

Prints, for the longest corpus file, the time to compute the Motion at 60 fps (read + limb assignment +
strokes + FK + sites; the pose library is loaded from its cache and not counted) divided by the time
mido takes to parse the file, measured side by side in one run (alternating, best of 7 each). Target: <= 2x.
Then the same work stage by stage (each timed on its own, best of N), to show where the time goes.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import mido

from mvrender.animation.hands import assign_limbs
from mvrender.animation.kit import load_kit
from mvrender.animation.midi import read_midi
from mvrender.animation.perform import animate, frame_times, read_performance
from mvrender.animation.pose_files import pose_library

CORPUS = Path(__file__).resolve().parents[1] / "tests" / "data" / "corpus"


ROUNDS = 7   # each side is timed this many times, alternating, and the best of each is kept


def best(fn, n):
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def interleaved(a, b, n):
    """Best times of ``a`` and of ``b`` over n rounds that run one after the other, so that both see the
    same machine load."""
    ta, tb = [], []
    for _ in range(n):
        ta.append(best(a, 1))
        tb.append(best(b, 1))
    return min(ta), min(tb)


def main() -> int:
    warnings.simplefilter("ignore")
    files = sorted(CORPUS.glob("*/*.mid"), key=lambda p: -_duration(p))
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else files[0]
    kit = load_kit("rock")
    lib = pose_library(kit)

    def engine():
        reading = read_performance(path, kit, "optimal")
        animate(reading, kit, frame_times(reading.performance.duration_s, 60.0), lib)

    t_mido, t_engine = interleaved(lambda: mido.MidiFile(path), engine, ROUNDS)
    reading = read_performance(path, kit, "optimal")
    n = len(frame_times(reading.performance.duration_s, 60.0))
    print(f"file: {path.name} ({reading.performance.duration_s:.1f} s,"
          f" {len(reading.performance.events)} events, {n} frames at 60 fps)")
    print(f"mido parse: {t_mido * 1000:.1f} ms   motion: {t_engine * 1000:.1f} ms"
          f"   ratio {t_engine / t_mido:.2f}x (target <= 2x)")
    times = frame_times(reading.performance.duration_s, 60.0)
    stages = [
        ("read MIDI", lambda: read_midi(path, kit.note_map, td11_overrides=kit.td11)),
        ("limb assignment", lambda: assign_limbs(reading.midi.events, kit, "optimal")),
        ("performance (both, + meter)", lambda: read_performance(path, kit, "optimal")),
        ("frames (strokes, FK, parts, sites)", lambda: animate(reading, kit, times, lib)),
    ]
    for name, fn in stages:
        print(f"  {name:36s} {best(fn, 3) * 1000:7.1f} ms")
    return 0


def _duration(p: Path) -> float:
    try:
        return mido.MidiFile(p).length
    except Exception:
        return 0.0


if __name__ == "__main__":
    raise SystemExit(main())
