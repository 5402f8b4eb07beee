"""Stick clearance: raise the travel between two pieces until neither stick nor hand passes through a piece.

Works on a limb's key-frame Track (strokes.py), before it is sampled, so the result does not depend on the
frame rate.
"""

from __future__ import annotations

import numpy as np

from mvrender.animation.kit import Kit
from mvrender.animation.poses import PoseLibrary, Solver, kit_obstacles
from mvrender.animation.strokes import DOWN_SEG, HOLD_SEG, UP_SEG, Track

TRAVEL_CHECKS = np.linspace(0.04, 0.96, 24)  # where along a segment the stick path is checked
LIFT_STEPS = (0.15, 0.3, 0.5, 0.75, 1.0)     # extra lift (fractions of UP − DOWN) tried, in order
TRAVEL_DEPTH = 0.004                          # metres a travelling stick or hand may sink into a piece


def clear_travel(track: Track, limb: str, lib: PoseLibrary, kit: Kit) -> int:
    """Raise stroke segments whose stick path would pass through a piece, until it clears.

    Works on the key frames, so the result does not depend on how the motion is sampled: every
    segment between two key frames is checked at a few points along it, against every piece but the
    one struck at its ends; a segment that sinks the stick or hand into one gets a lift (a bump that
    is zero at both ends, so contacts stay exact) towards the UP side, in growing steps, until it
    clears. Returns how many segments were raised.
    """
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
        allowed = []
        for k in pending:  # the piece struck at a segment's end may be touched; travel touches none
            if track.kinds[k] == DOWN_SEG:
                allowed.append(pieces[k + 1])
            elif track.kinds[k] == UP_SEG or pieces[k] == pieces[k + 1]:
                allowed.append(pieces[k])
            else:
                allowed.append("")
        sunk = solver.sinks(limb, poses.reshape(-1, *poses.shape[2:]), np.repeat(allowed, len(u)), TRAVEL_DEPTH)
        bad_seg = sunk.reshape(len(pending), len(u)).any(axis=1)
        if extra > 0:
            raised += int((~bad_seg).sum())
        pending = pending[bad_seg]
    return raised
