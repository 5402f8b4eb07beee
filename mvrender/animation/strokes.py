"""Strokes and key frames (paper 2.8 and 3.2), sampled with interpolation scripts.

Every event of a limb becomes three key frames [before, contact, after] spaced by ``delta``:

    before  = DOWN + vel · diff          contact = DOWN          after = DOWN + vel · el · diff
    diff    = UP − DOWN

Overlap (two strokes closer than 2·delta, so that after₁ would come later than before₂):
  * same event type: after₁ and before₂ become one key frame half way, nearer DOWN the shorter the gap
    (height ∝ gap / 2·delta, fig. 7);
  * different types: after₁ and before₂ move inwards so that the fraction ``a`` of the gap is spent
    travelling between them (fig. 8).
Between strokes the limb leaves for the next piece as soon as the previous stroke allows
(anticipation); a gap longer than ``REST_GAP`` relaxes to a hover over the next piece.

Interpolation scripts (fig. 10): inside a segment the normalised time u ∈ [0, 1] is warped per joint as
u**p, with p < 1 for a joint that leads and p > 1 for one that lags, so into the hit the elbow leads
and the wrist (and the stick it holds) lags — the whip — and everything meets at contact exactly.
Strokes accelerate into contact (s²) and decelerate out of it (1 − (1 − s)²); travel is a smoothstep
with an extra lift so the stick clears the rims of the pieces it passes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DOWN_SEG, UP_SEG, TRAVEL_SEG, HOLD_SEG = 0, 1, 2, 3
REST_GAP = 1.2          # seconds between after and the next before that relax to a hover
HOVER = 0.55            # fraction of diff the hovering limb is raised
TRAVEL_LIFT = 0.35      # a travelling stick is lifted to at least this fraction of diff

# per chain joint (clavicle, shoulder, elbow, wrist) time-warp exponents: into the hit, out of it
ARM_SCRIPT = {DOWN_SEG: (0.9, 0.85, 0.7, 1.6), UP_SEG: (1.2, 1.2, 1.3, 0.7)}
LEG_SCRIPT = {DOWN_SEG: (0.9, 1.0, 1.2), UP_SEG: (1.0, 1.0, 0.9)}
# per segment kind, the ease f(s) = s (c1 + s (c2 + s c3)): s² into a hit, 1 − (1 − s)² out of it,
# 0 held, smoothstep 3s² − 2s³ in travel
EASE = np.zeros((4, 3))
EASE[DOWN_SEG], EASE[UP_SEG], EASE[TRAVEL_SEG] = (0.0, 1.0, 0.0), (2.0, -1.0, 0.0), (0.0, 3.0, -2.0)


@dataclass(frozen=True)
class StrokeEvent:
    time_s: float
    type: str
    velocity: float
    el: float
    down: np.ndarray     # (C, 3) contact pose (already corrected for where the hit point is)
    diff: np.ndarray     # (C, 3) UP − DOWN


@dataclass
class Track:
    """Key frames of one limb chain: times (K,), poses (K, C, 3), kind of the segment after each key,
    and for travel segments the lift pose offset (K, C, 3)."""

    times: np.ndarray
    poses: np.ndarray
    kinds: np.ndarray
    lift: np.ndarray
    script: dict[int, tuple[float, ...]]
    types: tuple[str, ...] = ()     # per key: the event type of the stroke it belongs to ("" for idle)
    diffs: np.ndarray | None = None  # per key: UP − DOWN of that stroke (K, C, 3), zeros for idle

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Poses at times ``t`` (T,) → (T, C, 3) degrees (a view of ``sample_frame_last``)."""
        return self.sample_frame_last(t).transpose(2, 0, 1)

    def sample_frame_last(self, t: np.ndarray) -> np.ndarray:
        """Poses at times ``t`` (T,) → (C, 3, T) degrees, the frame axis contiguous."""
        t = np.asarray(t, dtype=np.float64)
        K, C = len(self.times), self.poses.shape[1]
        poses = np.ascontiguousarray(self.poses.transpose(1, 2, 0))           # (C, 3, K)
        if K == 1:
            return np.repeat(poses, len(t), axis=2)
        k = np.searchsorted(self.times, t, side="right") - 1
        np.clip(k, 0, K - 2, out=k)
        t0 = np.take(self.times, k)
        u = t - t0
        u /= np.maximum(np.take(self.times, k + 1) - t0, 1e-9)
        np.clip(u, 0.0, 1.0, out=u)
        kind = np.take(self.kinds, k)
        exponents = np.ones((C, HOLD_SEG + 1))    # per joint and segment kind
        for seg, exps in self.script.items():
            exponents[:, seg] = exps
        s = np.power(u, np.take(exponents, kind, axis=1))                   # (C, T)
        c1, c2, c3 = np.take(EASE.T, kind, axis=1)
        f = c3 * s
        f += c2
        f *= s
        f += c1
        f *= s
        out = np.take(poses, k, axis=2)
        step = np.take(np.diff(poses, axis=2), k, axis=2)
        step *= f[:, None]
        out += step
        if self.lift.any():
            bump = 4.0 * u * (1.0 - u)
            bump[kind == HOLD_SEG] = 0.0
            lift = np.take(np.ascontiguousarray(self.lift.transpose(1, 2, 0)), k, axis=2)
            lift *= bump
            out += lift
        out[..., t < self.times[0]] = poses[..., :1]
        out[..., t > self.times[-1]] = poses[..., -1:]
        return out


@dataclass(frozen=True)
class Strokes:
    """One limb's strokes as arrays, sorted by time: the input of ``build_track``.

    times (N,) s · types (N,) str · velocity (N,) 0..1 · el (N,) elasticity · down, diff (N, C, 3) degrees
    """

    times: np.ndarray
    types: np.ndarray
    velocity: np.ndarray
    el: np.ndarray
    down: np.ndarray
    diff: np.ndarray

    @classmethod
    def of(cls, events: list[StrokeEvent], C: int) -> "Strokes":
        return cls(np.array([e.time_s for e in events], dtype=np.float64),
                   np.array([e.type for e in events], dtype=str),
                   np.array([e.velocity for e in events], dtype=np.float64),
                   np.array([e.el for e in events], dtype=np.float64),
                   np.array([e.down for e in events]).reshape(-1, C, 3),
                   np.array([e.diff for e in events]).reshape(-1, C, 3))


def build_track(events: list[StrokeEvent] | Strokes, idle: np.ndarray, delta: float, a: float,
                script: dict[int, tuple[float, ...]], lift_travel: bool = True) -> Track:
    """Key frames of one limb from its events (sorted by time).

    Every stroke gives its contact key and, up to the next stroke, the keys of the way there (see the
    module docstring): one merged key (same type, overlapping), after + before (travel), or after, hover,
    hover, before (a rest). Built for all strokes at once: each stroke owns up to five key slots.
    """
    C = idle.shape[0]
    st = events if isinstance(events, Strokes) else Strokes.of(events, C)
    if len(st.times) == 0:
        return Track(np.array([0.0]), idle[None].copy(), np.array([HOLD_SEG]), np.zeros((1, C, 3)), script,
                     ("",))
    way = _Between.of(st, delta, a, lift_travel)
    return _track(st, _KeySlots.of(st, way, idle, delta), way, idle, delta, script)


@dataclass(frozen=True)
class _Between:
    """What lies between each of N strokes and the next (the last stroke's "next" is itself).

    befores, afters : (N, C, 3) degrees, the stroke's before and after keys
    nxt             : (N,) int, the next stroke's index
    gap             : (N,) s to the next stroke (0 for the last)
    merged          : (N,) bool, same type and overlapping: after and the next before become one key
    travel, rest    : (N,) bool, after + before (travel), or after, hover, hover, before (a rest)
    t_after, t_before : (N,) s, when the after key and the next stroke's before key are
    lift            : (N, C, 3) degrees, the travel segment's lift over the pieces on the way
    height          : (N,) fraction of diff at which a merged key lies
    hover           : (N, C, 3) degrees, the pose hovering over the next stroke's piece
    """

    befores: np.ndarray
    afters: np.ndarray
    nxt: np.ndarray
    gap: np.ndarray
    merged: np.ndarray
    travel: np.ndarray
    rest: np.ndarray
    t_after: np.ndarray
    t_before: np.ndarray
    lift: np.ndarray
    height: np.ndarray
    hover: np.ndarray

    @classmethod
    def of(cls, st: Strokes, delta: float, a: float, lift_travel: bool) -> "_Between":
        N = len(st.times)
        t, vel, down, diff = st.times, st.velocity, st.down, st.diff
        befores = down + vel[:, None, None] * diff
        velel = vel * st.el
        afters = down + velel[:, None, None] * diff
        nt = np.r_[t[1:], t[-1]]
        gap = nt - t
        last = np.zeros(N, dtype=bool)
        last[-1] = True
        nxt = np.minimum(np.arange(N) + 1, N - 1)
        same = st.types[nxt] == st.types
        close = (gap < 2.0 * delta) & ~last
        merged = close & same
        t_after = np.where(close, t + 0.5 * (1.0 - a) * gap, t + delta)
        t_before = np.where(close, nt - 0.5 * (1.0 - a) * gap, nt - delta)
        rest = ~last & ~merged & (t_before - t_after > REST_GAP)
        travel = ~last & ~merged & ~rest
        if lift_travel:
            extra = np.maximum(0.0, TRAVEL_LIFT - np.minimum(velel, vel[nxt]))
            lift = np.where((same | last)[:, None, None], 0.0,
                            (extra * 0.5)[:, None, None] * (diff + diff[nxt]))
        else:
            lift = np.zeros_like(down)
        height = np.minimum(1.0, gap / (2.0 * delta)) * np.maximum(velel, vel[nxt])
        hover = down[nxt] + HOVER * diff[nxt]
        return cls(befores, afters, nxt, gap, merged, travel, rest, t_after, t_before, lift, height, hover)


@dataclass(frozen=True)
class _KeySlots:
    """Five key slots per stroke (N, 5): [contact, then the way to the next stroke]; ``use`` marks the
    slots that hold a key. times s · poses, lift (N, 5, C, 3) degrees · kinds (segment after the key) ·
    owner: the stroke whose type and diff the key carries."""

    times: np.ndarray
    poses: np.ndarray
    kinds: np.ndarray
    lift: np.ndarray
    owner: np.ndarray
    use: np.ndarray

    @classmethod
    def of(cls, st: Strokes, w: _Between, idle: np.ndarray, delta: float) -> "_KeySlots":
        N, S, C = len(st.times), 5, idle.shape[0]
        t, down, diff, nxt = st.times, st.down, st.diff, w.nxt
        k_t = np.zeros((N, S))
        k_pose = np.zeros((N, S, C, 3))
        k_kind = np.zeros((N, S), dtype=np.int64)
        k_lift = np.zeros((N, S, C, 3))
        k_owner = np.repeat(np.arange(N)[:, None], S, axis=1)
        k_use = np.zeros((N, S), dtype=bool)
        k_t[:, 0], k_pose[:, 0], k_kind[:, 0], k_use[:, 0] = t, down, UP_SEG, True
        # merged: one key half way, nearer DOWN the shorter the gap, owned by the next stroke
        m = w.merged
        k_t[m, 1], k_pose[m, 1], k_kind[m, 1], k_owner[m, 1], k_use[m, 1] = \
            (t + 0.5 * w.gap)[m], (down + w.height[:, None, None] * diff)[m], DOWN_SEG, nxt[m], True
        # travel and rest: after (with the lift), then [hover, hover,] before of the next stroke
        way, tr, r = w.travel | w.rest, w.travel, w.rest
        k_t[way, 1], k_pose[way, 1], k_kind[way, 1], k_lift[way, 1], k_use[way, 1] = \
            w.t_after[way], w.afters[way], TRAVEL_SEG, w.lift[way], True
        k_t[tr, 2], k_pose[tr, 2], k_kind[tr, 2], k_owner[tr, 2], k_use[tr, 2] = \
            w.t_before[tr], w.befores[nxt][tr], DOWN_SEG, nxt[tr], True
        k_t[r, 2], k_pose[r, 2], k_kind[r, 2] = (w.t_after + 0.45)[r], w.hover[r], HOLD_SEG
        k_t[r, 3], k_pose[r, 3], k_kind[r, 3] = (w.t_before - 0.3)[r], w.hover[r], TRAVEL_SEG
        k_t[r, 4], k_pose[r, 4], k_kind[r, 4] = w.t_before[r], w.befores[nxt][r], DOWN_SEG
        k_owner[r, 2:] = nxt[r, None]
        k_use[r, 2:] = True
        # the last stroke: after, then back to idle (a move away from the piece: no type, its diff)
        k_t[-1, 1], k_pose[-1, 1], k_kind[-1, 1], k_use[-1, 1] = t[-1] + delta, w.afters[-1], TRAVEL_SEG, True
        k_t[-1, 2], k_pose[-1, 2], k_kind[-1, 2], k_use[-1, 2] = t[-1] + delta + 0.6, idle, HOLD_SEG, True
        return cls(k_t, k_pose, k_kind, k_lift, k_owner, k_use)


def _track(st: Strokes, k: _KeySlots, w: _Between, idle: np.ndarray, delta: float,
           script: dict[int, tuple[float, ...]]) -> Track:
    """The Track of the used key slots, after the keys before the first stroke: idle (held, then a
    move in), then the first stroke's before."""
    C = idle.shape[0]
    use = k.use.ravel()
    owner = k.owner.ravel()[use]
    type_of = st.types[owner].astype(object)
    type_of[-1] = ""
    t_start = st.times[0] - delta
    wait = t_start - 0.5 > 0.0     # time enough to hold idle before moving in
    head_t = [min(0.0, t_start - 0.5)] + ([t_start - 0.5] if wait else [])
    head_kind = [HOLD_SEG if wait else TRAVEL_SEG] + ([TRAVEL_SEG] if wait else [])
    n_head = len(head_t)
    times = np.concatenate([head_t, [t_start], k.times.ravel()[use]])
    poses = np.concatenate([np.repeat(idle[None], n_head, axis=0), w.befores[:1],
                            k.poses.reshape(-1, C, 3)[use]])
    kinds = np.concatenate([head_kind, [DOWN_SEG], k.kinds.ravel()[use]])
    lifts = np.concatenate([np.zeros((n_head + 1, C, 3)), k.lift.reshape(-1, C, 3)[use]])
    types = ("",) * n_head + (str(st.types[0]),) + tuple(type_of)
    diffs = np.concatenate([np.zeros((n_head, C, 3)), st.diff[:1], st.diff[owner]])
    return Track(times, poses, kinds, lifts, script, types, diffs)


def scalar_track(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort and de-duplicate scalar key frames (later keys win at equal times)."""
    order = np.argsort(times, kind="stable")
    t, v = np.asarray(times)[order], np.asarray(values)[order]
    keep = np.ones(len(t), dtype=bool)
    keep[:-1] = np.diff(t) > 1e-6
    return t[keep], v[keep]


def sample_smooth(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Smoothstep interpolation of keys at ``times`` (K,) with ``values`` (K,) or (K, C), at ``t`` (T,) →
    (T,) or (T, C) (holds the ends)."""
    values = np.asarray(values)
    if len(times) == 0:
        return np.zeros(t.shape + values.shape[1:])
    if len(times) == 1:
        return np.full(t.shape + values.shape[1:], values[0], dtype=np.float64)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    u = np.clip((t - times[k]) / np.maximum(times[k + 1] - times[k], 1e-9), 0.0, 1.0)
    s = (u * u * (3.0 - 2.0 * u)).reshape(t.shape + (1,) * (values.ndim - 1))
    return values[k] + (values[k + 1] - values[k]) * s
