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
LIMB_SIGN = (-1.0, 1.0)        # limb index → its side s in the pair terms (left -1, right +1)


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
    # event type → (kit type or None, is a hand event, allowed, pref, minTimeGap)
    kinds: dict[str, tuple] = {}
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
@dataclass(frozen=True)
class _Tables:
    """The kit's cost tables over its K event types (0 … K-1) and "not played yet" (K), for hands or feet.

    index    : event type → 0 … K-1
    dist     : (K+1, K+1) float64 metres, how far a limb travels from type a (row) to type b (column);
               0 to and from "not played yet"
    min_time : (K+1, K+1) float64 s, REQ(a, b) = max(minTimeGap(b), dist / V_MAX): the least time the
               limb needs from a to b (0 to and from "not played yet")
    pref     : (K+1, 2) float64, preferred-limb cost of b on limb 0 (left) / 1 (right): 0, W_PREF, or inf
               where the kit does not let that limb play b
    cross    : (K+1, K+1) float64, crossing cost [left limb's last type, right limb's last type]
    pair     : K × K nested list, pair(a, b) in [-1, 1] (all 0 for the feet)
    """

    index: dict[str, int]
    dist: np.ndarray
    min_time: np.ndarray
    pref: np.ndarray
    cross: np.ndarray
    pair: list


def hit_point(kit: Kit, event_type: str) -> np.ndarray:
    """World hit point of an event type (``kit.hit_point`` when the kit has it)."""
    hp = getattr(kit, "hit_point", None)
    if callable(hp):
        return np.asarray(hp(event_type), dtype=np.float64)
    m = kit.piece_world(kit.events[event_type].piece)
    return m[:3, :3] @ kit.hit_local(event_type) + m[:3, 3]


def _base_tables(kit: Kit, hands: bool):
    """(types, K, preferred-limb costs (K+1, 2), minTimeGap per type (K+1,) s) of the hand or foot types."""
    types = list(kit.event_types)
    K = len(types)
    pref = np.full((K + 1, 2), np.inf)
    pref[K] = 0.0
    mtg = np.zeros(K + 1)
    for k, t in enumerate(types):
        is_hand, allowed, preferred = _limb_options(kit, t)
        mtg[k] = kit.events[t].min_time_gap
        if is_hand == hands:
            for x in allowed:
                pref[k, x] = 0.0 if x == preferred else W_PREF
    return types, K, pref, mtg


def _hand_tables(kit: Kit) -> _Tables:
    types, K, pref, mtg = _base_tables(kit, True)
    at = np.zeros((K + 1, 3))
    for k, t in enumerate(types):
        at[k] = hit_point(kit, t)
    dist = np.linalg.norm(at[:, None, :] - at[None, :, :], axis=-1)
    dist[K, :] = dist[:, K] = 0.0
    min_time = np.maximum(mtg[None, :], dist / V_MAX)
    min_time[K, :] = min_time[:, K] = 0.0
    x = at[:, 0]
    cross = W_CROSS * np.maximum(0.0, x[:, None] - x[None, :] - CROSS_MARGIN)
    cross[K, :] = cross[:, K] = 0.0
    pair = [[kit.pair(a, b) for b in types] for a in types]
    return _Tables({t: k for k, t in enumerate(types)}, dist, min_time, pref, cross, pair)


def _foot_tables(kit: Kit) -> _Tables:
    types, K, pref, mtg = _base_tables(kit, False)
    dist = np.full((K + 1, K + 1), FOOT_SWITCH_DIST)
    np.fill_diagonal(dist, 0.0)
    dist[K, :] = dist[:, K] = 0.0
    min_time = np.maximum(mtg[None, :], dist / V_FOOT_MAX)
    min_time[K, :] = min_time[:, K] = 0.0
    cross = np.zeros((K + 1, K + 1))
    pair = [[0.0] * K for _ in range(K)]
    return _Tables({t: k for k, t in enumerate(types)}, dist, min_time, pref, cross, pair)


@dataclass(frozen=True)
class _StepCosts:
    """The tables as the search's steps read them (K1 = K + 1 rows, one per type and "not played yet").

    tb          : the tables themselves
    move_to     : (K1, K1) float64, row b: W_MOVE · dist from every type to b
    min_time_to : (K1, K1) float64 s, row b: min_time from every type to b
    cross_t     : (K1, K1) float64, cross transposed ([right limb's type, left limb's type])
    mismatch    : (K, K, 2, 2) float64, the mismatch of pair(a, b) played by limbs (la, lb): [a, b, la, lb]
    mismatch_l  : the same as nested lists (read one number at a time)
    rho, w_pair : ρ of the kit, and W_PAIR (0: no pair terms, the feet)
    """

    tb: _Tables
    move_to: np.ndarray
    min_time_to: np.ndarray
    cross_t: np.ndarray
    mismatch: np.ndarray
    mismatch_l: list
    rho: float
    w_pair: float

    @classmethod
    def of(cls, tb: _Tables, rho: float, w_pair: float) -> "_StepCosts":
        K = tb.dist.shape[0] - 1
        p = np.array(tb.pair, dtype=np.float64).reshape(K, K)[:, :, None, None]
        s = np.array(LIMB_SIGN)
        mismatch = (np.abs(s[:, None] - p) + np.abs(s[None, :] + p)) * 0.25 - (1.0 - np.abs(p)) * 0.5
        return cls(tb, (W_MOVE * tb.dist).T.copy(), tb.min_time.T.copy(), tb.cross.T.copy(), mismatch,
                   mismatch.tolist(), rho, w_pair)


@dataclass(frozen=True)
class _Song:
    """The groups (of ≤ 2 simultaneous notes) as the search walks them: n notes in G groups.

    sizes     : G ints, 1 or 2 notes per group
    starts    : (G,) int64, each group's first note
    types     : (n,) int64, each note's type index; ``type_list``: the same as ints
    times     : (G,) float64 s, each group's time (its first note's); ``time_list``: the same as floats
    lag       : M, how far back the other limb's last note is remembered: lag states 1 … M
    horizon   : H s, the longest time a move may need (the largest min_time): a note further back than
                that costs no time penalty any more, so only its type matters
    lag_types : (M + n,) int64, the notes' types after M "not played yet" entries (lag windows slice it)
    lag_times : (M + n,) float64 s, their times (group times; -inf for the M entries in front)
    none      : K, the type index "not played yet"
    """

    sizes: list[int]
    starts: np.ndarray
    types: np.ndarray
    type_list: list[int]
    times: np.ndarray
    time_list: list[float]
    lag: int
    horizon: float
    lag_types: np.ndarray
    lag_times: np.ndarray
    none: int

    @classmethod
    def of(cls, groups, tb: _Tables) -> "_Song":
        none = tb.dist.shape[0] - 1
        evs, _ = _flat(groups)
        n = len(evs)
        sizes = [len(g) for g in groups]
        types = np.array([tb.index[ev.type] for ev in evs], dtype=np.int64)
        time_list = [g[0].time for g in groups]
        times = np.array(time_list)
        note_times = np.repeat(times, sizes)
        # M: the most notes within the longest move time H (the exactness of the lag window)
        horizon = float(tb.min_time.max())
        first = np.searchsorted(note_times, note_times - horizon, side="right")
        M = int(min(MAX_LAG, max(2, int((np.arange(n) - first + 1).max()) + 1)))
        return cls(sizes, np.cumsum([0] + sizes[:-1]), types, types.tolist(), times, time_list, M, horizon,
                   np.concatenate([np.full(M, none, dtype=np.int64), types]),
                   np.concatenate([np.full(M, -np.inf), note_times]), none)


# ---- optimal: the dynamic programme -------------------------------------------------------------
def _mismatch(p: float, s1: float, s2: float) -> float:
    """Distance of hands s1, s2 (-1 left, +1 right) from the pair targets (p, -p), in [0, |p|]."""
    return (abs(s1 - p) + abs(s2 + p)) * 0.25 - (1.0 - abs(p)) * 0.5


class _Search:
    """The dynamic programme's state after the groups so far, for every state (limb that played the last
    note, where the other limb is) — P = M + K + 1 positions of the other limb: the note ``lag`` 1 … M
    back (index lag - 1), or, further back, only its type k (index M + k; k = K: not played yet).

    cost       : (2, P) float64, the least total cost of each state
    other_time : (2, P) float64 s, when the other limb played the note of each state (the lag states' are
                 filled at each two-note group; a type state's is the latest time a note entered it from
                 the lag window, -inf before)
    types_time : the latest time any type state holds: H after it no type state has a time penalty left
    pred       : per group, per limb that played its last note: the flat state (limb · P + index) of the
                 previous group its best path comes from, for the lag-1 state (other lags shift by one)
    merged     : (group, limb) → the type whose type state took the note leaving the lag window there
    spare, moved : (2, P) work arrays of the one-note step (``spare`` and ``cost`` swap after each)
    """

    def __init__(self, song: _Song, costs: _StepCosts):
        P = song.lag + costs.move_to.shape[0]
        self.cost = np.full((2, P), np.inf)
        self.spare, self.moved = np.empty_like(self.cost), np.empty_like(self.cost)
        self.other_time = np.full((2, P), -np.inf)
        self.types_time = -np.inf
        self.pred = [(0, 0)] * len(song.sizes)
        self.merged: dict[tuple[int, int], int] = {}


def _optimal(groups, tb: _Tables, rho: float, w_pair: float) -> tuple[list[int], float]:
    """Exact minimum-cost limb assignment of groups of ≤ 2 simultaneous events (see module doc).

    The costs of all states (:class:`_Search`) are carried from group to group. A one-note group (the
    usual case) is a handful of whole-array operations on them: every term that does not depend on the
    state (travel, pair, preferred-hand and crossing costs) comes precomputed, per chunk of groups, from
    :func:`_single_terms`, already broadcast to the states' shape. A two-note group is worked out directly.
    Returns the limb of every note (in group order) and the total cost.
    """
    song, costs = _Song.of(groups, tb), _StepCosts.of(tb, rho, w_pair)
    search = _Search(song, costs)
    P = search.cost.shape[1]
    chunk = max(16, min(DP_CHUNK, DP_CHUNK_FLOATS // (2 * P)))   # groups per (groups, 2, P) array
    chunk_start = chunk_end = 0
    _first_group(search, song, costs)
    for g in range(1, len(song.sizes)):
        if song.sizes[g] == 1:
            if g >= chunk_end:  # the state-independent terms of the next groups, all at once
                chunk_start, chunk_end = g, min(len(song.sizes), g + chunk)
                terms = _single_terms(song, costs, chunk_start, chunk_end)
            _one_note_step(search, song, costs, g, terms, g - chunk_start)
        else:
            _two_note_step(search, song, costs, g)
    return _backtrack(search, song)


def _two_note_costs(costs: _StepCosts, b1: int, b2: int, h2: int) -> float:
    """The costs within a group of notes b1, b2 (types) when limb ``h2`` plays b2 and the other b1:
    preferred limbs, the pair term (Δt = 0) and the crossing after it."""
    tb = costs.tb
    c = tb.pref[b2, h2] + tb.pref[b1, 1 - h2] + (
        costs.w_pair * _mismatch(tb.pair[b1][b2], LIMB_SIGN[1 - h2], LIMB_SIGN[h2]) if costs.w_pair > 0.0
        else 0.0)
    c += tb.cross[b2, b1] if h2 == 0 else tb.cross[b1, b2]
    return c


def _first_group(search: _Search, song: _Song, costs: _StepCosts) -> None:
    """The states after the first group: the other limb has not played yet (one note) or played the
    group's first note, lag 1 (two notes)."""
    M, none = song.lag, song.none
    if song.sizes[0] == 1:
        b = song.type_list[0]
        search.cost[0, M + none] = costs.tb.pref[b, 0]
        search.cost[1, M + none] = costs.tb.pref[b, 1]
    else:
        b1, b2 = song.type_list[0], song.type_list[1]
        for h2 in (0, 1):
            search.cost[h2, 0] = _two_note_costs(costs, b1, b2, h2)


def _one_note_step(search: _Search, song: _Song, costs: _StepCosts, g: int, terms: "_Terms",
                   j: int) -> None:
    """Group g, one note b, whose state-independent terms are ``terms``' row j: either limb plays it."""
    C, moved, nxt, M = search.cost, search.moved, search.spare, song.lag
    # the other limb plays the note: it travels from where the state says it is
    np.add(C, terms.travel[j], out=moved)
    tp = song.time_list[g]
    if tp - search.types_time < song.horizon:  # a type state recent enough for a penalty (the lag cap)
        b = song.type_list[song.starts[g]]
        moved[:, M:] = C[:, M:] + _travel_from(costs.move_to[b], costs.min_time_to[b],
                                               tp - search.other_time[:, M:])
    np.add(moved, terms.other[j], out=moved)
    i1, i0 = moved.argmin(axis=1).tolist()
    # the same limb plays it: the other limb's last note is one more behind
    np.add(C, terms.same[j], out=nxt)
    last = nxt.item(0, M - 1), nxt.item(1, M - 1)
    nxt[:, 1:M] = nxt[:, :M - 1]
    nxt[0, 0] = moved.item(1, i0)
    nxt[1, 0] = moved.item(0, i1)
    search.pred[g] = (C.shape[1] + i0, i1)
    k = terms.leave_type[j]    # the type of the note that leaves the lag window (to lag M)
    if k != song.none:
        col = M + k
        for h in (0, 1):
            if last[h] < nxt.item(h, col):
                nxt[h, col] = last[h]
                search.other_time[h, col] = terms.leave_time[j]
                search.types_time = max(search.types_time, terms.leave_time[j])
                search.merged[g, h] = k
    search.cost, search.spare = nxt, C


def _two_note_step(search: _Search, song: _Song, costs: _StepCosts, g: int) -> None:
    """Group g of two notes b1, b2: for each limb h2 to play b2 (the other one b1), the best state before."""
    tb, M, C = costs.tb, song.lag, search.cost
    P = C.shape[1]
    starts, sizes, tyl = song.starts, song.sizes, song.type_list
    last = int(starts[g - 1]) + sizes[g - 1] - 1       # the previous group's last note
    a, ta = tyl[last], song.times[g - 1]
    s, tp = int(starts[g]), song.times[g]
    dt_same = tp - ta
    w = costs.rho ** dt_same
    if sizes[g - 1] == 1:
        prev_of = lambda h: [(a, h)]  # noqa: E731
    else:
        pa = tyl[last - 1]
        prev_of = lambda h: [(pa, 1 - h), (a, h)]  # noqa: E731
    other_type = np.empty(P, dtype=np.int64)
    other_type[:M] = song.lag_types[last:last + M][::-1]
    other_type[M:] = np.arange(P - M)
    search.other_time[:, :M] = song.lag_times[last:last + M][::-1]
    dt_other = tp - search.other_time
    b1, b2 = tyl[s], tyl[s + 1]
    ts1, ts2 = _travel_one(tb, a, b1, dt_same), _travel_one(tb, a, b2, dt_same)
    tr1, tr2 = (_travel_from(costs.move_to[b].take(other_type), costs.min_time_to[b].take(other_type),
                             dt_other) for b in (b1, b2))
    new = np.full_like(C, np.inf)
    came = []
    for h2 in (0, 1):
        fixed = _two_note_costs(costs, b1, b2, h2)
        notes = [(b1, 1 - h2), (b2, h2)]
        cand = np.empty((2, P))
        for h in (0, 1):
            if h == h2:
                cand[h] = C[h] + ts2 + tr1[h]
            else:
                cand[h] = C[h] + ts1 + tr2[h]
            cand[h] += fixed + _pair_between(costs, prev_of(h), notes, w)
        i = int(cand.argmin())
        new[h2, 0] = cand.flat[i]
        came.append(i)
    search.pred[g] = tuple(came)
    search.cost = new


def _travel_one(tb: _Tables, a: int, b: int, dt: float) -> float:
    """The travel cost of one limb from type a to type b in ``dt`` seconds."""
    r = tb.min_time[a, b]
    c = W_MOVE * tb.dist[a, b]
    return c + (W_TOO_FAST + W_SPEED * (r / dt - 1.0)) if dt < r else c


def _pair_between(costs: _StepCosts, prev: list, new: list, w: float) -> float:
    """The pair term between two groups: ``prev`` / ``new`` lists of (type, limb), ``w`` = ρ^Δt;
    the mean mismatch × W_PAIR × w."""
    if not costs.w_pair > 0.0 or w < 1e-9:
        return 0.0
    tot = 0.0
    for a, la in prev:
        row = costs.mismatch_l[a]
        for b, lb in new:
            tot += row[b][la][lb]
    return costs.w_pair * w * tot / (len(prev) * len(new))


def _backtrack(search: _Search, song: _Song) -> tuple[list[int], float]:
    """The limbs of the best final state's path (per note, in group order) and its total cost."""
    C, M = search.cost, song.lag
    P = C.shape[1]
    best = int(C.argmin())
    total = float(C.flat[best])
    if not math.isfinite(total):  # cannot happen: every group was checked to be playable
        raise RuntimeError("no feasible limb assignment")
    h, p = divmod(best, P)
    limb = [0] * len(song.type_list)
    for g in range(len(song.sizes) - 1, -1, -1):
        s = int(song.starts[g])
        if song.sizes[g] == 1:
            limb[s] = h
        else:
            limb[s + 1] = h
            limb[s] = 1 - h
        if g == 0:
            break
        if p == 0:
            h, p = divmod(search.pred[g][h], P)
        elif p < M:
            p -= 1
        elif search.merged.get((g, h)) == p - M:
            p = M - 1
    return limb, total


def _travel_from(move: np.ndarray, req: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Travel cost of notes ``dt`` seconds after the notes they move from (any matching shapes):
    ``move`` (W_MOVE · distance) plus the penalty when dt is shorter than ``req`` (s)."""
    return move + np.where(dt < req, W_TOO_FAST + W_SPEED * (req / dt - 1.0), 0.0)


@dataclass(frozen=True)
class _Terms:
    """The cost terms of N consecutive groups that do not depend on the search's state, each group taken as
    one note b (its first), for every state (2 limbs × P positions of the other limb):

    travel     : (N, 2, P) the other limb's travel to b, from the note a lag state remembers (lag 1 … M)
                 or, for a type state, from that type long enough ago for no penalty
    other      : (N, 2, P) its preferred-limb, pair and crossing costs (per limb that played the previous
                 note)
    same       : (N, 2, P) the same limb's travel, preferred-limb, pair and crossing costs
    leave_type, leave_time : N ints / floats (s), the note that leaves the lag window (to lag M)
    """

    travel: np.ndarray
    other: np.ndarray
    same: np.ndarray
    leave_type: list[int]
    leave_time: list[float]


def _single_terms(song: _Song, costs: _StepCosts, g0: int, g1: int) -> _Terms:
    """The state-independent terms of groups g0 … g1-1 (:class:`_Terms`). Each number is the sum that a
    step-by-step evaluation gives, term by term in the same order, so the search's result does not
    depend on the chunking."""
    N, K1, M = g1 - g0, costs.move_to.shape[0], song.lag
    P = M + K1
    pref, cross, cross_t, move_to, min_time_to = (costs.tb.pref, costs.tb.cross, costs.cross_t,
                                                  costs.move_to, costs.min_time_to)
    el = song.starts[g0:g1] - 1                            # each previous group's last note
    a, b = song.types[el], song.types[el + 1]
    tg = song.times[g0:g1]
    dt = tg - song.times[g0 - 1:g1 - 1]
    window = el[:, None] + np.arange(M - 1, -1, -1)        # lag 1 … M, as indices into lag_types / _times
    ab = (b * K1)[:, None] + song.lag_types[window]        # (from, b) pairs, into the (K1, K1) tables

    travel = np.empty((N, 2, P))
    travel[:, :, :M] = _travel_from(move_to.take(ab), min_time_to.take(ab),
                                    tg[:, None] - song.lag_times[window])[:, None]
    travel[:, :, M:] = move_to[b][:, None]

    # pair(prev, b) per limb h of the previous group's last note and limb x of b: pair[:, h, x]
    if costs.w_pair > 0.0:
        w = np.array([costs.rho ** d for d in dt.tolist()])
        tot = costs.mismatch[a, b]
        two = np.array(song.sizes[g0 - 1:g1 - 1]) == 2   # a previous group of two: (its first, 1-h) too
        if two.any():
            tot = np.where(two[:, None, None], costs.mismatch[song.types[el - 1], b][:, ::-1] + tot, tot)
        pair = costs.w_pair * w[:, None, None] * tot / np.where(two, 2.0, 1.0)[:, None, None]
        pair[w < 1e-9] = 0.0
    else:
        pair = np.zeros((N, 2, 2))

    pref_b = pref[b]
    ts = _travel_from(move_to[b, a], min_time_to[b, a], dt)      # the same limb, from a to b
    fixed = ts[:, None] + pref_b + pair[:, (0, 1), (0, 1)]
    same = np.empty((N, 2, P))                              # + crossing: b by limb 0 (1) vs the other's note
    np.add(fixed[:, :1], cross.take(ab), out=same[:, 0, :M])
    np.add(fixed[:, 1:], cross_t.take(ab), out=same[:, 1, :M])
    np.add(fixed[:, :1], cross[b], out=same[:, 0, M:])
    np.add(fixed[:, 1:], cross_t[b], out=same[:, 1, M:])
    other = np.empty((N, 2, P))
    other[:] = (pref_b[:, ::-1] + pair[:, (0, 1), (1, 0)]
                + np.stack([cross[a, b], cross[b, a]], axis=1))[:, :, None]
    return _Terms(travel, other, same, song.lag_types[el].tolist(), song.lag_times[el].tolist())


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
    K = tb.dist.shape[0] - 1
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
            r = tb.min_time[a, b]
            total += tb.pref[b, x] + W_MOVE * tb.dist[a, b]
            if dt < r:
                total += W_TOO_FAST + W_SPEED * (r / dt - 1.0)
        if w_pair > 0:
            if len(cur) == 2:
                (b1, x1), (b2, x2) = cur
                total += w_pair * _mismatch(tb.pair[b1][b2], 2 * x1 - 1, 2 * x2 - 1)
            if prev is not None:
                w = rho ** (tg - prev_t)
                acc = 0.0
                for a, xa in prev:
                    for b, xb in cur:
                        acc += _mismatch(tb.pair[a][b], 2 * xa - 1, 2 * xb - 1)
                if w >= 1e-9:
                    total += w_pair * w * acc / (len(prev) * len(cur))
        for b, x in cur:
            last[x] = (b, tg)
        total += tb.cross[last[0][0], last[1][0]]
        prev, prev_t = cur, tg
    return float(total)
