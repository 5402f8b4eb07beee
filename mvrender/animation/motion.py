"""Sample the whole performance into a Motion: joint, part and site transforms for every frame.

This is the animation stage's product and the contract of ``mvrender motion`` (DESIGN.md):

    frame_times (F,) s · joint_names (J,) · joint_world (F, J, 4, 4) float32
    part_names (P,) · part_world (F, P, 4, 4) float32 · site_names (S,) · site_world (F, S, 3) float32
    events: structured (time_s, type, limb, velocity), one row per played event, sorted by time

Metres, right-handed, +Y up, the drummer faces -Z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvrender.animation.events import DrumEvent
from mvrender.animation.kinematics import forward_kinematics, transform_points
from mvrender.animation.kit import (BEATER_LENGTH, BEATER_RADIUS, BEATER_REST_DEG, FOOTBOARD_DOWN_DEG,
                                    FOOTBOARD_LENGTH, FOOTBOARD_UP_DEG, Kit, _rigid, axis_angle)
from mvrender.animation.kit import FOOT_BALL_ON_BOARD
from mvrender.animation.poses import FOOT_LIFT, PoseLibrary
from mvrender.animation.secondary import beat_nod, cymbal_angles, head_follow
from mvrender.animation.strokes import (ARM_SCRIPT, LEG_SCRIPT, StrokeEvent, build_track, sample_smooth,
                                        scalar_track)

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
        """Write the .npz atomically (temp name + rename)."""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.part.npz")
        np.savez_compressed(tmp, **{f: getattr(self, f) for f in self.__dataclass_fields__})
        tmp.replace(path)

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


def _hit_sites(kit: Kit) -> dict[str, tuple[str | None, np.ndarray]]:
    """For each event type: the moving part its hit point rides on (or None) and the local point."""
    out = {}
    for t in kit.events:
        piece = kit.events[t].piece
        kind = kit.pieces[piece].kind
        local = kit.hit_local(t)
        if kind == "cymbal":
            out[t] = (f"cymbal.{piece}", local)
        elif kind == "hihat" and set(kit.events[t].limbs) & {"L", "R"}:
            if t == "HIHATOPEN":
                local = local - np.array([0.0, kit.pieces[piece].open_gap, 0.0])
            out[t] = ("hihat.top", local)
        else:
            out[t] = (None, kit.hit_point(t))
    return out


def pedal_level(h: np.ndarray, lib_board_fraction: float) -> np.ndarray:
    """Foot stroke height h (0 DOWN … 1 UP) → pedal position b (0 pressed … 1 at rest)."""
    return np.clip(h / lib_board_fraction, 0.0, 1.0)


def board_fraction() -> float:
    """Fraction of the foot's DOWN→UP travel at which the ball of the foot meets the resting board."""
    travel = FOOT_BALL_ON_BOARD * (math.sin(math.radians(FOOTBOARD_UP_DEG))
                                   - math.sin(math.radians(FOOTBOARD_DOWN_DEG)))
    return travel / (travel + FOOT_LIFT)


def compute_motion(perf: Performance, kit: Kit, lib: PoseLibrary, times: np.ndarray) -> Motion:
    """Sample the performance at ``times`` (T,) seconds → Motion."""
    times = np.asarray(times, dtype=np.float64)
    sk = lib.skeleton
    T, J = len(times), len(sk.joints)
    params = kit.params
    angles = np.repeat(lib.base[None], T, axis=0)
    ev_times = np.array([e.time_s for e in perf.events])
    ev_types = [e.type for e in perf.events]
    ev_vel = np.array([e.velocity01 for e in perf.events])
    limbs = np.array(perf.limbs)
    frac = board_fraction()

    # -- parts whose state the strokes depend on: hi-hat openness first (its foot), cymbals --------
    part_world: dict[str, np.ndarray] = {}
    rest_parts = kit.rest_parts()
    hat_piece = next((n for n, p in kit.pieces.items() if p.kind == "hihat"), None)
    hat_pedal = kit.pedal_name_of_piece(hat_piece) if hat_piece else None
    hat_foot = kit.spec.pedals[hat_pedal].foot if hat_pedal else None
    hat_h = _foot_level_track(perf, kit, hat_foot, frac)
    hat_open_at = lambda tt: pedal_level(hat_h(tt), frac)  # noqa: E731  openness 0 closed … 1 open
    for name, m in rest_parts.items():
        if name.startswith("cymbal."):
            piece = name.split(".", 1)[1]
            sel = np.array([kit.events[t].piece == piece for t in ev_types], dtype=bool) if len(ev_types) else \
                np.zeros(0, bool)
            eta, amax, beta = kit.cymbal_params(piece)
            ang = cymbal_angles(ev_times[sel], ev_vel[sel], times, eta, amax, beta)
            R = np.repeat(m[None], T, axis=0)
            R[:, :3, :3] = m[:3, :3] @ axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(ang))
            part_world[name] = R
        elif name == "hihat.top":
            lift = hat_open_at(times) * kit.pieces[hat_piece].open_gap
            M = np.repeat(m[None], T, axis=0)
            M[:, :3, 3] += lift[:, None] * m[:3, 1]
            part_world[name] = M

    # -- hit sites (they ride on the moving parts) at the event times, for contact correction ------
    sites_def = _hit_sites(kit)

    def hit_at(event_type: str, t: np.ndarray) -> np.ndarray:
        part, local = sites_def[event_type]
        if part is None:
            return np.repeat(local[None], len(t), axis=0)
        if part == "hihat.top":
            m = rest_parts[part]
            lift = hat_open_at(t) * kit.pieces[hat_piece].open_gap
            return transform_points(m, local)[None] + lift[:, None] * m[:3, 1]
        return np.repeat(transform_points(rest_parts[part], local)[None], len(t), axis=0)  # swing is 0 at a hit

    # -- limbs ------------------------------------------------------------------------------------------
    pedal_h: dict[str, np.ndarray] = {}     # pedal name → foot stroke level (0 pressed … 1 UP)
    for limb in ("L", "R", "LF", "RF"):
        idx = np.flatnonzero(limbs == limb) if len(limbs) else np.zeros(0, int)
        chain = lib.chain_indices(limb)
        strokes, levels = [], []
        for i in idx:
            t = ev_types[i]
            key = (limb, t)
            if key not in lib.down:
                continue
            down, up = lib.down[key], lib.up[key]
            d = down.angles
            if limb in ("L", "R") and down.jac_pinv is not None:
                offset = hit_at(t, ev_times[i:i + 1])[0] - kit.hit_point(t)
                if np.any(np.abs(offset) > 1e-6):
                    d = d + (down.jac_pinv @ offset).reshape(d.shape)
            el = kit.events[t].el
            strokes.append(StrokeEvent(ev_times[i], t, float(ev_vel[i]), el, d, up.angles - down.angles))
            levels.append(StrokeEvent(ev_times[i], t, float(ev_vel[i]), el, _ZERO1, _ONE1))
        idle = lib.idle[limb]
        if limb in ("L", "R"):
            track = build_track(strokes, idle, params.delta, params.a, ARM_SCRIPT)
            clear_travel(track, limb, lib, kit)
            angles[:, chain] = track.sample(times)
            continue
        kicks = [e for e in strokes if e.type != "HIHATPEDAL" and kit.pieces[kit.events[e.type].piece].kind == "kick"]
        if limb == hat_foot and not kicks:
            # the hi-hat foot follows the hat's level track (pedal strokes + open/closed states + CC4)
            ref = _foot_ref(lib, limb, "HIHATPEDAL")
            if ref is not None:
                down_a, diff = ref
                angles[:, chain] = down_a[None] + hat_h(times)[:, None, None] * diff[None]
            continue
        angles[:, chain] = build_track(strokes, idle, params.delta, params.a, LEG_SCRIPT,
                                       lift_travel=False).sample(times)
        # each kick pedal under this foot follows the foot's strokes on it (idle: at rest, UP)
        for pname, pedal in kit.spec.pedals.items():
            if pedal.foot != limb or kit.pieces[pedal.piece].kind != "kick":
                continue
            mine = [lv for lv in levels if kit.events[lv.type].piece == pedal.piece]
            track = build_track(mine, _ONE1, params.delta, params.a, {0: (1.0,), 1: (1.0,)}, lift_travel=False)
            pedal_h[pname] = track.sample(times)[:, 0, 0]
    if hat_pedal is not None:
        pedal_h[hat_pedal] = hat_h(times)

    # -- head follows the hands; the neck nods on the beat -------------------------------------------
    hand_idx = [i for i in range(len(limbs)) if limbs[i] in ("L", "R") and ev_types[i] in lib.head]
    if hand_idx:
        poses = np.stack([lib.head[ev_types[i]] for i in hand_idx])
        rest = np.stack([lib.base[sk.index("neck")], lib.base[sk.index("head")]])
        hn = head_follow(ev_times[hand_idx], poses, rest, times)
        angles[:, sk.index("neck")] = hn[:, 0]
        angles[:, sk.index("head")] = hn[:, 1]
    angles[:, sk.index("neck"), 0] += beat_nod(perf.beats, perf.beat_strength, times)

    joint_world = forward_kinematics(sk.parents, sk.offsets, angles, dtype=np.float32)

    # -- pedals follow the feet ------------------------------------------------------------------------
    for pname, pedal in kit.spec.pedals.items():
        h = pedal_h.get(pname)
        b = pedal_level(h, frac) if h is not None else np.ones(T)
        m = rest_parts[f"footboard.{pname}"]
        ang = FOOTBOARD_DOWN_DEG + (FOOTBOARD_UP_DEG - FOOTBOARD_DOWN_DEG) * b
        part_world[f"footboard.{pname}"] = _rot_x_frames(m[:3, 3], ang)
        if f"beater.{pname}" in rest_parts:
            contact = kit.beater_contact_angle()
            part_world[f"beater.{pname}"] = _rot_x_frames(rest_parts[f"beater.{pname}"][:3, 3],
                                                          contact + (BEATER_REST_DEG - contact) * b)
    for side in ("L", "R"):
        part_world[f"stick.{side}"] = joint_world[:, sk.index(f"grip.{side}")]

    # -- sites --------------------------------------------------------------------------------------------
    p = sk.proportions
    sites: dict[str, np.ndarray] = {}
    for side in ("L", "R"):
        sites[f"stick_tip.{side}"] = transform_points(joint_world[:, sk.index(f"grip.{side}")],
                                                      np.array([0.0, -p.stick_tip, 0.0]))
        sites[f"foot.{side}"] = joint_world[:, sk.index(f"toe.{side}"), :3, 3]
    for pname, pedal in kit.spec.pedals.items():
        if f"beater.{pname}" in part_world:
            side = "R" if pedal.foot == "RF" else "L"
            head = transform_points(part_world[f"beater.{pname}"], np.array([0.0, BEATER_LENGTH, 0.0]))
            sites[f"beater.{side}"] = head - np.array([0.0, 0.0, BEATER_RADIUS])
    for t, (part, local) in sites_def.items():
        if part is None:
            sites[f"hit.{t}"] = np.repeat(local[None], T, axis=0)
        else:
            sites[f"hit.{t}"] = transform_points(part_world[part], local)

    part_names = sorted(part_world)
    site_names = sorted(sites)
    events = np.zeros(len(perf.events), dtype=EVENT_DTYPE)
    for i, e in enumerate(perf.events):
        events[i] = (e.time_s, e.type, perf.limbs[i], e.velocity01)
    return Motion(
        frame_times=times,
        joint_names=np.array(sk.names),
        joint_world=joint_world.astype(np.float32),
        part_names=np.array(part_names),
        part_world=np.stack([part_world[n] for n in part_names], 1).astype(np.float32),
        site_names=np.array(site_names),
        site_world=np.stack([sites[n] for n in site_names], 1).astype(np.float32),
        events=events,
    )


def _rot_x_frames(origin: np.ndarray, deg: np.ndarray) -> np.ndarray:
    M = np.repeat(np.eye(4)[None], len(deg), axis=0)
    M[:, :3, :3] = axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(deg))
    M[:, :3, 3] = origin
    return M


TRAVEL_CHECKS = np.linspace(0.04, 0.96, 24)  # where along a segment the stick path is checked
LIFT_STEPS = (0.15, 0.3, 0.5, 0.75, 1.0)     # extra lift (fractions of UP − DOWN) tried, in order


def clear_travel(track, limb: str, lib: PoseLibrary, kit: Kit) -> int:
    """Raise stroke segments whose stick path would pass through a piece, until it clears.

    Works on the key frames, so the result does not depend on how the motion is sampled: every
    segment between two key frames is checked at a few points along it, against every piece but the
    one struck at its ends; a segment that sinks the stick or hand into one gets a lift (a bump that
    is zero at both ends, so contacts stay exact) towards the UP side, in growing steps, until it
    clears. Returns how many segments were raised.
    """
    from mvrender.animation.poses import Solver, kit_obstacles
    from mvrender.animation.strokes import DOWN_SEG, HOLD_SEG, UP_SEG

    # a stroke that goes up and comes down on the same piece needs no check; moves between pieces do
    moving = np.array([a != b for a, b in zip(track.types[:-1], track.types[1:])], dtype=bool)
    between = np.zeros(len(track.times) - 1, dtype=bool)
    between[:len(moving)] = moving
    between |= np.r_[between[1:], False] | np.r_[False, between[:-1]]   # and the strokes either side
    segs = np.flatnonzero((track.kinds[:-1] != HOLD_SEG) & between)
    if len(segs) == 0:
        return 0
    cache = getattr(lib, "_solver_cache", None)
    if cache is None or cache[0] is not kit:
        cache = (kit, Solver(lib.skeleton, lib.base, kit_obstacles(kit, lib.skeleton, lib.base)))
        lib._solver_cache = cache
    solver = cache[1]
    chain = lib.chain_indices(limb)
    if track.diffs is None:
        return 0
    pieces = [kit.events[t].piece if t else "" for t in track.types]
    u = TRAVEL_CHECKS
    s = u * u * (3 - 2 * u)
    bump = 4 * u * (1 - u)
    raised, pending, base_lift = 0, segs, track.lift.copy()
    for extra in (0.0,) + LIFT_STEPS:
        if len(pending) == 0:
            break
        if extra > 0:  # towards the UP poses of the segment's two strokes, in units of a full stroke
            up = 0.5 * (track.diffs[pending] + track.diffs[pending + 1])
            track.lift[pending] = base_lift[pending] + extra * up
        a, b = track.poses[pending], track.poses[pending + 1]
        poses = a[:, None] + (b - a)[:, None] * s[None, :, None, None] + \
            track.lift[pending][:, None] * bump[None, :, None, None]
        full = np.repeat(lib.base[None], poses.shape[0] * poses.shape[1], axis=0)
        full[:, chain] = poses.reshape(-1, *poses.shape[2:])
        world = forward_kinematics(lib.skeleton.parents, lib.skeleton.offsets, full)
        allowed = []
        for k in pending:  # the piece struck at a segment's end may be touched; travel touches none
            if track.kinds[k] == DOWN_SEG:
                allowed.append(pieces[k + 1])
            elif track.kinds[k] == UP_SEG or pieces[k] == pieces[k + 1]:
                allowed.append(pieces[k])
            else:
                allowed.append("")
        depth = solver.penetration(limb, world, np.repeat(np.array(allowed, dtype=object), len(u)))
        bad_seg = (depth.max(axis=1) > 0.004).reshape(len(pending), len(u)).any(axis=1)
        if extra > 0:
            raised += int((~bad_seg).sum())
        pending = pending[bad_seg]
    return raised


_ZERO1 = np.zeros((1, 3))
_ONE1 = np.ones((1, 3))


def _foot_ref(lib: PoseLibrary, limb: str, event_type: str):
    """(DOWN angles, UP − DOWN) of a foot on one pedal, or None."""
    if (limb, event_type) not in lib.down:
        return None
    down = lib.down[(limb, event_type)].angles
    return down, lib.up[(limb, event_type)].angles - down


def _foot_level_track(perf: Performance, kit: Kit, limb: str | None, frac: float):
    """The hi-hat foot's level h(t) (0 pressed … 1 UP): pedal strokes, open/closed states, CC4."""
    delta = kit.params.delta
    keys_t: list[float] = [-1.0]
    keys_v: list[float] = [0.0]
    hat_types = {t for t, e in kit.events.items() if kit.pieces[e.piece].kind == "hihat"}
    event_keys = []
    for e, limb_of in zip(perf.events, perf.limbs):
        if e.type not in hat_types:
            continue
        if limb_of == limb:  # a pedal stroke ("chick")
            event_keys += [(e.time_s - delta, e.velocity01), (e.time_s, 0.0),
                           (e.time_s + 0.5 * delta, 0.0)]
        elif e.type == "HIHATOPEN":
            event_keys += [(e.time_s - 0.04, 1.0), (e.time_s, 1.0), (e.time_s + 0.05, 1.0)]
        else:
            event_keys += [(e.time_s - 0.03, 0.0), (e.time_s, 0.0), (e.time_s + 0.03, 0.0)]
    if len(perf.hihat_pedal):
        cc_t, cc_v = perf.hihat_pedal[:, 0], perf.hihat_pedal[:, 1]
        ev_t = np.sort(np.array([k[0] for k in event_keys])) if event_keys else np.zeros(0)
        if len(ev_t):  # CC4 shapes the pedal only away from the hi-hat strokes, which decide it there
            k = np.clip(np.searchsorted(ev_t, cc_t), 1, len(ev_t) - 1) if len(ev_t) > 1 else np.zeros(len(cc_t), int)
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
