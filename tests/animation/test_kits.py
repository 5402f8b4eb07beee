"""The four kits and the drummer profiles: IK poses on target, collision-free, the lefty mirror, edits
kept."""

import re
import shutil

import mido
import numpy as np
import pytest

from mvrender.animation.kinematics import forward_kinematics, transform_points
from mvrender.animation.kit import load_kit
from mvrender.animation.perform import animate, read_performance
from mvrender.animation.pose_files import library_path, pose_library, read_library_file
from mvrender.animation.poses import chain_of
from mvrender.animation.profile import load_profile
from mvrender.errors import KitError

KITS = ["rock", "jazz", "metal", "rock-lefty"]
SETUPS = [(k, "default") for k in KITS] + [("jazz", "jazz-traditional")]
DOWN_TOLERANCE = 2e-3  # metres


def _setup(kit_name, profile_name):
    profile = load_profile(profile_name)
    kit = profile.apply(load_kit(kit_name))
    return kit, profile, pose_library(kit, profile)


def _effector(lib, limb, angles_chain):
    sk = lib.skeleton
    a = lib.base.copy()
    a[lib.chain_indices(limb)] = angles_chain
    world = forward_kinematics(sk.parents, sk.offsets, a[None])[0]
    if limb in ("L", "R"):
        return transform_points(world[sk.index(f"grip.{limb}")],
                                np.array([0.0, -sk.proportions.stick_tip, 0.0]))
    return world[sk.index(f"toe.{'L' if limb == 'LF' else 'R'}"), :3, 3]


@pytest.mark.parametrize("kit_name,profile_name", SETUPS)
def test_every_down_pose_lands_on_its_hit_point(kit_name, profile_name):
    kit, _, lib = _setup(kit_name, profile_name)
    needed = {(limb, t) for t, ev in kit.events.items() for limb in ev.limbs}
    assert needed == set(lib.down)  # every (limb, event type) the kit allows has a pose
    for (limb, t), pose in lib.down.items():
        tip = _effector(lib, limb, pose.angles)
        target = kit.hit_point(t) if limb in ("L", "R") or t == "HIHATPEDAL" else None
        if target is None:  # a kick: the foot presses its footboard; the beater meets the head (motion test)
            continue
        assert np.linalg.norm(tip - target) < DOWN_TOLERANCE, (limb, t)
        sk = lib.skeleton
        for j, name in enumerate(chain_of(limb)):  # joint limits
            lo, hi = sk.lower[sk.index(name)], sk.upper[sk.index(name)]
            assert np.all(pose.angles[j] >= lo - 1e-6), (limb, t, name)
            assert np.all(pose.angles[j] <= hi + 1e-6), (limb, t, name)


@pytest.mark.slow
@pytest.mark.parametrize("kit_name,profile_name", SETUPS)
def test_no_pose_passes_through_the_kit_or_the_body(kit_name, profile_name):
    from mvrender.scene.collisions import PoseChecker

    kit, _, lib = _setup(kit_name, profile_name)
    checker = PoseChecker(kit, lib)
    bad = {}
    for table, poses in (("down", lib.down), ("up", lib.up)):
        for limb, t in poses:
            hits = checker.collisions(limb, t, table)
            if hits:
                bad[(table, limb, t)] = hits
    assert not bad


@pytest.mark.parametrize("kit_name", ["rock", "metal"])
def test_travel_check_finds_what_the_full_penetration_finds(kit_name):
    """The stick-travel check (bounded pairs only) flags exactly the poses the full measurement flags."""
    from mvrender.animation.obstacles import kit_obstacles
    from mvrender.animation.poses import Solver

    kit = load_kit(kit_name)
    lib = pose_library(kit)
    sk = lib.skeleton
    solver = Solver(sk, lib.base, kit_obstacles(kit, sk, lib.base))
    rng = np.random.default_rng(2)
    pieces = ["", "no such piece", *kit.pieces]
    for limb in ("L", "R"):
        chain = lib.chain_indices(limb)
        chain_angles = rng.uniform(sk.lower[chain], sk.upper[chain], (3000, len(chain), 3))
        angles = np.repeat(lib.base[None], len(chain_angles), axis=0)
        angles[:, chain] = chain_angles
        targets = rng.choice(pieces, len(chain_angles))
        world = forward_kinematics(sk.parents, sk.offsets, angles)
        depth = solver.penetration(limb, world, targets).max(axis=1)
        for limit in (0.0, 0.004, 0.03):
            sunk = solver.sinks(limb, chain_angles, targets, limit)
            assert 0 < sunk.sum() < len(sunk)
            np.testing.assert_array_equal(sunk, depth > limit)


def test_lefty_is_the_exact_mirror_of_rock():
    rock, lefty = load_kit("rock"), load_kit("rock-lefty")
    mirror = np.array([-1.0, 1.0, 1.0])
    swap = {"L": "R", "R": "L", "LF": "RF", "RF": "LF"}
    assert set(rock.events) == set(lefty.events)
    for t in rock.events:
        np.testing.assert_allclose(lefty.hit_point(t), rock.hit_point(t) * mirror, atol=1e-12)
        np.testing.assert_allclose(lefty.hit_normal(t), rock.hit_normal(t) * mirror, atol=1e-12)
        assert lefty.events[t].hand == -rock.events[t].hand
        assert set(lefty.events[t].limbs) == {swap[x] for x in rock.events[t].limbs}
    for name, pc in rock.pieces.items():
        assert lefty.pieces[name].position == (-pc.position[0], *pc.position[1:])
    for a in rock.events:
        for b in rock.events:
            assert lefty.pair(a, b) == pytest.approx(-rock.pair(a, b))
    for name, pedal in rock.spec.pedals.items():
        assert lefty.spec.pedals[name].foot == swap[pedal.foot]
        assert lefty.spec.pedals[name].x == -pedal.x


def test_lefty_plays_the_groove_with_mirrored_limbs(tmp_path):
    path = tmp_path / "groove.mid"
    _write(path, [(i * 240, 42, 90) for i in range(8)] + [(480, 38, 110), (1440, 38, 110), (0, 36, 100)])
    right = read_performance(path, load_kit("rock"))
    left = read_performance(path, load_kit("rock-lefty"))
    swap = {"L": "R", "R": "L", "LF": "RF", "RF": "LF"}
    assert [swap[x] for x in right.performance.limbs] == list(left.performance.limbs)


def test_traditional_grip_holds_the_stick_across_the_palm():
    _, _, matched = _setup("jazz", "default")
    _, _, trad = _setup("jazz", "jazz-traditional")
    for lib, expect in ((matched, 0.0), (trad, 55.0)):
        sk = lib.skeleton
        assert lib.base[sk.index("grip.L"), 1] == pytest.approx(expect)
        assert lib.base[sk.index("grip.R"), 1] == 0.0


def test_hand_edits_are_used_and_kept_when_solving_again(tmp_path):
    kit = load_kit("rock")
    profile = load_profile("default")
    src = library_path(kit, "default")
    shutil.copy(src, tmp_path / src.name)
    text = (tmp_path / src.name).read_text()
    lib = pose_library(kit, profile, directory=tmp_path)
    old = lib.up[("L", "SNARE")].angles.copy()
    edited = old.copy()
    edited[3, 0] += 7.5  # bend the left wrist of the snare UP pose by hand
    marker = '[up."L.SNARE"]'
    head, rest = text.split(marker, 1)
    block, tail = rest.split("\n[", 1)
    block = re.sub(r'"wrist\.L" = \[[^,]+,', f'"wrist.L" = [{edited[3, 0]:.5f},', block)
    (tmp_path / src.name).write_text(head + marker + block + "\n[" + tail)
    _, found = read_library_file(tmp_path / src.name)
    assert ("up", "L", "SNARE") in found
    resolved = pose_library(kit, profile, directory=tmp_path, resolve=True)
    np.testing.assert_allclose(resolved.up[("L", "SNARE")].angles[3, 0], edited[3, 0], atol=1e-4)
    assert resolved.up[("L", "SNARE")].edited
    again = pose_library(kit, profile, directory=tmp_path)  # loads the file with the edit kept
    np.testing.assert_allclose(again.up[("L", "SNARE")].angles[3, 0], edited[3, 0], atol=1e-4)


def test_double_pedal_alternates_and_both_beaters_hit(tmp_path):
    path = tmp_path / "blast.mid"
    _write(path, [(i * 60, 36, 100) for i in range(32)])  # 16th-note kicks at 240 bpm: 16 per second
    kit, profile, lib = _setup("metal", "default")
    reading = read_performance(path, kit)
    limbs = reading.performance.limbs
    assert {"RF", "LF"} <= set(limbs) and not reading.assignment.dropped
    times = np.array([e.time_s for e in reading.performance.events])
    m = animate(reading, kit, times, lib)
    for i, limb in enumerate(limbs):
        side = "R" if limb == "RF" else "L"
        assert np.linalg.norm(m.site(f"beater.{side}")[i] - m.site("hit.BASS")[i]) < 5e-3 or \
            np.linalg.norm(m.site(f"beater.{side}")[i][[1, 2]] - m.site("hit.BASS")[i][[1, 2]]) < 5e-3


def test_kit_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((load_kit("rock").path).read_text().replace('piece = "tom1"', 'piece = "tom9"', 1))
    shutil.copy(load_kit("rock").path.parent / "notemap-gm.toml", tmp_path)
    with pytest.raises(KitError, match=r"bad.toml: events.HIGHTOM.piece: piece 'tom9' is not defined"):
        load_kit(bad)
    mirror = tmp_path / "m.toml"
    mirror.write_text('mirror_of = "nope"\nname = "m"\n')
    with pytest.raises(KitError, match="no such kit"):
        load_kit(mirror)
    with pytest.raises(KitError, match="no such drummer profile"):
        load_profile("nobody")


def _write(path, notes):
    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    mid.tracks.append(tr)
    events = []
    for tick, note, vel in notes:
        events += [(tick, "note_on", note, vel), (tick + 20, "note_off", note, 0)]
    now = 0
    for tick, kind, note, vel in sorted(events, key=lambda e: (e[0], e[1] == "note_on")):
        tr.append(mido.Message(kind, channel=9, note=note, velocity=vel, time=tick - now))
        now = tick
    mid.save(path)
