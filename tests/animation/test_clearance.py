"""Stick clearance (clearance.py) and its fast checks (Solver.sinks, Obstacles.near): the same answers as the
full measurement (Solver.penetration over the whole skeleton's forward kinematics)."""

import copy
from pathlib import Path

import mido
import numpy as np
import pytest

import mvrender.animation.motion as motion
from mvrender.animation.clearance import LIFT_STEPS, TRAVEL_CHECKS, TRAVEL_DEPTH, clear_travel
from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import cymbal_top, load_kit
from mvrender.animation.obstacles import SHELL_LIPSCHITZ, kit_obstacles
from mvrender.animation.perform import animate, frame_times, read_performance
from mvrender.animation.pose_files import pose_library
from mvrender.animation.poses import HAND_JOINTS, SPAN_AT, SPAN_FROM, SPAN_TO, Solver
from mvrender.animation.profile import load_profile
from mvrender.animation.strokes import DOWN_SEG, HOLD_SEG, UP_SEG

SETUPS = [("rock", "default"), ("metal", "default"), ("jazz", "jazz-traditional")]


def _setup(kit_name, profile_name="default"):
    profile = load_profile(profile_name)
    kit = profile.apply(load_kit(kit_name))
    lib = pose_library(kit, profile)
    return kit, lib, Solver(lib.skeleton, lib.base, kit_obstacles(kit, lib.skeleton, lib.base))


def _full_angles(lib, limb, chain_angles):
    angles = np.repeat(lib.base[None], len(chain_angles), axis=0)
    angles[:, lib.chain_indices(limb)] = chain_angles
    return angles


def test_the_cymbal_profile_is_no_steeper_than_the_shell_bound_assumes():
    """Obstacles.lipschitz takes the profile's slope as at most 0.5 (so a shell's is sqrt(2 + 0.5²))."""
    for diameter in (0.25, 0.36, 0.46, 0.56, 0.7):
        r = np.linspace(0.0, 0.5 * diameter, 200001)
        slope = np.abs(np.diff(cymbal_top(diameter, r)) / np.diff(r))
        assert slope.max() <= 0.5
    assert SHELL_LIPSCHITZ >= np.sqrt(2.0 + 0.5 ** 2)


@pytest.mark.parametrize("kit_name", ["rock", "jazz", "metal"])
def test_distances_change_no_faster_than_their_lipschitz_bound(kit_name):
    kit, lib, solver = _setup(kit_name)
    obs = solver.obstacles
    rng = np.random.default_rng(3)
    corners = np.concatenate([obs.cyl_c, obs.cap_a, obs.cap_b])
    n_all = len(obs.cyl_c) + len(obs.cap_a)
    p = rng.uniform(corners.min(0) - 0.1, corners.max(0) + 0.1, size=(200000, 3))
    q = p + rng.normal(size=p.shape) * rng.uniform(0.0, 0.05, size=(len(p), 1))
    obstacle = rng.integers(0, n_all, len(p))
    change = np.abs(obs.pair_distances(p, obstacle) - obs.pair_distances(q, obstacle))
    assert np.all(change <= obs.lipschitz[obstacle] * np.linalg.norm(p - q, axis=1) + 1e-12)


@pytest.mark.parametrize("kit_name", ["rock", "jazz", "metal", "rock-lefty"])
@pytest.mark.parametrize("reach_range,at_least,at_most", [
    ((-0.01, 0.08), 500, 0.25),    # a single point's reach: the prefilter must also rule most pairs out
    ((-0.05, 0.3), 5000, 1.0),     # Solver.sinks asks about whole groups of poses, reaches of decimetres
])
def test_near_lists_every_close_pair(kit_name, reach_range, at_least, at_most):
    """Obstacles.near (the clearance check's cheap first pass) lists every point–obstacle pair that lies
    closer than the reach, so no stick path through a piece goes unnoticed."""
    kit, lib, solver = _setup(kit_name)
    obs = solver.obstacles
    rng = np.random.default_rng(11)
    corners = np.concatenate([obs.cyl_c, obs.cap_a, obs.cap_b])
    pts = rng.uniform(corners.min(0) - 0.3, corners.max(0) + 0.3, size=(20000, 3))
    reach = rng.uniform(*reach_range, size=len(pts))
    n_all = len(obs.cyl_c) + len(obs.cap_a)
    point, obstacle = np.divmod(np.arange(len(pts) * n_all), n_all)
    close = np.flatnonzero(obs.pair_distances(pts[point], obstacle) < reach[point])
    listed_point, listed_obstacle = obs.near(pts, reach)
    assert len(close) > at_least
    assert np.isin(close, listed_point * n_all + listed_obstacle).all()
    assert len(listed_point) <= at_most * len(point)


@pytest.mark.parametrize("kit_name,profile_name", SETUPS)
def test_the_arm_chain_poses_the_hand_as_forward_kinematics_does(kit_name, profile_name):
    kit, lib, solver = _setup(kit_name, profile_name)
    sk = lib.skeleton
    rng = np.random.default_rng(5)
    for limb in ("L", "R"):
        chain = lib.chain_indices(limb)
        chain_angles = rng.uniform(sk.lower[chain], sk.upper[chain], (997, len(chain), 3))
        world = forward_kinematics(sk.parents, sk.offsets, _full_angles(lib, limb, chain_angles))
        expected, _, _ = solver._hand_samples(*(world[:, sk.index(f"{j}.{limb}")] for j in HAND_JOINTS))
        half = np.ascontiguousarray(np.radians(chain_angles).transpose(2, 1, 0)) / 2
        keys = solver._arm_chain(limb).key_points(half, np.empty((3, 4, len(chain_angles))), solver._scratch)
        pts = keys[:, SPAN_FROM] + (keys[:, SPAN_TO] - keys[:, SPAN_FROM]) * SPAN_AT[:, None]
        np.testing.assert_allclose(pts.transpose(2, 1, 0), expected, atol=1e-12, rtol=0)


@pytest.mark.parametrize("kit_name,profile_name", SETUPS)
def test_sinks_along_paths_finds_what_the_full_penetration_finds(kit_name, profile_name):
    """Poses along paths between the library's poses (as clearance checks them, grouped tightly), of
    a length no multiple of the group: the same poses as measuring every point against every obstacle."""
    kit, lib, solver = _setup(kit_name, profile_name)
    sk = lib.skeleton
    rng = np.random.default_rng(8)
    pieces = ["", *kit.pieces]
    for limb in ("L", "R"):
        poses = np.array([p.angles for (lb, _), p in (*lib.down.items(), *lib.up.items()) if lb == limb])
        a, b = poses[rng.integers(0, len(poses), 150)], poses[rng.integers(0, len(poses), 150)]
        lift = rng.uniform(-0.2, 1.0, (150, 1, 1)) * (poses[rng.integers(0, len(poses), 150)] - a)
        ease = TRAVEL_CHECKS * TRAVEL_CHECKS * (3 - 2 * TRAVEL_CHECKS)
        bump = 4 * TRAVEL_CHECKS * (1 - TRAVEL_CHECKS)
        chain_angles = (a[:, None] + (b - a)[:, None] * ease[:, None, None]
                        + lift[:, None] * bump[:, None, None])
        chain_angles = chain_angles.reshape(-1, 4, 3)
        path_targets = rng.choice(pieces, 150)
        targets = np.repeat(path_targets, len(TRAVEL_CHECKS))
        world = forward_kinematics(sk.parents, sk.offsets, _full_angles(lib, limb, chain_angles))
        depth = solver.penetration(limb, world, targets).max(axis=1)
        for limit in (0.0, TRAVEL_DEPTH, 0.03):
            sunk = solver.sinks(limb, chain_angles[:-5], targets[:-5], limit)
            assert 0 < sunk.sum() < len(sunk)
            np.testing.assert_array_equal(sunk, depth[:-5] > limit)
            codes = solver.piece_codes(targets[:-5])
            np.testing.assert_array_equal(solver.sinks(limb, chain_angles[:-5], codes, limit), sunk)
            along = solver.path_sinks(limb, a, b, lift, ease, bump, path_targets, limit)
            np.testing.assert_array_equal(along.ravel(), depth > limit)
            odd = solver.path_sinks(limb, a, b, lift, ease[:-3], bump[:-3], path_targets, limit)   # 21 checks
            np.testing.assert_array_equal(odd, (depth > limit).reshape(150, -1)[:, :-3])


def _reference_clear_travel(track, limb, lib, kit):
    """clear_travel as first written: every check of every segment measured in full."""
    sk = lib.skeleton
    solver = Solver(sk, lib.base, kit_obstacles(kit, sk, lib.base))
    moving = np.array([a != b for a, b in zip(track.types[:-1], track.types[1:])], dtype=bool)
    between = np.zeros(len(track.times) - 1, dtype=bool)
    between[:len(moving)] = moving
    between |= np.r_[between[1:], False] | np.r_[False, between[:-1]]
    segs = np.flatnonzero((track.kinds[:-1] != HOLD_SEG) & between)
    if len(segs) == 0 or track.diffs is None:
        return 0
    pieces = [kit.events[t].piece if t else "" for t in track.types]
    u = TRAVEL_CHECKS
    s, bump = u * u * (3 - 2 * u), 4 * u * (1 - u)
    raised, pending, base_lift = 0, segs, track.lift.copy()
    for extra in (0.0,) + LIFT_STEPS:
        if len(pending) == 0:
            break
        if extra > 0:
            up = 0.5 * (track.diffs[pending] + track.diffs[pending + 1])
            track.lift[pending] = base_lift[pending] + extra * up
        a, b = track.poses[pending], track.poses[pending + 1]
        poses = a[:, None] + (b - a)[:, None] * s[None, :, None, None] + \
            track.lift[pending][:, None] * bump[None, :, None, None]
        allowed = [pieces[k + 1] if track.kinds[k] == DOWN_SEG else
                   pieces[k] if track.kinds[k] == UP_SEG or pieces[k] == pieces[k + 1] else ""
                   for k in pending]
        world = forward_kinematics(sk.parents, sk.offsets, _full_angles(lib, limb, poses.reshape(-1, 4, 3)))
        sunk = solver.penetration(limb, world, np.repeat(allowed, len(u))).max(axis=1) > TRAVEL_DEPTH
        bad_seg = sunk.reshape(len(pending), len(u)).any(axis=1)
        if extra > 0:
            raised += int((~bad_seg).sum())
        pending = pending[bad_seg]
    return raised


def _write_fills(path, seed):
    """Sixteenth notes wandering over the kit: hands travel between every pair of pieces."""
    rng = np.random.default_rng(seed)
    notes = rng.choice([38, 48, 47, 45, 43, 41, 49, 57, 51, 42, 46], 160)
    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    mid.tracks.append(tr)
    for i, note in enumerate(notes):
        tr.append(mido.Message("note_on", channel=9, note=int(note), velocity=100, time=0 if i == 0 else 100))
        tr.append(mido.Message("note_off", channel=9, note=int(note), velocity=0, time=20))
    mid.save(path)


@pytest.mark.parametrize("kit_name,profile_name", SETUPS)
def test_clear_travel_raises_what_the_full_measurement_raises(kit_name, profile_name, tmp_path, monkeypatch):
    kit, lib, _ = _setup(kit_name, profile_name)
    path = tmp_path / "fills.mid"
    _write_fills(path, seed=len(kit_name))
    seen = []

    def checked(track, limb, lib_, kit_):
        reference = copy.deepcopy(track)
        expected = _reference_clear_travel(reference, limb, lib_, kit_)
        raised = clear_travel(track, limb, lib_, kit_)
        assert raised == expected
        np.testing.assert_array_equal(track.lift, reference.lift)
        seen.append(raised)
        return raised

    monkeypatch.setattr(motion, "clear_travel", checked)
    reading = read_performance(path, kit, load_profile(profile_name).spec.hands)
    animate(reading, kit, frame_times(reading.performance.duration_s, 30.0), lib)
    assert len(seen) == 2 and sum(seen) > 0


def test_a_library_shipped_to_a_worker_computes_the_same_motion():
    """Ray hands an actor its job zero-copy: every array unpickled read-only. The clearance's reused work
    buffers must not travel with the library (a read-only one cannot be written)."""
    import pickle

    kit, lib, _ = _setup("rock")
    reading = read_performance(Path(__file__).resolve().parents[2] / "demo" / "demo.mid", kit)
    times = frame_times(4.0, 24.0)
    here = animate(reading, kit, times, lib)                 # fills the work buffers

    def freeze(obj, seen):
        if id(obj) in seen:
            return
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            obj.flags.writeable = False
        elif isinstance(obj, dict):
            for v in obj.values():
                freeze(v, seen)
        elif isinstance(obj, (list, tuple)):
            for v in obj:
                freeze(v, seen)
        elif hasattr(obj, "__dict__"):
            freeze(vars(obj), seen)

    kit2, lib2 = pickle.loads(pickle.dumps((kit, lib)))     # one job: the library's cached checker keeps
                                                            # its kit
    freeze(lib2, set())
    there = animate(reading, kit2, times, lib2)
    np.testing.assert_array_equal(here.joint_world, there.joint_world)
