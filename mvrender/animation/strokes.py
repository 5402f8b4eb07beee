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
# per segment kind, the ease f(s) = s (c1 + s (c2 + s c3)): s² into a hit, 1 − (1 − s)² out of it, 0 held,
# smoothstep 3s² − 2s³ in travel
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
        """Poses at times ``t`` (T,) → (T, C, 3) degrees."""
        t = np.asarray(t, dtype=np.float64)
        K = len(self.times)
        if K == 1:
            return np.repeat(self.poses[:1], len(t), axis=0)
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, K - 2)
        t0, t1 = np.take(self.times, k), np.take(self.times, k + 1)
        u = np.clip((t - t0) / np.maximum(t1 - t0, 1e-9), 0.0, 1.0)
        kind = np.take(self.kinds, k)
        exponents = np.ones((HOLD_SEG + 1, self.poses.shape[1]))    # per segment kind and joint
        for seg, exps in self.script.items():
            exponents[seg] = exps
        s = u[:, None] ** np.take(exponents, kind, axis=0)
        c1, c2, c3 = np.take(EASE, kind, axis=0).T[:, :, None]
        f = s * (c1 + s * (c2 + s * c3))
        out = np.take(self.poses, k, axis=0)
        out += np.take(np.diff(self.poses, axis=0), k, axis=0) * f[:, :, None]
        if self.lift.any():
            bump = np.where(kind == HOLD_SEG, 0.0, 4.0 * u * (1.0 - u))
            out += np.take(self.lift, k, axis=0) * bump[:, None, None]
        out[t < self.times[0]] = self.poses[0]
        out[t > self.times[-1]] = self.poses[-1]
        return out


def build_track(events: list[StrokeEvent], idle: np.ndarray, delta: float, a: float,
                script: dict[int, tuple[float, ...]], lift_travel: bool = True,
                idle_level: np.ndarray | None = None) -> Track:
    """Key frames of one limb from its events (sorted by time)."""
    C = idle.shape[0]
    times: list[float] = []
    poses: list[np.ndarray] = []
    kinds: list[int] = []
    lifts: list[np.ndarray] = []
    types: list[str] = []
    diffs: list[np.ndarray] = []
    zero = np.zeros((C, 3))
    current: list = ["", zero]

    def key(t, pose, kind, lift=zero, owner=None):
        times.append(t)
        poses.append(pose)
        kinds.append(kind)
        lifts.append(lift)
        e_own = owner if owner is not None else None
        types.append(e_own.type if e_own is not None else current[0])
        diffs.append(e_own.diff if e_own is not None else current[1])

    if not events:
        return Track(np.array([0.0]), idle[None].copy(), np.array([HOLD_SEG]), zero[None], script, ("",))
    # every stroke's key poses before and after contact, (N, C, 3) each
    down = np.array([e.down for e in events])
    diff = np.array([e.diff for e in events])
    vel = np.array([e.velocity for e in events])
    befores = down + vel[:, None, None] * diff
    afters = down + (vel * np.array([e.el for e in events]))[:, None, None] * diff
    first = events[0]
    t_start = first.time_s - delta
    key(min(0.0, t_start - 0.5), idle, HOLD_SEG if t_start - 0.5 > 0.0 else TRAVEL_SEG)
    if t_start - 0.5 > 0.0:
        key(t_start - 0.5, idle, TRAVEL_SEG)
    for i, e in enumerate(events):
        nxt = events[i + 1] if i + 1 < len(events) else None
        current[:] = [e.type, e.diff]
        if i == 0:
            key(e.time_s - delta, befores[0], DOWN_SEG, owner=e)
        key(e.time_s, e.down, UP_SEG)
        if nxt is None:
            key(e.time_s + delta, afters[i], TRAVEL_SEG)
            current[:] = ["", e.diff]   # back to idle: a move away from the piece
            key(e.time_s + delta + 0.6, idle, HOLD_SEG)
            break
        gap = nxt.time_s - e.time_s
        after, before = afters[i], befores[i + 1]
        if gap < 2.0 * delta:
            if nxt.type == e.type:
                height = min(1.0, gap / (2.0 * delta)) * max(e.velocity * e.el, nxt.velocity)
                key(e.time_s + 0.5 * gap, e.down + height * e.diff, DOWN_SEG, owner=nxt)
                continue
            t_after = e.time_s + 0.5 * (1.0 - a) * gap
            t_before = nxt.time_s - 0.5 * (1.0 - a) * gap
        else:
            t_after, t_before = e.time_s + delta, nxt.time_s - delta
        lift = _lift(after, before, e, nxt) if lift_travel else zero
        if t_before - t_after > REST_GAP:
            hover = nxt.down + HOVER * nxt.diff
            key(t_after, after, TRAVEL_SEG, lift)
            key(t_after + 0.45, hover, HOLD_SEG, owner=nxt)
            key(t_before - 0.3, hover, TRAVEL_SEG, owner=nxt)
            key(t_before, before, DOWN_SEG, owner=nxt)
        else:
            key(t_after, after, TRAVEL_SEG, lift)
            key(t_before, before, DOWN_SEG, owner=nxt)
    return Track(np.array(times), np.array(poses), np.array(kinds), np.array(lifts), script, tuple(types),
                 np.array(diffs))


def _lift(after: np.ndarray, before: np.ndarray, e: StrokeEvent, nxt: StrokeEvent) -> np.ndarray:
    """Extra raise during travel between different pieces, so the stick clears what lies between."""
    if e.type == nxt.type:
        return np.zeros_like(after)
    lo = min(e.velocity * e.el, nxt.velocity)
    extra = max(0.0, TRAVEL_LIFT - lo)
    return extra * 0.5 * (e.diff + nxt.diff)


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
