"""The auto-director: a shot list that cuts between camera rigs on musical boundaries.

Cuts fall on the downbeat of every phrase (``phrase_bars``), on a crash that ends a fill, and at the
start of a fill long enough to hold its own shot; two cuts are never closer than ``min_shot_bars`` (at
least one bar). Each shot's rig is the one that best shows what is played during it: every event's hit
point is projected into each candidate rig, weighted by how rare its piece is in the song (so a tom
fill pulls towards a shot that shows the toms, while the ever-present hi-hat does not decide every
shot), and by how large the piece appears. The first rig listed opens the song; a rig never follows
itself; ties break by a seeded hash.
The result depends only on the song (events, meter) and the config: it is deterministic, and every
chunk of a render computes the same list.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from mvrender.animation.grid import SongGrid
from mvrender.animation.motion import EVENT_DTYPE
from mvrender.config import CameraConfig, DirectorConfig

CRASH_TYPES = ("CRASH", "CRASH2", "SPLASH", "CHINA")
TOM_TYPES = ("HIGHTOM", "MIDTOM", "LOWTOM", "FLOORTOM", "FLOORTOM2", "TOMRIM")
FILL_TYPES = TOM_TYPES + ("SNARE", "RIM", "SIDESTICK")
TIMEKEEPING = ("HIHATCLOSED", "HIHATOPEN", "RIDE", "RIDEBELL", "COWBELL")


# -- musical moments -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Fill:
    start_s: float
    end_s: float          # the last fill stroke
    crash_s: float | None  # the crash that ends it, if any
    toms: int


def find_fills(events: np.ndarray, grid: SongGrid) -> list[Fill]:
    """Runs of tom/snare strokes, not interrupted by time-keeping, spanning at least one beat, with a
    tom in them (or a long snare roll)."""
    times, types = events["time_s"].astype(np.float64), events["type"].astype(str)
    order = np.argsort(times, kind="stable")
    times, types = times[order], types[order]
    fills: list[Fill] = []
    run: list[int] = []

    def close(next_i: int | None) -> None:
        if len(run) < 4:
            return
        toms = sum(types[j] in TOM_TYPES for j in run)
        start, end = times[run[0]], times[run[-1]]
        if end - start < 0.9 * grid.beat_length(start) or (toms == 0 and len(run) < 8):
            return
        crash = None
        limit = end + 1.1 * grid.beat_length(end)
        for j in range(run[-1] + 1, len(times)):
            if times[j] > limit:
                break
            if types[j] in CRASH_TYPES:
                crash = float(times[j])
                break
        fills.append(Fill(float(start), float(end), crash, int(toms)))

    for i, (t, ty) in enumerate(zip(times, types)):
        if ty in TIMEKEEPING or ty in CRASH_TYPES:
            close(i)
            run = []
        elif ty in FILL_TYPES:
            if run and t - times[run[-1]] > 1.01 * grid.beat_length(times[run[-1]]):
                close(i)
                run = []
            run.append(i)
    close(None)
    return fills


# -- shots ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Shot:
    start_s: float
    end_s: float           # inf for the last shot
    rig: str
    reason: str            # "start", "phrase", "crash after fill", "fill" (joined with ", ")


def plan_shots(events: np.ndarray, grid: SongGrid, kit, framing, end_s: float | None = None) -> list[Shot]:
    """The auto-director's shot list for the whole song (deterministic). ``framing``: the rigs placed
    for this song and frame shape (camera.Framing; its ``cam`` is the camera config)."""
    cam: CameraConfig = framing.cam
    d: DirectorConfig = cam.director
    times = events["time_s"].astype(np.float64) if len(events) else np.zeros(0)
    last = float(times.max()) if len(times) else 0.0
    end_s = float(end_s) if end_s is not None else last + grid.bar_length(last)
    cands: dict[float, tuple[int, set[str]]] = {}

    def add(t: float, prio: int, why: str) -> None:
        t = float(t)
        near = next((k for k in cands if abs(k - t) < 0.0625 * grid.beat_length(t)), None)  # a 16th of a beat
        if near is None:
            cands[t] = (prio, {why})
        else:
            p, whys = cands.pop(near)
            cands[min(near, t)] = (max(p, prio), whys | {why})

    for i, t in enumerate(grid.downbeats):
        if 0 < t <= last and i % d.phrase_bars == 0:
            add(t, 2, "phrase")
    for f in find_fills(events, grid):
        if d.crash_after_fill and f.crash_s is not None:
            add(f.crash_s, 3, "crash after fill")
        if d.fill_cut:
            beat = grid.time_of(1.0, 1.0 + round(float(grid.beat_position(f.start_s))))  # nearest beat
            add(beat, 1, "fill")
    cuts: list[tuple[float, str]] = []
    for t, (prio, whys) in sorted(cands.items(), key=lambda kv: (-kv[1][0], kv[0])):
        gap = d.min_shot_bars * grid.bar_length(t) - 1e-6
        if t < gap or end_s - t < grid.bar_length(t) - 1e-6:
            continue
        if all(abs(t - c) >= gap for c, _ in cuts):
            cuts.append((t, ", ".join(sorted(whys, key=["phrase", "crash after fill", "fill"].index))))
    cuts.sort()
    bounds = [(0.0, "start")] + cuts
    weight = _rarity(events)
    shots: list[Shot] = []
    for k, (t0, why) in enumerate(bounds):
        t1 = bounds[k + 1][0] if k + 1 < len(bounds) else math.inf
        sel = (times >= t0) & (times < t1)
        prev = [s.rig for s in shots[-2:]]
        rig = _choose(events[sel], weight, kit, framing, t0, min(t1, end_s), prev, k)
        shots.append(Shot(float(t0), float(t1), rig, why))
    return shots


def shot_at(shots: list[Shot], t: float) -> Shot:
    starts = [s.start_s for s in shots]
    return shots[max(0, int(np.searchsorted(starts, t, side="right")) - 1)]


def _rarity(events: np.ndarray) -> dict[str, float]:
    types, counts = np.unique(events["type"].astype(str), return_counts=True) if len(events) else ([], [])
    return {str(t): 1.0 / math.sqrt(c) for t, c in zip(types, counts)}


def _choose(seg: np.ndarray, weight: dict[str, float], kit, framing, t0: float, t1: float, prev: list[str],
            index: int) -> str:
    cam = framing.cam
    rigs = list(cam.director.rigs)
    if len(rigs) == 1 or index == 0:  # the first rig listed opens the song
        return rigs[0]
    if not len(seg):  # nothing played: the widest view of the kit
        seg = np.array([(t0, t, "", 1.0) for t in kit.events], dtype=EVENT_DTYPE)
    # what is played, by event type: the sum of its strokes' weights (rarity × velocity)
    played: dict[str, float] = {}
    for ty, v in zip(seg["type"].astype(str), seg["velocity"]):
        if ty in kit.events:
            played[ty] = played.get(ty, 0.0) + weight.get(ty, 1.0) * (0.5 + 0.5 * float(v))
    total = max(sum(played.values()), 1e-9)
    points = {t: kit.hit_point(t) for t in played}
    sizes = {t: kit.pieces[kit.events[t].piece].diameter or 0.3 for t in played}
    best, best_score = rigs[0], -math.inf
    mid = [t0 + f * (t1 - t0) for f in (0.1, 0.5, 0.9)]
    for rig in rigs:
        if prev and rig == prev[-1]:
            continue
        score = 0.0
        for tm in mid:
            o, g, up, fov = framing.pose(rig, tm, since=t0)
            score += sum(w * _visibility(points[t], sizes[t], o, g, up, fov, framing.aspect)
                         for t, w in played.items())
        score /= total * len(mid)
        if len(prev) > 1 and rig == prev[-2]:
            score *= 0.85
        h = hashlib.sha256(f"{cam.director.seed}:{index}:{rig}".encode()).digest()
        score += 0.04 * h[0] / 255.0
        if score > best_score:
            best, best_score = rig, score
    return best


def _visibility(p, size: float, o, g, up, fov_deg: float, aspect: float = 16 / 9) -> float:
    """0 outside the frame (8% margin), else 0.4 + 0.6 × the piece's apparent width (capped)."""
    p, o, g, up = (np.asarray(x, dtype=np.float64) for x in (p, o, g, up))
    fwd = g - o
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    upv = np.cross(right, fwd)
    q = p - o
    z = float(q @ fwd)
    if z <= 0.1:
        return 0.0
    tx = math.tan(math.radians(fov_deg) / 2)
    x, y = float(q @ right) / (z * tx), float(q @ upv) / (z * tx / aspect)
    if abs(x) > 0.92 or abs(y) > 0.92:
        return 0.0
    apparent = size / (2 * z * tx)
    return 0.4 + 0.6 * min(apparent / 0.3, 1.0)


def format_cuts(shots: list[Shot], grid: SongGrid) -> list[str]:
    lines = [f"{'#':>3}  {'time':>9}  {'bar.beat':>8}  {'length':>7}  {'rig':<14} why"]
    for i, s in enumerate(shots, 1):
        bar, beat = grid.bar_beat(s.start_s)
        m, sec = divmod(s.start_s, 60.0)
        length = f"{s.end_s - s.start_s:6.2f}s" if np.isfinite(s.end_s) else f"{'to end':>7}"
        lines.append(f"{i:>3}  {int(m):d}:{sec:06.3f}  {f'{bar}.{round(beat, 2):g}':>8}  {length}  "
                     f"{s.rig:<14} {s.reason}")
    return lines
