"""Benchmark limb assignment on a long synthetic rock song: run time and quality per method.

    .venv/bin/python bench/hands.py [--events 20000] [--kit rock] [--seed 1]

Quality is measured with the optimal method's own cost (``hands.score``) and two plain counts:
"too fast" (consecutive notes of one hand closer than REQ(a, b), i.e. faster than the type's
minTimeGap or than V_MAX between drums) and "crossed" (steps where the left hand's last hit point
is more than CROSS_MARGIN to the right of the right hand's). Also prints the optimal method's time
for n/4 and n events (it should scale linearly).
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mvrender.animation import hands as H  # noqa: E402
from mvrender.animation.events import DrumEvent  # noqa: E402
from mvrender.animation.kit import load_kit  # noqa: E402

NOTE = {"BASS": 36, "SNARE": 38, "HIHATCLOSED": 42, "HIHATOPEN": 46, "HIHATPEDAL": 44, "RIDE": 51,
        "CRASH": 49, "CRASH2": 57, "HIGHTOM": 50, "MIDTOM": 47, "FLOORTOM": 43, "RIDEBELL": 53}


def song(n: int, seed: int = 1) -> list[DrumEvent]:
    """Bars of grooves (hi-hat 8ths/16ths, ride), fills and crashes, at 80-180 bpm, until n events."""
    rng = random.Random(seed)
    out: list[DrumEvent] = []
    t = 0.0

    def hit(time_s, typ, vel=0.8):
        out.append(DrumEvent(round(time_s, 6), typ, max(0.05, min(1.0, vel + rng.uniform(-0.1, 0.1))),
                             NOTE[typ]))

    while len(out) < n:
        bpm = rng.choice([80, 90, 100, 120, 140, 160, 180])
        beat = 60.0 / bpm
        kind = rng.choice(["hh8", "hh8", "hh16", "ride", "hhoride", "fill", "fill"])
        bar_start = t
        if kind in ("hh8", "hh16", "ride"):
            sub = 4 if kind == "hh16" else 2
            top = "RIDE" if kind == "ride" else "HIHATCLOSED"
            for i in range(4 * sub):
                tt = bar_start + i * beat / sub
                hit(tt, top, 0.7)
                if i % sub == 0 and (i // sub) in (0, 2):
                    hit(tt, "BASS")
                if i % sub == 0 and (i // sub) in (1, 3):
                    hit(tt, "SNARE", 0.95)
                if kind == "ride" and i % (2 * sub) == sub:
                    hit(tt, "HIHATPEDAL", 0.5)
        elif kind == "hhoride":
            for i in range(16):
                tt = bar_start + i * beat / 4
                hit(tt, "HIHATOPEN" if i % 2 == 0 else "RIDE", 0.7)
                if i % 4 == 0:
                    hit(tt, "BASS")
        else:  # a 16th-note fill down the toms, then a crash with the kick
            toms = ["SNARE", "HIGHTOM", "MIDTOM", "FLOORTOM"]
            for i in range(16):
                hit(bar_start + i * beat / 4, toms[min(3, i // 4)], 0.85)
            hit(bar_start + 4 * beat, "CRASH", 1.0)
            hit(bar_start + 4 * beat, "BASS", 1.0)
            t = bar_start + 4 * beat + beat  # the crash's beat
            continue
        t = bar_start + 4 * beat
    out.sort(key=lambda e: (e.time_s, e.note))
    return out[:n]


def quality(events, kit, limbs) -> tuple[float, int, int]:
    tb = H._hand_tables(kit)
    K = tb.dist.shape[0] - 1
    last = [(K, -math.inf), (K, -math.inf)]
    too_fast = crossed = 0
    seq = sorted(((e.time_s, i) for i, e in enumerate(events) if limbs[i] in ("L", "R")))
    group_t = None
    for t, i in seq:
        x = H.HAND_NAMES.index(limbs[i])
        b = tb.index[kit.resolve(events[i].type)]
        a, ta = last[x]
        if t - ta < tb.min_time[a, b] - 1e-9:
            too_fast += 1
        last[x] = (b, t)
        if group_t is None or t - group_t > H.SIMULTANEOUS_S:
            group_t = t
            crossed += tb.cross[last[0][0], last[1][0]] > 0
    return H.score(events, kit, limbs), too_fast, crossed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=int, default=20000)
    ap.add_argument("--kit", default="rock")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    kit = load_kit(args.kit)
    events = song(args.events, args.seed)
    span = events[-1].time_s if events else 0.0
    print(f"{len(events)} events, {span / 60:.1f} min, kit {kit.name}")
    print(f"{'method':9s} {'time s':>8s} {'cost':>10s} {'too fast':>9s} {'crossed':>8s} {'dropped':>8s}")
    for method in H.METHODS:
        t0 = time.perf_counter()
        a = H.assign_limbs(events, kit, method)
        dt = time.perf_counter() - t0
        cost, fast, crossed = quality(events, kit, a.limbs)
        print(f"{method:9s} {dt:8.3f} {cost:10.1f} {fast:9d} {crossed:8d} {len(a.dropped):8d}")
    quarter = events[: len(events) // 4]
    times = []
    for evs in (quarter, events):
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            H.assign_limbs(evs, kit, "optimal")
            best = min(best, time.perf_counter() - t0)
        times.append(best)
    print(f"optimal: {len(quarter)} events {times[0]:.3f} s, {len(events)} events {times[1]:.3f} s, "
          f"ratio {times[1] / max(times[0], 1e-9):.2f} (linear: 4)")


if __name__ == "__main__":
    main()
