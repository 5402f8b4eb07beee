"""Stick clearance: raise the travel between two pieces until neither stick nor hand passes through a piece.

Works on a limb's key-frame Track (strokes.py), before it is sampled, so the result does not depend on the
frame rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvrender.animation.kit import Kit
from mvrender.animation.obstacles import kit_obstacles
from mvrender.animation.poses import PoseLibrary, Solver
from mvrender.animation.strokes import DOWN_SEG, HOLD_SEG, UP_SEG, Track

TRAVEL_CHECKS = np.linspace(0.04, 0.96, 24)  # where along a segment the stick path is checked
LIFT_STEPS = (0.15, 0.3, 0.5, 0.75, 1.0)     # extra lift (fractions of UP − DOWN) tried, in order
TRAVEL_DEPTH = 0.004                          # metres a travelling stick or hand may sink into a piece
_EASE = TRAVEL_CHECKS * TRAVEL_CHECKS * (3 - 2 * TRAVEL_CHECKS)   # (24,) smoothstep at the checks
_BUMP = 4 * TRAVEL_CHECKS * (1 - TRAVEL_CHECKS)                  # (24,) the lift's bump at the checks


@dataclass(frozen=True)
class _Checker:
    """What the checks of one kit need, kept on the pose library: the solver with the kit's obstacles,
    a code per event type ("" for idle keys) and, per type code, the code of the piece it strikes."""

    kit: Kit
    solver: Solver
    type_code: dict[str, int]   # event type → index into piece (the last entry: "", idle)
    piece: np.ndarray           # (types + 1,) int: the struck piece's ``Solver.piece_codes`` code; a piece
                                # no obstacle belongs to gets its own code below -1, so that equal codes
                                # mean equal pieces


def _checker(lib: PoseLibrary, kit: Kit) -> _Checker:
    """The library's checker for ``kit``, made on first use."""
    cached = getattr(lib, "_clearance_checker", None)
    if cached is None or cached.kit is not kit:
        solver = Solver(lib.skeleton, lib.base, kit_obstacles(kit, lib.skeleton, lib.base))
        types = list(kit.events)
        names = [kit.events[t].piece for t in types] + [""]
        codes = solver.piece_codes(names)
        unknown = sorted({n for n, c in zip(names, codes) if c < 0})
        codes = np.array([c if c >= 0 else -2 - unknown.index(n) for n, c in zip(names, codes)],
                         dtype=np.int64)
        cached = _Checker(kit, solver, {t: i for i, t in enumerate(types)} | {"": len(types)}, codes)
        lib._clearance_checker = cached
    return cached


def clear_travel(track: Track, limb: str, lib: PoseLibrary, kit: Kit) -> int:
    """Raise stroke segments whose stick path would pass through a piece, until it clears.

    Works on the key frames, so the result does not depend on how the motion is sampled: every
    segment between two key frames is checked at a few points along it, against every piece but the
    one struck at its ends; a segment that sinks the stick or hand into one gets a lift (a bump that
    is zero at both ends, so contacts stay exact) towards the UP side, in growing steps, until it
    clears. Returns how many segments were raised.
    """
    if track.diffs is None:
        return 0
    checker = _checker(lib, kit)
    types = np.array([checker.type_code[t] for t in track.types], dtype=np.int64)   # (K,) per key
    # a stroke that goes up and comes down on the same piece needs no check; moves between pieces do
    between = np.zeros(len(track.times) - 1, dtype=bool)
    between[:max(len(types) - 1, 0)] = types[:-1] != types[1:]
    between |= np.r_[between[1:], False] | np.r_[False, between[:-1]]   # and the strokes either side
    segs = np.flatnonzero((track.kinds[:-1] != HOLD_SEG) & between)
    if len(segs) == 0:
        return 0
    pieces = checker.piece[types]                                          # (K,) piece codes per key
    none = checker.piece[checker.type_code[""]]
    raised, pending, base_lift = 0, segs, track.lift.copy()
    for extra in (0.0,) + LIFT_STEPS:
        if len(pending) == 0:
            break
        if extra > 0:  # towards the UP poses of the segment's two strokes, in units of a full stroke
            up = 0.5 * (track.diffs[pending] + track.diffs[pending + 1])
            track.lift[pending] = base_lift[pending] + extra * up
        # the piece struck at a segment's end may be touched; travel touches none
        kind, first, last = track.kinds[pending], pieces[pending], pieces[pending + 1]
        allowed = np.where(kind == DOWN_SEG, last, np.where((kind == UP_SEG) | (first == last), first, none))
        sunk = checker.solver.path_sinks(limb, track.poses[pending], track.poses[pending + 1],
                                         track.lift[pending], _EASE, _BUMP, allowed, TRAVEL_DEPTH)
        bad_seg = sunk.any(axis=1)
        if extra > 0:
            raised += int((~bad_seg).sum())
        pending = pending[bad_seg]
    return raised
