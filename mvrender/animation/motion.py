"""Sample the whole performance into a Motion: joint, part and site transforms for every frame.

This is the animation stage's product and the contract of ``mvrender motion`` (DESIGN.md):

    frame_times (F,) s · joint_names (J,) · joint_world (F, J, 4, 4) float32
    part_names (P,) · part_world (F, P, 4, 4) float32 · site_names (S,) · site_world (F, S, 3) float32
    events: structured (time_s, type, limb, velocity), one row per played event, sorted by time

Metres, right-handed, +Y up, the drummer faces -Z.

:func:`compute_motion` runs the stages in order: the events as arrays and the hi-hat foot's level
track, the parts the hands strike (cymbals, hi-hat top), every limb's key-frame track sampled at the
frames (the hands corrected for where their hit points have moved, and kept clear of the kit), the
head and the nod, forward kinematics, then the pedals, parts and sites (:mod:`.parts`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from mvrender.animation.clearance import clear_travel
from mvrender.animation.events import DrumEvent
from mvrender.animation.hands import SIMULTANEOUS_S
from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import Kit
from mvrender.animation.parts import (
    board_fraction,
    cymbal_swing,
    hit_points_at,
    hit_sites,
    part_world,
    pedal_level,
    pedal_parts,
    site_world,
    struck_parts,
)
from mvrender.animation.poses import PoseLibrary, reach
from mvrender.animation.secondary import beat_nod, head_follow
from mvrender.animation.strokes import (
    ARM_SCRIPT,
    LEG_SCRIPT,
    Strokes,
    build_track,
    sample_smooth,
    scalar_track,
)
from mvrender.fsio import atomic_path

EVENT_DTYPE = np.dtype([("time_s", "f8"), ("type", "U16"), ("limb", "U2"), ("velocity", "f4")])


@dataclass(frozen=True)
class Motion:
    frame_times: np.ndarray
    joint_names: np.ndarray
    joint_world: np.ndarray
    part_names: np.ndarray
    part_world: np.ndarray
    site_names: np.ndarray
    site_world: np.ndarray
    events: np.ndarray

    def site(self, name: str) -> np.ndarray:
        """(F, 3) positions of one named site."""
        return self.site_world[:, list(self.site_names).index(name)]

    def part(self, name: str) -> np.ndarray:
        return self.part_world[:, list(self.part_names).index(name)]

    def joint(self, name: str) -> np.ndarray:
        return self.joint_world[:, list(self.joint_names).index(name)]

    def save(self, path: Path) -> None:
        """Write the .npz atomically (:func:`mvrender.fsio.atomic_path`: whole, or not at all), uncompressed:
        zlib took 3.7 s of a 23-minute song's 5.2 s for a file half the size (68 MB → 33 MB)."""
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(tmp, **{f: getattr(self, f) for f in self.__dataclass_fields__})

    @classmethod
    def load(cls, path: Path) -> "Motion":
        with np.load(path, allow_pickle=False) as z:
            return cls(**{f: z[f] for f in cls.__dataclass_fields__})

    def frames(self, start: int, stop: int) -> "Motion":
        s = slice(start, stop)
        return Motion(self.frame_times[s], self.joint_names, self.joint_world[s], self.part_names,
                      self.part_world[s], self.site_names, self.site_world[s], self.events)


@dataclass(frozen=True)
class Performance:
    """What is played: events with their limbs (from MIDI + limb assignment) and the song's meter."""

    events: tuple[DrumEvent, ...]
    limbs: tuple[str, ...]
    beats: np.ndarray
    beat_strength: np.ndarray
    hihat_pedal: np.ndarray        # (K, 2) time, openness from CC4 (may be empty)
    duration_s: float


@dataclass(frozen=True)
class _Played:
    """The performance's events as arrays (N,), input order: times s, types (str array, and as a list),
    velocities 0..1, the kit piece each type strikes, the limb that plays it."""

    times: np.ndarray
    types: np.ndarray
    type_list: list[str]
    velocity: np.ndarray
    piece: np.ndarray
    limbs: np.ndarray

    @classmethod
    def of(cls, perf: Performance, kit: Kit) -> "_Played":
        types = [e.type for e in perf.events]
        return cls(np.array([e.time_s for e in perf.events]), np.array(types, dtype=str), types,
                   np.array([e.velocity01 for e in perf.events]),
                   np.array([kit.events[t].piece for t in types], dtype=str), np.array(perf.limbs))


@dataclass(frozen=True)
class _HiHat:
    """The hi-hat (if the kit has one) and its pedal: the foot's level h (0 pressed … 1 UP) as a function
    of time (``level``) and at the frames (``frames`` (T,)); ``frac``: :func:`board_fraction`."""

    piece: str | None
    pedal: str | None
    foot: str | None
    level: Callable[[np.ndarray], np.ndarray]
    frames: np.ndarray
    frac: float

    @classmethod
    def of(cls, perf: Performance, kit: Kit, times: np.ndarray) -> "_HiHat":
        frac = board_fraction()
        piece = next((n for n, p in kit.pieces.items() if p.kind == "hihat"), None)
        pedal = kit.pedal_name_of_piece(piece) if piece else None
        foot = kit.spec.pedals[pedal].foot if pedal else None
        level = _foot_level_track(perf, kit, foot, frac)
        return cls(piece, pedal, foot, level, level(times), frac)

    def opening(self, kit: Kit, h: np.ndarray) -> np.ndarray:
        """How far (metres) the top is lifted at foot levels ``h``."""
        return pedal_level(h, self.frac) * kit.pieces[self.piece].open_gap


# The stage's matrix products are small (a few columns): a second BLAS thread only spins a core, and when
# that core is busy (render workers, another job) it slows the whole stage down (measured: 1.6x).
@threadpool_limits.wrap(limits=1, user_api="blas")
def compute_motion(perf: Performance, kit: Kit, lib: PoseLibrary, times: np.ndarray) -> Motion:
    """Sample the performance at ``times`` (T,) seconds → Motion."""
    times = np.asarray(times, dtype=np.float64)
    sk = lib.skeleton
    played, hat = _Played.of(perf, kit), _HiHat.of(perf, kit, times)
    rest_parts = kit.rest_parts()
    # parts whose state the strokes depend on: hi-hat openness first (its foot), cymbals
    swing = cymbal_swing(kit, played.times, played.velocity, played.piece)
    moving = struck_parts(rest_parts, times, swing,
                          hat.opening(kit, hat.frames) if "hihat.top" in rest_parts else None)
    sites = hit_sites(kit)      # hit points riding on the moving parts, for the contact correction

    def hit_at(event_type: str, t: np.ndarray) -> np.ndarray:
        """(N, 3) world hit points of ``event_type`` at times (N,) s (at a hit: where the hands aim)."""
        return hit_points_at(sites, rest_parts, event_type, lambda s: hat.opening(kit, hat.level(s)), swing,
                             t)
    # (J, 3, T) degrees, frame-last so every write is contiguous; float32, the precision FK works in (the
    # tracks are sampled in float64 and rounded once, here)
    angles = np.empty((len(sk.names), 3, len(times)), dtype=np.float32)
    angles[:] = lib.base[:, :, None]
    pedal_h = _limb_angles(angles, played, kit, lib, hat, hit_at, times)
    _head_and_nod(angles, played, perf, lib, times)
    joint_world = forward_kinematics(sk.parents, sk.offsets, angles.transpose(2, 0, 1), dtype=np.float32)
    moving.update(pedal_parts(kit, rest_parts, pedal_h, hat.frac, len(times)))
    part_names, parts = part_world(rest_parts, moving, sk, joint_world)
    site_names, site_at = site_world(kit, sk, joint_world, moving, sites)
    return Motion(frame_times=times, joint_names=np.array(sk.names), joint_world=joint_world,
                  part_names=np.array(part_names), part_world=parts, site_names=np.array(site_names),
                  site_world=site_at, events=event_table(perf))


def _limb_angles(angles: np.ndarray, played: _Played, kit: Kit, lib: PoseLibrary, hat: _HiHat,
                 hit_at: Callable, times: np.ndarray) -> dict[str, np.ndarray]:
    """Every limb chain's angles over the frames, written into ``angles`` (J, 3, T) degrees; the hands
    strike the hit points where ``hit_at(type, times)`` has them at their events. Returns the foot
    stroke level (T,) (0 pressed … 1 UP) of each pedal that a foot plays, by pedal name."""
    params = kit.params
    pedal_h: dict[str, np.ndarray] = {}
    for limb in ("L", "R", "LF", "RF"):
        idx = np.flatnonzero(played.limbs == limb) if len(played.limbs) else np.zeros(0, int)
        chain = lib.chain_indices(limb)
        offsets = np.zeros((len(idx), 3))   # how far each event's hit point has moved from the rest kit's
        if limb in ("L", "R"):
            types_here = played.types[idx]
            for t in np.unique(types_here):
                of_type = types_here == t
                offsets[of_type] = hit_at(t, played.times[idx[of_type]]) - kit.hit_point(t)
        strokes = _limb_strokes(lib, kit, limb, played.times[idx], played.types[idx], played.velocity[idx],
                                offsets)
        idle = lib.idle[limb]
        if limb in ("L", "R"):
            track = build_track(strokes, idle, params.delta, params.a, ARM_SCRIPT)
            clear_travel(track, limb, lib, kit)
            angles[chain] = track.sample_frame_last(times)
            continue
        kinds = np.array([kit.pieces[kit.events[t].piece].kind for t in strokes.types], dtype=str)
        if limb == hat.foot and not np.any((kinds == "kick") & (strokes.types != "HIHATPEDAL")):
            # the hi-hat foot follows the hat's level track (pedal strokes + open/closed states + CC4)
            ref = _foot_ref(lib, limb, "HIHATPEDAL")
            if ref is not None:
                down_a, diff = ref
                angles[chain] = down_a[:, :, None] + diff[:, :, None] * hat.frames
            continue
        angles[chain] = build_track(strokes, idle, params.delta, params.a, LEG_SCRIPT,
                                    lift_travel=False).sample_frame_last(times)
        pedal_h.update(_kick_levels(strokes, kit, limb, times))
    if hat.pedal is not None:
        pedal_h[hat.pedal] = hat.frames
    return pedal_h


def _kick_levels(strokes: Strokes, kit: Kit, limb: str, times: np.ndarray) -> dict[str, np.ndarray]:
    """Each kick pedal under foot ``limb`` follows the foot's strokes on it (idle: at rest, UP): its level
    (T,) 0 pressed … 1 UP, by pedal name."""
    params = kit.params
    out = {}
    pieces = np.array([kit.events[t].piece for t in strokes.types], dtype=str)
    for pname, pedal in kit.spec.pedals.items():
        if pedal.foot != limb or kit.pieces[pedal.piece].kind != "kick":
            continue
        on = pieces == pedal.piece
        n = int(on.sum())
        mine = Strokes(strokes.times[on], strokes.types[on], strokes.velocity[on], strokes.el[on],
                       np.zeros((n, 1, 3)), np.ones((n, 1, 3)))
        track = build_track(mine, _ONE1, params.delta, params.a, {0: (1.0,), 1: (1.0,)}, lift_travel=False)
        out[pname] = track.sample_frame_last(times)[0, 0]
    return out


def _head_and_nod(angles: np.ndarray, played: _Played, perf: Performance, lib: PoseLibrary,
                  times: np.ndarray) -> None:
    """The head follows the hands' pieces; the neck nods on the beat (into ``angles`` (J, 3, T))."""
    sk = lib.skeleton
    hand_idx = [i for i in range(len(played.limbs))
                if played.limbs[i] in ("L", "R") and played.type_list[i] in lib.head]
    if hand_idx:
        poses = np.stack([lib.head[played.type_list[i]] for i in hand_idx])
        rest = np.stack([lib.base[sk.index("neck")], lib.base[sk.index("head")]])
        hn = head_follow(played.times[hand_idx], poses, rest, times)
        angles[[sk.index("neck"), sk.index("head")]] = hn.transpose(1, 2, 0)
        neck_pitch = hn[:, 0, 0]
    else:
        neck_pitch = lib.base[sk.index("neck"), 0]
    angles[sk.index("neck"), 0] = neck_pitch + beat_nod(perf.beats, perf.beat_strength, times)


def event_table(perf: Performance) -> np.ndarray:
    """The played events as the Motion's structured array (EVENT_DTYPE), one row each."""
    events = np.zeros(len(perf.events), dtype=EVENT_DTYPE)
    events["time_s"] = [e.time_s for e in perf.events]
    events["type"] = [e.type for e in perf.events]
    events["limb"] = perf.limbs
    events["velocity"] = [e.velocity01 for e in perf.events]
    return events


_ONE1 = np.ones((1, 3))


def _limb_strokes(lib: PoseLibrary, kit: Kit, limb: str, times: np.ndarray, types: np.ndarray,
                  velocity: np.ndarray, offsets: np.ndarray) -> Strokes:
    """The strokes of one limb's events (N,): the contact (DOWN) pose of each, moved to reach where its hit
    point has moved (``offsets`` (N, 3) metres; :func:`~mvrender.animation.poses.reach`), and UP − DOWN.
    Events whose type has no pose for this limb are left out."""
    C = len(lib.chain_indices(limb))
    uniq, which = np.unique(types, return_inverse=True)
    known = np.array([(limb, t) in lib.down for t in uniq], dtype=bool)
    keep = known[which] if len(types) else np.zeros(0, dtype=bool)
    which, offsets = which[keep], offsets[keep]
    n = len(which)
    down, diff, el = np.empty((n, C, 3)), np.empty((n, C, 3)), np.empty(n)
    moved = np.any(np.abs(offsets) > 1e-6, axis=1)
    for u in np.flatnonzero(known):
        t = str(uniq[u])
        of_type = which == u
        pose = lib.down[(limb, t)]
        down[of_type] = pose.angles
        diff[of_type] = lib.up[(limb, t)].angles - pose.angles
        el[of_type] = kit.events[t].el
        shift = of_type & moved
        if pose.jac_pinv is not None and shift.any():
            down[shift] = reach(lib, limb, pose, offsets[shift])
    return Strokes(times[keep], types[keep], velocity[keep].astype(np.float64), el, down, diff)


def _foot_ref(lib: PoseLibrary, limb: str, event_type: str):
    """(DOWN angles, UP − DOWN) of a foot on one pedal, or None."""
    if (limb, event_type) not in lib.down:
        return None
    down = lib.down[(limb, event_type)].angles
    return down, lib.up[(limb, event_type)].angles - down


def _foot_splashes(hat: list[tuple[DrumEvent, bool]]) -> np.ndarray:
    """For the hi-hat events [(event, played by the hi-hat foot)]: (N,) bool, a pedal note and an open hit
    at the same time (within SIMULTANEOUS_S), which the foot plays as a splash."""
    t = np.array([e.time_s for e, _ in hat])
    foot = np.array([by_foot for _, by_foot in hat], dtype=bool)
    opens = np.array([not by_foot and e.type == "HIHATOPEN" for e, by_foot in hat], dtype=bool)
    out = np.zeros(len(hat), dtype=bool)
    for these, others in ((foot, opens), (opens, foot)):
        if these.any() and others.any():
            near = np.sort(t[others])
            k = np.searchsorted(near, t[these])
            gap = np.minimum(np.abs(near[np.minimum(k, len(near) - 1)] - t[these]),
                             np.abs(near[np.maximum(k - 1, 0)] - t[these]))
            out[these] = gap <= SIMULTANEOUS_S + 1e-12
    return out


def _foot_level_track(perf: Performance, kit: Kit, limb: str | None, frac: float):
    """The hi-hat foot's level h(t) (0 pressed … 1 UP): pedal strokes, open/closed states, CC4."""
    delta = kit.params.delta
    keys_t: list[float] = [-1.0]
    keys_v: list[float] = [0.0]
    hat_types = {t for t, e in kit.events.items() if kit.pieces[e.piece].kind == "hihat"}
    hat = [(e, limb_of == limb) for e, limb_of in zip(perf.events, perf.limbs) if e.type in hat_types]
    splash = _foot_splashes(hat)
    event_keys = []
    for (e, by_foot), with_open in zip(hat, splash.tolist()):
        if by_foot:  # a pedal stroke ("chick"); with an open hit at once, released at once (a foot splash)
            event_keys += [(e.time_s - delta, e.velocity01), (e.time_s, 0.0)]
            event_keys += [] if with_open else [(e.time_s + 0.5 * delta, 0.0)]
        elif e.type == "HIHATOPEN":   # open at the hit, or just after a pedal note at the same time
            event_keys += [] if with_open else [(e.time_s - 0.04, 1.0), (e.time_s, 1.0)]
            event_keys += [(e.time_s + 0.05, 1.0)]
        else:
            event_keys += [(e.time_s - 0.03, 0.0), (e.time_s, 0.0), (e.time_s + 0.03, 0.0)]
    if len(perf.hihat_pedal):
        cc_t, cc_v = perf.hihat_pedal[:, 0], perf.hihat_pedal[:, 1]
        ev_t = np.sort(np.array([k[0] for k in event_keys])) if event_keys else np.zeros(0)
        if len(ev_t):  # CC4 shapes the pedal only away from the hi-hat strokes, which decide it there
            if len(ev_t) > 1:
                k = np.clip(np.searchsorted(ev_t, cc_t), 1, len(ev_t) - 1)
            else:
                k = np.zeros(len(cc_t), int)
            near = np.minimum(np.abs(ev_t[k] - cc_t), np.abs(ev_t[np.maximum(k - 1, 0)] - cc_t))
            keep = near > 0.06
            cc_t, cc_v = cc_t[keep], cc_v[keep]
        keys_t += cc_t.tolist()
        keys_v += cc_v.tolist()
    for t, v in event_keys:
        keys_t.append(t)
        keys_v.append(v)
    kt, kv = scalar_track(np.array(keys_t), np.array(keys_v))
    # openness 1 means the board fully up: the foot level that reaches it is ``frac``
    kv = np.where(kv >= 1.0, 1.0, kv * frac)
    return lambda t: sample_smooth(kt, kv, np.asarray(t, dtype=np.float64))
