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
from threadpoolctl import threadpool_limits

from mvrender.animation.events import DrumEvent
from mvrender.animation.kinematics import forward_kinematics, transform_points
from mvrender.animation.kit import (BEATER_LENGTH, BEATER_RADIUS, BEATER_REST_DEG, FOOTBOARD_DOWN_DEG,
                                    FOOTBOARD_UP_DEG, Kit, _rigid)
from mvrender.animation.kit import FOOT_BALL_ON_BOARD
from mvrender.animation.clearance import clear_travel
from mvrender.animation.poses import FOOT_LIFT, PoseLibrary
from mvrender.animation.secondary import beat_nod, cymbal_angles, head_follow
from mvrender.animation.strokes import ARM_SCRIPT, LEG_SCRIPT, Strokes, build_track, sample_smooth, scalar_track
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
        """Write the .npz atomically (:func:`mvrender.fsio.atomic_path`: whole, or not at all)."""
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, **{f: getattr(self, f) for f in self.__dataclass_fields__})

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


# The stage's matrix products are small (a few columns): a second BLAS thread only spins a core, and when
# that core is busy (render workers, another job) it slows the whole stage down (measured: 1.6x).
@threadpool_limits.wrap(limits=1, user_api="blas")
def compute_motion(perf: Performance, kit: Kit, lib: PoseLibrary, times: np.ndarray) -> Motion:
    """Sample the performance at ``times`` (T,) seconds → Motion."""
    times = np.asarray(times, dtype=np.float64)
    sk = lib.skeleton
    T = len(times)
    params = kit.params
    # (J, 3, T) degrees, frame-last so every write is contiguous; float32, the precision FK works in (the
    # tracks are sampled in float64 and rounded once, here)
    angles = np.empty((len(sk.names), 3, T), dtype=np.float32)
    angles[:] = lib.base[:, :, None]
    ev_times = np.array([e.time_s for e in perf.events])
    ev_types = [e.type for e in perf.events]
    ev_types_arr = np.array(ev_types, dtype=str)
    ev_vel = np.array([e.velocity01 for e in perf.events])
    ev_piece = np.array([kit.events[t].piece for t in ev_types], dtype=str)
    limbs = np.array(perf.limbs)
    frac = board_fraction()

    # -- parts whose state the strokes depend on: hi-hat openness first (its foot), cymbals --------
    rest_parts = kit.rest_parts()
    part_names = [*sorted(rest_parts), "stick.L", "stick.R"]    # sorted: kit part names are "beater.…" to "hihat.…"
    hat_piece = next((n for n, p in kit.pieces.items() if p.kind == "hihat"), None)
    hat_pedal = kit.pedal_name_of_piece(hat_piece) if hat_piece else None
    hat_foot = kit.spec.pedals[hat_pedal].foot if hat_pedal else None
    hat_h = _foot_level_track(perf, kit, hat_foot, frac)
    hat_h_frames = hat_h(times)
    moving: dict[str, _Linear] = {}       # kit part name → its transforms over the frames
    for name, m in rest_parts.items():
        if name.startswith("cymbal."):
            piece = name.split(".", 1)[1]
            sel = ev_piece == piece
            eta, amax, beta = kit.cymbal_params(piece)
            moving[name] = _swung(m, cymbal_angles(ev_times[sel], ev_vel[sel], times, eta, amax, beta))
        elif name == "hihat.top":
            lift = pedal_level(hat_h_frames, frac) * kit.pieces[hat_piece].open_gap   # openness 0 … 1
            moving[name] = _lifted(m, lift)

    # -- hit sites (they ride on the moving parts) at the event times, for contact correction ------
    sites_def = _hit_sites(kit)

    def hit_at(event_type: str, t: np.ndarray) -> np.ndarray:
        part, local = sites_def[event_type]
        if part is None:
            return np.repeat(local[None], len(t), axis=0)
        if part == "hihat.top":
            m = rest_parts[part]
            lift = pedal_level(hat_h(t), frac) * kit.pieces[hat_piece].open_gap
            return transform_points(m, local)[None] + lift[:, None] * m[:3, 1]
        return np.repeat(transform_points(rest_parts[part], local)[None], len(t), axis=0)  # swing is 0 at a hit

    # -- limbs ------------------------------------------------------------------------------------------
    pedal_h: dict[str, np.ndarray] = {}     # pedal name → foot stroke level (0 pressed … 1 UP)
    for limb in ("L", "R", "LF", "RF"):
        idx = np.flatnonzero(limbs == limb) if len(limbs) else np.zeros(0, int)
        chain = lib.chain_indices(limb)
        offsets = np.zeros((len(idx), 3))   # how far each event's hit point has moved from the rest kit's
        if limb in ("L", "R"):
            types_here = ev_types_arr[idx]
            for t in np.unique(types_here):
                of_type = types_here == t
                offsets[of_type] = hit_at(t, ev_times[idx[of_type]]) - kit.hit_point(t)
        strokes = _limb_strokes(lib, kit, limb, ev_times[idx], ev_types_arr[idx], ev_vel[idx], offsets)
        idle = lib.idle[limb]
        if limb in ("L", "R"):
            track = build_track(strokes, idle, params.delta, params.a, ARM_SCRIPT)
            clear_travel(track, limb, lib, kit)
            angles[chain] = track.sample_frame_last(times)
            continue
        kinds = np.array([kit.pieces[kit.events[t].piece].kind for t in strokes.types], dtype=str)
        if limb == hat_foot and not np.any((kinds == "kick") & (strokes.types != "HIHATPEDAL")):
            # the hi-hat foot follows the hat's level track (pedal strokes + open/closed states + CC4)
            ref = _foot_ref(lib, limb, "HIHATPEDAL")
            if ref is not None:
                down_a, diff = ref
                angles[chain] = down_a[:, :, None] + diff[:, :, None] * hat_h_frames
            continue
        angles[chain] = build_track(strokes, idle, params.delta, params.a, LEG_SCRIPT,
                                    lift_travel=False).sample_frame_last(times)
        # each kick pedal under this foot follows the foot's strokes on it (idle: at rest, UP)
        pieces = np.array([kit.events[t].piece for t in strokes.types], dtype=str)
        for pname, pedal in kit.spec.pedals.items():
            if pedal.foot != limb or kit.pieces[pedal.piece].kind != "kick":
                continue
            on = pieces == pedal.piece
            n = int(on.sum())
            mine = Strokes(strokes.times[on], strokes.types[on], strokes.velocity[on], strokes.el[on],
                           np.zeros((n, 1, 3)), np.ones((n, 1, 3)))
            track = build_track(mine, _ONE1, params.delta, params.a, {0: (1.0,), 1: (1.0,)}, lift_travel=False)
            pedal_h[pname] = track.sample_frame_last(times)[0, 0]
    if hat_pedal is not None:
        pedal_h[hat_pedal] = hat_h_frames

    # -- head follows the hands; the neck nods on the beat -------------------------------------------
    hand_idx = [i for i in range(len(limbs)) if limbs[i] in ("L", "R") and ev_types[i] in lib.head]
    if hand_idx:
        poses = np.stack([lib.head[ev_types[i]] for i in hand_idx])
        rest = np.stack([lib.base[sk.index("neck")], lib.base[sk.index("head")]])
        hn = head_follow(ev_times[hand_idx], poses, rest, times)
        angles[[sk.index("neck"), sk.index("head")]] = hn.transpose(1, 2, 0)
        neck_pitch = hn[:, 0, 0]
    else:
        neck_pitch = lib.base[sk.index("neck"), 0]
    angles[sk.index("neck"), 0] = neck_pitch + beat_nod(perf.beats, perf.beat_strength, times)

    joint_world = forward_kinematics(sk.parents, sk.offsets, angles.transpose(2, 0, 1), dtype=np.float32)

    # -- pedals follow the feet ------------------------------------------------------------------------
    for pname, pedal in kit.spec.pedals.items():
        h = pedal_h.get(pname)
        b = pedal_level(h, frac) if h is not None else np.ones(T)
        m = rest_parts[f"footboard.{pname}"]
        ang = FOOTBOARD_DOWN_DEG + (FOOTBOARD_UP_DEG - FOOTBOARD_DOWN_DEG) * b
        moving[f"footboard.{pname}"] = _swung(_rigid(np.eye(3), m[:3, 3]), ang)
        if f"beater.{pname}" in rest_parts:
            contact = kit.beater_contact_angle()
            moving[f"beater.{pname}"] = _swung(_rigid(np.eye(3), rest_parts[f"beater.{pname}"][:3, 3]),
                                               contact + (BEATER_REST_DEG - contact) * b)
    part_world = np.empty((T, len(part_names), 4, 4), dtype=np.float32)
    for i, name in enumerate(part_names[:len(rest_parts)]):
        moving[name].entries(out=part_world[:, i].reshape(T, 16))
    for side in ("L", "R"):
        part_world[:, part_names.index(f"stick.{side}")] = joint_world[:, sk.index(f"grip.{side}")]

    # -- sites --------------------------------------------------------------------------------------------
    p = sk.proportions
    beaters = {pname: "R" if pedal.foot == "RF" else "L" for pname, pedal in kit.spec.pedals.items()
               if f"beater.{pname}" in moving}
    site_names = sorted({*(f"{s}.{side}" for s in ("stick_tip", "foot") for side in ("L", "R")),
                         *(f"beater.{side}" for side in beaters.values()), *(f"hit.{t}" for t in sites_def)})
    site_of = {name: i for i, name in enumerate(site_names)}
    site_world = np.empty((T, len(site_names), 3), dtype=np.float32)
    tip = np.zeros((16, 3), dtype=np.float32)    # a grip's 16 entries → its stick tip: origin − stick_tip · Y axis
    tip[[3, 7, 11], [0, 1, 2]] = 1.0
    tip[[1, 5, 9], [0, 1, 2]] = -p.stick_tip
    for side in ("L", "R"):
        grip = joint_world[:, sk.index(f"grip.{side}")].reshape(T, 16)
        np.matmul(grip, tip, out=site_world[:, site_of[f"stick_tip.{side}"]])
        site_world[:, site_of[f"foot.{side}"]] = joint_world[:, sk.index(f"toe.{side}"), :3, 3]
    for pname, side in beaters.items():   # the face of the beater's head: BEATER_RADIUS to -Z of its centre
        moving[f"beater.{pname}"].point(np.array([0.0, BEATER_LENGTH, 0.0]), site_world[:, site_of[f"beater.{side}"]],
                                        shift=(0.0, 0.0, -BEATER_RADIUS))
    for t, (name, local) in sites_def.items():
        if name is None:
            site_world[:, site_of[f"hit.{t}"]] = local
        else:
            moving[name].point(local, out=site_world[:, site_of[f"hit.{t}"]])

    return Motion(
        frame_times=times,
        joint_names=np.array(sk.names),
        joint_world=joint_world,
        part_names=np.array(part_names),
        part_world=part_world,
        site_names=np.array(site_names),
        site_world=site_world,
        events=_event_table(perf),
    )


def _event_table(perf: Performance) -> np.ndarray:
    """The played events as the Motion's structured array (EVENT_DTYPE), one row each."""
    events = np.zeros(len(perf.events), dtype=EVENT_DTYPE)
    events["time_s"] = [e.time_s for e in perf.events]
    events["type"] = [e.type for e in perf.events]
    events["limb"] = perf.limbs
    events["velocity"] = [e.velocity01 for e in perf.events]
    return events


@dataclass(frozen=True)
class _Linear:
    """A part's world transforms over T frames, linear in a few values per frame:
    ``M(t) = K[0] + sum_b v[t, b] K[b + 1]``, i.e. ``[1, v[t]] @ K`` — one matrix product writes every frame.

    K : (B + 1, 4, 4) transforms (metres); V : (T, B + 1) float32, [1, v_1 … v_B] per frame
    """

    K: np.ndarray
    V: np.ndarray

    def entries(self, out: np.ndarray) -> None:
        """The transforms' 16 entries (row-major) per frame into ``out`` (T, 16) float32 (rows may be strided)."""
        np.matmul(self.V, self.K.reshape(len(self.K), 16).astype(np.float32), out=out)

    def point(self, local: np.ndarray, out: np.ndarray, shift=(0.0, 0.0, 0.0)) -> None:
        """Where a point (3,) fixed in the part lies (plus a world ``shift``), into ``out`` (T, 3) float32."""
        k = self.K[:, :3, :3] @ local + self.K[:, :3, 3]
        k[0] += shift
        np.matmul(self.V, k.astype(np.float32), out=out)


def _values(*rows: np.ndarray) -> np.ndarray:
    """(T, B + 1) float32 [1, rows…] from B rows (T,)."""
    V = np.empty((len(rows[0]), len(rows) + 1), dtype=np.float32)
    V[:, 0] = 1.0
    for b, row in enumerate(rows, start=1):
        V[:, b] = row
    return V


def _swung(rest: np.ndarray, deg: np.ndarray) -> _Linear:
    """``rest @ Rx(deg)``: a (4, 4) rest transform turned (T,) degrees about its local +X."""
    rad = np.radians(deg)
    K = np.zeros((3, 4, 4))
    K[0] = rest
    K[0, :3, 1:3] = 0.0
    K[1, :3, 1], K[1, :3, 2] = rest[:3, 1], rest[:3, 2]      # × cos
    K[2, :3, 1], K[2, :3, 2] = rest[:3, 2], -rest[:3, 1]     # × sin
    return _Linear(K, _values(np.cos(rad), np.sin(rad)))


def _lifted(rest: np.ndarray, lift: np.ndarray) -> _Linear:
    """A (4, 4) rest transform moved (T,) metres along its local +Y."""
    K = np.zeros((2, 4, 4))
    K[0] = rest
    K[1, :3, 3] = rest[:3, 1]
    return _Linear(K, _values(lift))


_ONE1 = np.ones((1, 3))


def _limb_strokes(lib: PoseLibrary, kit: Kit, limb: str, times: np.ndarray, types: np.ndarray,
                  velocity: np.ndarray, offsets: np.ndarray) -> Strokes:
    """The strokes of one limb's events (N,): the contact (DOWN) pose of each, moved by the pose's Jacobian
    towards where its hit point has moved (``offsets`` (N, 3) metres), and UP − DOWN. Events whose type has
    no pose for this limb are left out."""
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
            down[shift] += (offsets[shift] @ pose.jac_pinv.T).reshape(-1, C, 3)
    return Strokes(times[keep], types[keep], velocity[keep].astype(np.float64), el, down, diff)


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
