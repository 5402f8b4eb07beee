"""Benchmark: the animation engine's cost against merely parsing the same MIDI file with mido.

Prints, for the longest corpus file, the time to compute the Motion at 60 fps (read + limb assignment +
strokes + FK + sites; the pose library is loaded from its cache and not counted) divided by the time
mido takes to parse the file, measured side by side in one run (alternating, best of 7 each). Target: <= 2x.
Then the same work stage by stage (each timed on its own, best of N), to show where the time goes.
Last, as processes, the way a user runs them: ``mvrender motion SONG --fps 60 -o m.npz`` (imports, the
Motion, the .npz written) against a Python process that imports mido and parses SONG, on a 25-minute
performance (the longest corpus file played four times over), alternating, best of 5 each. Target: <= 3x.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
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
    processes(path)
    return 0


def processes(path: Path, repeats: int = 4, rounds: int = 5) -> None:
    """Whole processes: ``mvrender motion`` against mido's parse, on ``path`` played ``repeats`` times."""
    with tempfile.TemporaryDirectory() as d:
        long = Path(d) / "long.mid"
        _repeat(path, repeats, long)
        out = Path(d) / "m.npz"
        mido_cmd = [sys.executable, "-c", "import sys, mido; mido.MidiFile(sys.argv[1])", str(long)]
        ours = [sys.executable, "-m", "mvrender", "motion", str(long), "--fps", "60", "-o", str(out)]

        def run(cmd):
            return lambda: subprocess.run(cmd, check=True, capture_output=True)

        t_mido, t_ours = interleaved(run(mido_cmd), run(ours), rounds)
        length = mido.MidiFile(long).length
        print(f"as processes, {length / 60:.1f} min at 60 fps: mido {t_mido:.2f} s   mvrender motion "
              f"{t_ours:.2f} s   ratio {t_ours / t_mido:.2f}x (target <= 3x); the .npz is "
              f"{out.stat().st_size / 1e6:.0f} MB")


def _repeat(path: Path, times: int, dst: Path) -> None:
    """A type-1 file whose tracks are ``path``'s played ``times`` times in a row."""
    src = mido.MidiFile(path)
    out = mido.MidiFile(type=1, ticks_per_beat=src.ticks_per_beat)
    for track in src.tracks:
        body = [m for m in track if not (m.is_meta and m.type == "end_of_track")]
        end = next((m.time for m in track if m.is_meta and m.type == "end_of_track"), 0)
        new = mido.MidiTrack()
        for k in range(times):
            for i, m in enumerate(body):
                gap = m.time + (end if k and i == 0 else 0)
                new.append(m.copy(time=gap))
        new.append(mido.MetaMessage("end_of_track", time=end))
        out.tracks.append(new)
    out.save(dst)


def _duration(p: Path) -> float:
    try:
        return mido.MidiFile(p).length
    except Exception:
        return 0.0


if __name__ == "__main__":
    raise SystemExit(main())
