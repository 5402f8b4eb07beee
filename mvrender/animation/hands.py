"""Limb assignment (paper sections 2.6 and 3.1, plus an optimal shortest-path method).

:func:`assign_limbs` decides, for every drum event, which limb plays it: ``"L"``/``"R"`` (hands) or
``"LF"``/``"RF"`` (feet), or ``None`` when the event has to be dropped (the reason is reported).

Which events go to the hands and which to the feet
--------------------------------------------------
The kit's ``events.<TYPE>.limbs`` decides. A type whose limbs include a hand is a hand event and is
only ever given to one of *its* hands (foot limbs listed next to a hand are ignored). A type whose
limbs are only feet is a foot event: one foot → that foot (BASS → RF, HIHATPEDAL → LF); two feet (a
double pedal, ``limbs = ["RF", "LF"]``; or ``params.double_pedal = true`` on a kit whose kick event
names one foot, which then gains the other) → the first listed foot is preferred and the feet
alternate like hands on fast kicks.

Event types are resolved through the kit's aliases; an event whose type the kit cannot play is
dropped ("not in kit"). "Simultaneous" means within :data:`SIMULTANEOUS_S` (1 ms) of the first event
of a group (groups are formed left to right over the time-sorted events).

Polyphony rule (all methods)
----------------------------
Two hands (two feet) play at most two simultaneous notes. When more hand notes start together, the
two with the highest velocity are kept; ties go to the lower MIDI note number, then to the earlier
input position. Each dropped event is reported, e.g. ``"3 hand notes at 12.345 s: kept SNARE, CRASH;
dropped HIHATCLOSED (lowest velocity)"``. The same rule, per foot, applies to the feet (two BASS
notes at once on a single pedal: one is dropped). Two simultaneous hand notes are never dropped when
both hands may play them (which is always the case unless a kit restricts types to one hand).

Methods
-------
``simple`` — algorithm 2.1 exactly: every hand event gets its preferred hand, then for every
triplet of consecutive hand events (e1, e2, e3), in order and in place::

    if hand(e1) == hand(e2) == hand(e3) AND (Time(e2) - Time(e1) <= minTimeGap(type(e1))
                                             OR Time(e3) - Time(e2) <= minTimeGap(type(e3))):
        hand(e2) := otherHand(hand(e2))

The printed pseudo-code has no brackets; read with the usual precedence (AND before OR) it would
flip e2 whenever the second gap is short, even when the three hands differ. The layout (both time
tests indented under AND) shows the intended grouping, which is what is implemented:
``same AND (gap12 OR gap23)``. Afterwards, two simultaneous events on the same hand: the second one
(input order) moves to the other hand (the paper would delete it). A flip to a hand that the kit
does not list for the type is skipped. Known flaws, kept on purpose because they are the paper's
(and tested): a fast HIHATOPEN–RIDE–HIHATOPEN gives the RIDE to the left hand (arms crossed), and
the last note of an even-length single-stroke roll repeats the hand of the note before it (the
rule never changes the last event).

``pairwise`` — section 3.1 exactly: for consecutive hand events [e1, e2] with Δt = Time(e2) -
Time(e1) (Δt = 0 for simultaneous ones, so pair() alone decides)::

    hand(e1) = ρ^Δt ·  pair(e1, e2)  + (1 - ρ^Δt) · defaultHand(e1)
    hand(e2) = ρ^Δt · -pair(e1, e2)  + (1 - ρ^Δt) · defaultHand(e2)

Every event gets a value from the pair before it and from the pair after it; the (one or two) values
are averaged and the sign gives the hand (negative → left, 0 → preferred hand). Should two
simultaneous events still share a hand, they get opposite hands ordered by pair(a, b) (< 0: a left;
> 0: a right; 0: the lower averaged value goes left, then input order). Section 3.1 replaces only
phase 1 (default hands) of algorithm 2.1: phase 2, the triplet alternation rule above, then runs
unchanged (without it a single-stroke roll, pair(SNARE, SNARE) = 0, would be all left-handed), so
the even-roll end effect above is shared. The rule never puts a split simultaneous pair back on
one hand, since it only flips the middle one of three events on the same hand.

``optimal`` — beyond the paper: the assignment with the lowest total cost over the whole song, found
exactly by dynamic programming (a shortest path through a layered graph, one layer per group of
simultaneous notes). A group of two hand notes is one step in which both assignments are tried.

*State* after a group: (the hand that played the group's last note, where the *other* hand is). The
other hand's position is the index of the last note it played, kept as a lag 1..M behind the
current note, or — once it lies more than H seconds back, where no time-dependent cost can reach
it any more — only its event type (K types + "not played yet"). So there are 2·(M + K + 1) states,
M being the largest number of hand notes within H seconds (H = the longest time a move may need,
see REQ below; M is capped at :data:`MAX_LAG`, beyond which the method becomes a Viterbi
approximation that keeps, per type, the best path's time). This is exact: two paths only merge when
their futures cost the same. Run time is O(n · (M + K)), vectorised over the states with numpy.

*Cost* (constants below; ρ = ``kit.params.rho``; p(X) = the world hit point of type X, see
:func:`hit_point`; all per note or per step, summed over the song; notes of one group count at the
group's time):

* travel, for each hand moving from its last note a (time ta) to its next note b (time tb), with
  d = |p(b) - p(a)| and dt = tb - ta::

      W_MOVE · d  +  [dt < REQ(a, b)] · (W_TOO_FAST + W_SPEED · (REQ(a, b) / dt - 1))
      REQ(a, b) = max(minTimeGap(b), d / V_MAX)

  i.e. a hand cannot repeat a stroke faster than the type's minTimeGap, and cannot travel faster
  than V_MAX (m/s); breaking either is a hard step (W_TOO_FAST) plus a penalty that grows with the
  excess. A hand's first note costs nothing to reach.
* preferred hand: W_PREF for each note on its non-preferred hand (a hand a type does not list is
  forbidden: infinite cost).
* pair preferences: for consecutive notes (consecutive groups, or the two notes of one group, with
  Δt = 0) ``W_PAIR · ρ^Δt · mismatch``, with p = pair(e1, e2), s = -1 left / +1 right and
  ``mismatch = (|s1 - p| + |s2 + p|) / 4 - (1 - |p|) / 2`` — the distance of the hands chosen from
  the pairwise targets of section 3.1, less its least possible value, so it lies in [0, |p|]:
  0 when the preference is followed or p = 0 ("don't care"), |p|/2 for both notes on one hand,
  |p| for the opposite hands. Between two groups the mean over the note pairs is used.
* arm crossing: after every step, ``W_CROSS · max(0, x_L - x_R - CROSS_MARGIN)`` (metres), where
  x_L, x_R are the +X (drummer's right) coordinates of the hit points each hand played last. The
  standard rock groove — right hand on the hi-hat at -X, left hand on the snare — crosses by about
  0.22 m on the rock kit, inside the 0.35 m margin, so it costs nothing, while the left hand on the
  ride with the right on the hi-hat (0.95 m) is expensive. The margin is needed: the crossing is
  charged at every step while the left hand rests on the snare, so with no margin the optimum has
  the left hand jump to the hi-hat after every backbeat to uncross (tested).

The feet use the same search when some foot event can go to either foot (a double pedal): the
travel cost with V_FOOT_MAX and a fixed :data:`FOOT_SWITCH_DIST` between different foot event types,
the preferred foot cost, no pair or crossing terms. ``Assignment.cost`` is the total (hands + feet
searches); feet with a single choice each are assigned directly and add nothing. ``simple`` and
``pairwise`` give a double-pedal kick to the preferred foot unless the previous note on that foot is
less than the type's minTimeGap ago (then the other foot, when free).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .events import DrumEvent
from .kit import Kit

METHODS = ("simple", "pairwise", "optimal")
SIMULTANEOUS_S = 1e-3          # notes within 1 ms of a group's first note are simultaneous

# ---- optimal: cost weights (one unit = one note on its non-preferred hand) ----------------------
W_PREF = 1.0                   # per note played by the non-preferred hand
W_PAIR = 1.0                   # × ρ^Δt × mismatch with pair(a, b) (mismatch in [0, 1])
W_CROSS = 3.0                  # per metre that the left hand is right of the right hand beyond...
CROSS_MARGIN = 0.35            # ... this margin, metres (hi-hat/snare groove: ~0.22 m, free)
W_MOVE = 0.5                   # per metre a hand travels between its notes
V_MAX = 3.0                    # m/s a hand travels comfortably between drums
W_TOO_FAST = 3.0               # step cost when a hand repeats faster than minTimeGap or V_MAX allows
W_SPEED = 5.0                  # × (required time / available time - 1) on top of W_TOO_FAST
FOOT_SWITCH_DIST = 0.25        # "distance" between two different foot event types (pedals), metres
V_FOOT_MAX = 1.5               # m/s a foot moves between pedals
MAX_LAG = 64                   # cap on the remembered lag of the other hand (exactness limit)
DP_CHUNK = 512                 # groups whose state-independent costs are computed together, at most ...
DP_CHUNK_FLOATS = 15 * 1024    # ... and fewer, so that no chunk array holds more numbers than this
                               # (numpy maps arrays over 128 KiB afresh, page faults and all)

HAND_NAMES = ("L", "R")        # limb index 0 = left, 1 = right
FOOT_NAMES = ("LF", "RF")


@dataclass(frozen=True)
class Assignment:
    """The limb of every input event (input order) and what was dropped."""

    limbs: tuple[str | None, ...]          # "L", "R", "LF", "RF", or None if dropped
    dropped: tuple[tuple[int, str], ...]   # (event index, one-line reason)
    cost: float = 0.0                      # optimal: total cost; others 0


@dataclass(slots=True)
class _Ev:
    index: int                  # position in the input
    time: float
    type: str
    vel: float
    note: int
    allowed: tuple[int, ...]    # limb indices (0 left, 1 right) this event may use
    pref: int                   # preferred limb index
    mtg: float                  # minTimeGap of its type


# ------------------------------------------------------------------------------------------------
def assign_limbs(events: Sequence[DrumEvent], kit: Kit, method: str = "optimal") -> Assignment:
    """Assign every event to a limb with ``method`` ("simple", "pairwise" or "optimal")."""
    if method not in METHODS:
        raise ValueError(f"unknown hand assignment method {method!r} (known: {', '.join(METHODS)})")
    limbs: list[str | None] = [None] * len(events)
    dropped: list[tuple[int, str]] = []
    hands: list[_Ev] = []
    feet: list[_Ev] = []
    kinds: dict[str, tuple] = {}   # event type → (kit type or None, is a hand event, allowed, pref, minTimeGap)
    for i, e in enumerate(events):
        kind = kinds.get(e.type)
        if kind is None:
            t = kit.resolve(e.type)
            kind = kinds[e.type] = (t, False, (), 0, 0.0) if t is None else (
                t, *_limb_options(kit, t), float(kit.events[t].min_time_gap))
        t, is_hand, allowed, pref, mtg = kind
        if not allowed:
            dropped.append((i, f"{e.type} at {e.time_s:.3f} s: not in kit {kit.name!r}" if t is None else
                            f"{t} at {e.time_s:.3f} s: the kit gives it no limbs"))
            continue
        (hands if is_hand else feet).append(_Ev(i, float(e.time_s), t, float(e.velocity01), int(e.note),
                                                allowed, pref, mtg))
    for evs in (hands, feet):
        times = [ev.time for ev in evs]
        if not all(map(operator.le, times, times[1:])):   # (input order is time order, as a rule)
            evs.sort(key=lambda x: (x.time, x.index))

    cost = 0.0
    hand_groups = _polyphony(hands, "hand", HAND_NAMES, dropped)
    if hand_groups:
        if method == "simple":
            hl = _simple(hand_groups)
        elif method == "pairwise":
            hl = _pairwise(hand_groups, kit)
        else:
            hl, c = _optimal(hand_groups, _hand_tables(kit), kit.params.rho, W_PAIR)
            cost += c
        for ev, h in zip((ev for g in hand_groups for ev in g), hl):
            limbs[ev.index] = HAND_NAMES[h]

    foot_groups = _polyphony(feet, "foot", FOOT_NAMES, dropped)
    if foot_groups:
        choice = any(len(ev.allowed) > 1 for g in foot_groups for ev in g)
        if method == "optimal" and choice:
            fl, c = _optimal(foot_groups, _foot_tables(kit), kit.params.rho, 0.0)
            cost += c
        else:
            fl = _feet_greedy(foot_groups)
        for ev, f in zip((ev for g in foot_groups for ev in g), fl):
            limbs[ev.index] = FOOT_NAMES[f]

    dropped.sort()
    return Assignment(tuple(limbs), tuple(dropped), float(cost))


def _limb_options(kit: Kit, t: str) -> tuple[bool, tuple[int, ...], int]:
    """(is a hand event, allowed limb indices in preference order, preferred limb index)."""
    spec = kit.events[t]
    hand = [HAND_NAMES.index(x) for x in spec.limbs if x in HAND_NAMES]
    if hand:
        pref = 0 if spec.hand < 0 else 1
        if pref not in hand:
            pref = hand[0]
        return True, tuple(dict.fromkeys(hand)), pref
    foot = [FOOT_NAMES.index(x) for x in spec.limbs if x in FOOT_NAMES]
    foot = list(dict.fromkeys(foot))
    if not foot:
        return False, (), 0
    if (kit.params.double_pedal and len(foot) == 1 and spec.piece in kit.pieces
            and kit.pieces[spec.piece].kind == "kick"):
        foot.append(1 - foot[0])
    return False, tuple(foot), foot[0]


# ---- grouping and the polyphony rule ------------------------------------------------------------
def _groups(evs: list[_Ev]) -> list[list[_Ev]]:
    out: list[list[_Ev]] = []
    for ev in evs:
        if out and ev.time - out[-1][0].time <= SIMULTANEOUS_S + 1e-12:
            out[-1].append(ev)
        else:
            out.append([ev])
    return out


def _feasible(group: list[_Ev]) -> bool:
    if len(group) == 1:
        return bool(group[0].allowed)
    if len(group) == 2:
        a, b = group
        return any(x != y for x in a.allowed for y in b.allowed)
    return False


def _polyphony(evs: list[_Ev], kind: str, names: tuple[str, str], dropped: list) -> list[list[_Ev]]:
    """Groups of simultaneous events, at most two each and playable by two different limbs."""
    out = []
    for g in _groups(evs):
        if len(g) == 1 or (len(g) == 2 and _feasible(g)):   # (a single event has its limbs)
            out.append(g)
            continue
        ranked = sorted(g, key=lambda x: (-x.vel, x.note, x.index))
        kept: list[_Ev] = []
        rejected: list[tuple[_Ev, str]] = []
        for ev in ranked:
            trial = kept + [ev]
            if len(trial) <= 2 and _feasible(trial):
                kept = trial
            elif len(kept) >= 2:
                rejected.append((ev, None))
            else:
                only = "/".join(names[i] for i in ev.allowed)
                rejected.append((ev, f"only {only} can play it and it is taken"))
        kept.sort(key=lambda x: x.index)
        weakest = min(kept, key=lambda x: (-x.vel, x.note, x.index))
        for ev, why in rejected:
            if why is None:
                if ev.vel < weakest.vel:
                    why = "lowest velocity"
                elif ev.note > weakest.note:
                    why = "velocity tie, higher note number"
                else:
                    why = "velocity and note tie, later in the input"
            dropped.append((ev.index, f"{len(g)} {kind} notes at {g[0].time:.3f} s: kept "
                            f"{', '.join(k.type for k in kept)}; dropped {ev.type} ({why})"))
        out.append(sorted(kept, key=lambda x: x.index))
    return out


def _flat(groups):
    evs = [ev for g in groups for ev in g]
    gid = [k for k, g in enumerate(groups) for _ in g]
    return evs, gid


# ---- simple (algorithm 2.1) ---------------------------------------------------------------------
def _alternate(evs: list[_Ev], h: list[int]) -> None:
    """Phase 2 of algorithm 2.1, in place: hand(e1)=hand(e2)=hand(e3) AND (gap12 OR gap23)."""
    for k in range(1, len(evs) - 1):
        e1, e2, e3 = evs[k - 1], evs[k], evs[k + 1]
        if h[k - 1] == h[k] == h[k + 1] and (e2.time - e1.time <= e1.mtg or e3.time - e2.time <= e3.mtg):
            if 1 - h[k] in e2.allowed:
                h[k] = 1 - h[k]


def _split_simultaneous(groups, h: list[int], order=None) -> None:
    """Two simultaneous events on one hand: the second (or per ``order``) takes the other hand."""
    k = 0
    for g in groups:
        if len(g) == 2 and h[k] == h[k + 1]:
            first_left = order(k, g) if order else None
            if first_left is None:  # keep the first, move the second
                want = (h[k], 1 - h[k])
            else:
                want = (0, 1) if first_left else (1, 0)
            if want[0] not in g[0].allowed or want[1] not in g[1].allowed:
                want = (want[1], want[0])
            h[k], h[k + 1] = want
        k += len(g)


def _simple(groups) -> list[int]:
    evs, _ = _flat(groups)
    h = [ev.pref for ev in evs]
    _alternate(evs, h)
    _split_simultaneous(groups, h)
    return h


# ---- pairwise (section 3.1) ---------------------------------------------------------------------
def _pairwise(groups, kit: Kit) -> list[int]:
    evs, gid = _flat(groups)
    rho = kit.params.rho
    n = len(evs)
    default = [float(kit.events[ev.type].hand) for ev in evs]
    acc = [0.0] * n
    cnt = [0] * n
    for k in range(n - 1):
        dt = 0.0 if gid[k] == gid[k + 1] else evs[k + 1].time - evs[k].time
        w = rho ** dt
        p = kit.pair(evs[k].type, evs[k + 1].type)
        acc[k] += w * p + (1 - w) * default[k]
        acc[k + 1] += w * -p + (1 - w) * default[k + 1]
        cnt[k] += 1
        cnt[k + 1] += 1
    value = [acc[k] / cnt[k] if cnt[k] else default[k] for k in range(n)]
    h = []
    for ev, v in zip(evs, value):
        x = 0 if v < 0 else 1 if v > 0 else ev.pref
        h.append(x if x in ev.allowed else ev.allowed[0])

    def order(k, g):
        p = kit.pair(g[0].type, g[1].type)
        if p != 0:
            return p < 0
        if value[k] != value[k + 1]:
            return value[k] < value[k + 1]
        return None

    _split_simultaneous(groups, h, order)
    _alternate(evs, h)
    return h


# ---- feet for simple / pairwise -----------------------------------------------------------------
def _feet_greedy(groups) -> list[int]:
    last = [-math.inf, -math.inf]
    out = []
    for g in groups:
        if len(g) == 1:  # as below, when no other foot is taken
            ev = g[0]
            f = ev.pref if ev.pref in ev.allowed else ev.allowed[0]
            if ev.time - last[f] < ev.mtg:
                rest = [x for x in ev.allowed if x != f and ev.time - last[x] >= ev.mtg]
                if rest:
                    f = rest[0]
            last[f] = ev.time
            out.append(f)
            continue
        used: dict[int, int] = {}
        for j in sorted(range(len(g)), key=lambda j: len(g[j].allowed)):  # forced feet first
            ev = g[j]
            free = [f for f in ev.allowed if f not in used.values()]
            f = ev.pref if ev.pref in free else free[0]
            if ev.time - last[f] < ev.mtg:
                rest = [x for x in free if x != f and ev.time - last[x] >= ev.mtg]
                if rest:
                    f = rest[0]
            used[j] = f
        for j, ev in enumerate(g):
            last[used[j]] = ev.time
            out.append(used[j])
    return out


# ---- optimal: cost tables -----------------------------------------------------------------------
@dataclass
class _Tables:
    index: dict[str, int]       # event type → 0..K-1; K = "not played yet"
    D: np.ndarray               # (K+1, K+1) travel distance, metres
    REQ: np.ndarray             # (K+1, K+1) least time a limb needs from a to b, s
    PF: np.ndarray              # (K+1, 2) preferred-limb cost (inf: limb not allowed)
    CR: np.ndarray              # (K+1, K+1) crossing cost [left limb's type, right limb's type]
    PM: list                    # K × K pair(a, b)


def hit_point(kit: Kit, event_type: str) -> np.ndarray:
    """World hit point of an event type (``kit.hit_point`` when the kit has it)."""
    hp = getattr(kit, "hit_point", None)
    if callable(hp):
        return np.asarray(hp(event_type), dtype=np.float64)
    m = kit.piece_world(kit.events[event_type].piece)
    return m[:3, :3] @ kit.hit_local(event_type) + m[:3, 3]


def _base_tables(kit: Kit, hands: bool):
    types = list(kit.event_types)
    K = len(types)
    PF = np.full((K + 1, 2), np.inf)
    PF[K] = 0.0
    mtg = np.zeros(K + 1)
    for k, t in enumerate(types):
        is_hand, allowed, pref = _limb_options(kit, t)
        mtg[k] = kit.events[t].min_time_gap
        if is_hand == hands:
            for x in allowed:
                PF[k, x] = 0.0 if x == pref else W_PREF
    return types, K, PF, mtg


def _hand_tables(kit: Kit) -> _Tables:
    types, K, PF, mtg = _base_tables(kit, True)
    P = np.zeros((K + 1, 3))
    for k, t in enumerate(types):
        P[k] = hit_point(kit, t)
    D = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=-1)
    D[K, :] = D[:, K] = 0.0
    REQ = np.maximum(mtg[None, :], D / V_MAX)
    REQ[K, :] = REQ[:, K] = 0.0
    x = P[:, 0]
    CR = W_CROSS * np.maximum(0.0, x[:, None] - x[None, :] - CROSS_MARGIN)
    CR[K, :] = CR[:, K] = 0.0
    PM = [[kit.pair(a, b) for b in types] for a in types]
    return _Tables({t: k for k, t in enumerate(types)}, D, REQ, PF, CR, PM)


def _foot_tables(kit: Kit) -> _Tables:
    types, K, PF, mtg = _base_tables(kit, False)
    D = np.full((K + 1, K + 1), FOOT_SWITCH_DIST)
    np.fill_diagonal(D, 0.0)
    D[K, :] = D[:, K] = 0.0
    REQ = np.maximum(mtg[None, :], D / V_FOOT_MAX)
    REQ[K, :] = REQ[:, K] = 0.0
    CR = np.zeros((K + 1, K + 1))
    PM = [[0.0] * K for _ in range(K)]
    return _Tables({t: k for k, t in enumerate(types)}, D, REQ, PF, CR, PM)


# ---- optimal: the dynamic programme -------------------------------------------------------------
def _mismatch(p: float, s1: float, s2: float) -> float:
    """Distance of hands s1, s2 (-1 left, +1 right) from the pair targets (p, -p), in [0, |p|]."""
    return (abs(s1 - p) + abs(s2 + p)) * 0.25 - (1.0 - abs(p)) * 0.5


def _optimal(groups, tb: _Tables, rho: float, w_pair: float) -> tuple[list[int], float]:
    """Exact minimum-cost limb assignment of groups of ≤ 2 simultaneous events (see module doc).

    The costs of all states, C (2, P), are carried from group to group. A one-note group (the usual
    case) is a handful of whole-array operations on C: every term that does not depend on the state
    (travel, pair, preferred-hand and crossing costs) comes precomputed, per chunk of groups, from
    :func:`_single_terms`, already broadcast to C's shape. A two-note group is worked out directly.
    """
    D, REQ, PF, CR, PM = tb.D, tb.REQ, tb.PF, tb.CR, tb.PM
    K1 = D.shape[0]
    NONE = K1 - 1
    evs, _ = _flat(groups)
    n, G = len(evs), len(groups)
    sizes = [len(g) for g in groups]
    ty = np.array([tb.index[ev.type] for ev in evs], dtype=np.int64)
    gtl = [g[0].time for g in groups]
    gt = np.array(gtl)
    t = np.repeat(gt, sizes)                        # every event at its group's time
    starts = np.cumsum([0] + sizes[:-1])

    # M: most events within the longest move time H (exactness of the lag window)
    H = float(REQ.max())
    first = np.searchsorted(t, t - H, side="right")
    M = int(min(MAX_LAG, max(2, int((np.arange(n) - first + 1).max()) + 1)))
    P = M + K1
    tyP = np.concatenate([np.full(M, NONE, dtype=np.int64), ty])
    tP = np.concatenate([np.full(M, -np.inf), t])

    inf = np.inf
    C = np.full((2, P), inf)
    C_next, C_other = np.empty_like(C), np.empty_like(C)   # work arrays of the one-note step
    OT = np.empty(P, dtype=np.int64)
    OT[M:] = np.arange(K1)
    OTIME = np.full((2, P), -inf)
    pred = [(0, 0)] * G     # per group and hand that played its last note: the state it came from
    merged: dict[tuple[int, int], int] = {}  # (group, hand) → the type whose state took lag M there
    tyl = ty.tolist()
    sgn = (-1.0, 1.0)
    use_pair = w_pair > 0.0
    chunk = max(16, min(DP_CHUNK, DP_CHUNK_FLOATS // (2 * P)))   # groups per (groups, 2, P) array
    chunk_start = chunk_end = 0

    K = K1 - 1   # mismatch of the pair (a, b) played by hands (la, lb): MM[a, b, la, lb]
    PMa = np.array(PM, dtype=np.float64).reshape(K, K)[:, :, None, None]
    s = np.array(sgn)
    MMa = (np.abs(s[:, None] - PMa) + np.abs(s[None, :] + PMa)) * 0.25 - (1.0 - np.abs(PMa)) * 0.5
    MM = MMa.tolist()
    REQ_to, MOVE_to = REQ.T.copy(), (W_MOVE * D).T.copy()    # row b: from every type to b
    step = dict(starts=starts, sizes=np.array(sizes), ty=ty, tyP=tyP, tP=tP, gt=gt, M=M, PF=PF, CR=CR,
                CRT=CR.T.copy(), REQ_to=REQ_to, MOVE_to=MOVE_to, MM=MMa, rho=rho, w_pair=w_pair)

    def travel1(a, b, dt):
        r = REQ[a, b]
        c = W_MOVE * D[a, b]
        return c + (W_TOO_FAST + W_SPEED * (r / dt - 1.0)) if dt < r else c

    def travel_vec(b, dt, types):  # dt > 0 everywhere (inf for "not played yet")
        return _travel_from(MOVE_to[b].take(types), REQ_to[b].take(types), dt)

    def pair_between(prev, new, w):
        """prev/new: lists of (type, limb); mean mismatch × W_PAIR × ρ^Δt."""
        if not use_pair or w < 1e-9:
            return 0.0
        tot = 0.0
        for a, la in prev:
            row = MM[a]
            for b, lb in new:
                tot += row[b][la][lb]
        return w_pair * w * tot / (len(prev) * len(new))

    def within(b1, b2, h_new):  # b1 on 1-h_new, b2 on h_new, Δt = 0
        if not use_pair:
            return 0.0
        return w_pair * _mismatch(PM[b1][b2], sgn[1 - h_new], sgn[h_new])

    def cross(l_type, r_type):
        return CR[l_type, r_type]

    # first group
    if sizes[0] == 1:
        b = tyl[0]
        C[0, M + NONE] = PF[b, 0]
        C[1, M + NONE] = PF[b, 1]
    else:
        b1, b2 = tyl[0], tyl[1]
        for hn in (0, 1):
            c = PF[b2, hn] + PF[b1, 1 - hn] + within(b1, b2, hn)
            c += cross(b2, b1) if hn == 0 else cross(b1, b2)
            C[hn, 0] = c

    t_types = -inf       # the latest time a type state holds (OTIME[:, M:]); H before now, no penalty is left
    for g in range(1, G):
        if sizes[g] == 1:
            if g >= chunk_end:  # the state-independent terms of the next groups, all at once
                chunk_start, chunk_end = g, min(G, g + chunk)
                travel, other, same, leave_k, leave_t = _single_terms(chunk_start, chunk_end, **step)
            j = g - chunk_start
            # the other hand plays the note: it travels from where the state says it is
            np.add(C, travel[j], out=C_other)
            tp = gtl[g]
            if tp - t_types < H:  # some type state is recent enough for a penalty (the lag cap)
                C_other[:, M:] = C[:, M:] + travel_vec(tyl[starts[g]], tp - OTIME[:, M:], np.arange(K1))
            np.add(C_other, other[j], out=C_other)
            i1, i0 = C_other.argmin(axis=1).tolist()
            # the same hand plays it: the other hand's last note is one more behind
            np.add(C, same[j], out=C_next)
            last = C_next.item(0, M - 1), C_next.item(1, M - 1)
            C_next[:, 1:M] = C_next[:, :M - 1]
            C_next[0, 0] = C_other.item(1, i0)
            C_next[1, 0] = C_other.item(0, i1)
            pred[g] = (P + i0, i1)
            k = leave_k[j]    # the type of the note that leaves the lag window (to lag M)
            if k != NONE:
                col = M + k
                for h in (0, 1):
                    if last[h] < C_next.item(h, col):
                        C_next[h, col] = last[h]
                        OTIME[h, col] = leave_t[j]
                        t_types = max(t_types, leave_t[j])
                        merged[g, h] = k
            C, C_next = C_next, C
        else:
            ps, pn = int(starts[g - 1]), sizes[g - 1]
            el = ps + pn - 1
            a, ta = tyl[el], gt[g - 1]
            s, tp = int(starts[g]), gt[g]
            dt_same = tp - ta
            w = rho ** dt_same
            if pn == 1:
                prev_of = lambda h: [(a, h)]  # noqa: E731
            else:
                pa = tyl[el - 1]
                prev_of = lambda h: [(pa, 1 - h), (a, h)]  # noqa: E731
            OT[:M] = tyP[el:el + M][::-1]
            OTIME[:, :M] = tP[el:el + M][::-1]
            dt_o = tp - OTIME
            b1, b2 = tyl[s], tyl[s + 1]
            ts1, ts2 = travel1(a, b1, dt_same), travel1(a, b2, dt_same)
            tr1, tr2 = travel_vec(b1, dt_o, OT), travel_vec(b2, dt_o, OT)
            newC = np.full_like(C, inf)
            came = []
            for hn in (0, 1):
                fixed = PF[b2, hn] + PF[b1, 1 - hn] + within(b1, b2, hn)
                fixed += cross(b2, b1) if hn == 0 else cross(b1, b2)
                new = [(b1, 1 - hn), (b2, hn)]
                cand = np.empty((2, P))
                for h in (0, 1):
                    if h == hn:
                        cand[h] = C[h] + ts2 + tr1[h]
                    else:
                        cand[h] = C[h] + ts1 + tr2[h]
                    cand[h] += fixed + pair_between(prev_of(h), new, w)
                i = int(cand.argmin())
                newC[hn, 0] = cand.flat[i]
                came.append(i)
            pred[g] = tuple(came)
            C = newC

    best = int(C.argmin())
    total = float(C.flat[best])
    if not math.isfinite(total):  # cannot happen: every group was checked to be playable
        raise RuntimeError("no feasible limb assignment")
    h, p = divmod(best, P)
    limb = [0] * n
    for g in range(G - 1, -1, -1):
        s, nn = int(starts[g]), sizes[g]
        if nn == 1:
            limb[s] = h
        else:
            limb[s + 1] = h
            limb[s] = 1 - h
        if g == 0:
            break
        if p == 0:
            h, p = divmod(pred[g][h], P)
        elif p < M:
            p -= 1
        elif merged.get((g, h)) == p - M:
            p = M - 1
    return limb, total


def _travel_from(move: np.ndarray, req: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Travel cost of notes ``dt`` seconds after the notes they move from (any matching shapes):
    ``move`` (W_MOVE · distance) plus the penalty when dt is shorter than ``req`` (s)."""
    return move + np.where(dt < req, W_TOO_FAST + W_SPEED * (req / dt - 1.0), 0.0)


def _single_terms(g0, g1, *, starts, sizes, ty, tyP, tP, gt, M, PF, CR, CRT, REQ_to, MOVE_to, MM, rho,
                  w_pair):
    """The cost terms of groups g0 … g1-1 that do not depend on the search's state, as if each were one
    note (b = its first), for every state (2 hands × P = M + K + 1 positions of the other hand):

    travel : (N, 2, P) the other hand's travel to b, from the note a lag state remembers (lag 1 … M) or, for
             a type state, from that type long enough ago for no penalty
    other  : (N, 2, P) its preferred-hand, pair and crossing costs (per hand that played the previous note)
    same   : (N, 2, P) the same hand's travel, preferred-hand, pair and crossing costs
    leave_k, leave_t : (N,) lists, type and time of the note that leaves the lag window (to lag M)

    Each number is the sum that a step-by-step evaluation gives, term by term in the same order, so
    the search's result does not depend on the chunking.
    """
    N, K1 = g1 - g0, MOVE_to.shape[0]
    P = M + K1
    el = starts[g0:g1] - 1                                  # each previous group's last note
    a, b = ty[el], ty[el + 1]
    tg = gt[g0:g1]
    dt = tg - gt[g0 - 1:g1 - 1]
    window = el[:, None] + np.arange(M - 1, -1, -1)         # lag 1 … M, as indices into tyP / tP
    ab = (b * K1)[:, None] + tyP[window]                    # (from, b) pairs, into the (K1, K1) tables

    travel = np.empty((N, 2, P))
    travel[:, :, :M] = _travel_from(MOVE_to.take(ab), REQ_to.take(ab), tg[:, None] - tP[window])[:, None]
    travel[:, :, M:] = MOVE_to[b][:, None]

    # pair(prev, b) per hand h of the previous group's last note and hand x of b: pair[:, h, x]
    if w_pair > 0.0:
        w = np.array([rho ** d for d in dt.tolist()])
        tot = MM[a, b]
        two = sizes[g0 - 1:g1 - 1] == 2                  # a previous group of two: (its first, 1-h) too
        if two.any():
            tot = np.where(two[:, None, None], MM[ty[el - 1], b][:, ::-1] + tot, tot)
        pair = w_pair * w[:, None, None] * tot / np.where(two, 2.0, 1.0)[:, None, None]
        pair[w < 1e-9] = 0.0
    else:
        pair = np.zeros((N, 2, 2))

    PFb = PF[b]
    ts = _travel_from(MOVE_to[b, a], REQ_to[b, a], dt)      # the same hand, from a to b
    fixed = ts[:, None] + PFb + pair[:, (0, 1), (0, 1)]
    same = np.empty((N, 2, P))                              # + crossing: b by hand 0 (1) vs the other's note
    np.add(fixed[:, :1], CR.take(ab), out=same[:, 0, :M])
    np.add(fixed[:, 1:], CRT.take(ab), out=same[:, 1, :M])
    np.add(fixed[:, :1], CR[b], out=same[:, 0, M:])
    np.add(fixed[:, 1:], CRT[b], out=same[:, 1, M:])
    other = np.empty((N, 2, P))
    other[:] = (PFb[:, ::-1] + pair[:, (0, 1), (1, 0)] + np.stack([CR[a, b], CR[b, a]], axis=1))[:, :, None]
    return travel, other, same, tyP[el].tolist(), tP[el].tolist()


# ---- scoring any assignment with the optimal method's cost ------------------------------------
def score(events: Sequence[DrumEvent], kit: Kit, limbs: Sequence[str | None]) -> float:
    """The ``optimal`` method's cost of a given assignment (``Assignment.limbs``), computed directly.

    Events with limb None are ignored. Hands are always scored; feet only when some foot event could
    go to either foot (as in :func:`assign_limbs`). Used by the tests (against brute force) and by
    ``bench/hands.py`` (optimal vs. pairwise).
    """
    hands: list[tuple[_Ev, int]] = []
    feet: list[tuple[_Ev, int]] = []
    for i, (e, name) in enumerate(zip(events, limbs)):
        if name is None:
            continue
        t = kit.resolve(e.type)
        is_hand, allowed, pref = _limb_options(kit, t)
        ev = _Ev(i, float(e.time_s), t, float(e.velocity01), int(e.note), allowed, pref,
                 float(kit.events[t].min_time_gap))
        if name in HAND_NAMES:
            hands.append((ev, HAND_NAMES.index(name)))
        else:
            feet.append((ev, FOOT_NAMES.index(name)))
    total = _score(hands, _hand_tables(kit), kit.params.rho, W_PAIR)
    if any(len(ev.allowed) > 1 for ev, _ in feet):
        total += _score(feet, _foot_tables(kit), kit.params.rho, 0.0)
    return total


def _score(pairs: list[tuple[_Ev, int]], tb: _Tables, rho: float, w_pair: float) -> float:
    pairs = sorted(pairs, key=lambda x: (x[0].time, x[0].index))
    K = tb.D.shape[0] - 1
    groups = _groups([ev for ev, _ in pairs])
    limb_of = {ev.index: x for ev, x in pairs}
    last = [(K, -math.inf), (K, -math.inf)]    # per limb: (type index, time)
    total = 0.0
    prev: list[tuple[int, int]] | None = None
    prev_t = 0.0
    for g in groups:
        tg = g[0].time
        cur = [(tb.index[ev.type], limb_of[ev.index]) for ev in g]
        if len({x for _, x in cur}) != len(cur):
            return math.inf
        for b, x in cur:
            a, ta = last[x]
            dt = tg - ta
            r = tb.REQ[a, b]
            total += tb.PF[b, x] + W_MOVE * tb.D[a, b]
            if dt < r:
                total += W_TOO_FAST + W_SPEED * (r / dt - 1.0)
        if w_pair > 0:
            if len(cur) == 2:
                (b1, x1), (b2, x2) = cur
                total += w_pair * _mismatch(tb.PM[b1][b2], 2 * x1 - 1, 2 * x2 - 1)
            if prev is not None:
                w = rho ** (tg - prev_t)
                acc = 0.0
                for a, xa in prev:
                    for b, xb in cur:
                        acc += _mismatch(tb.PM[a][b], 2 * xa - 1, 2 * xb - 1)
                if w >= 1e-9:
                    total += w_pair * w * acc / (len(prev) * len(cur))
        for b, x in cur:
            last[x] = (b, tg)
        total += tb.CR[last[0][0], last[1][0]]
        prev, prev_t = cur, tg
    return float(total)
