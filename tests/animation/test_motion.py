"""The Motion contract and contact accuracy: every played event, across the whole corpus."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from mvrender.animation.kit import load_kit
from mvrender.animation.midi import read_midi
from mvrender.animation.perform import animate, frame_times, read_performance
from mvrender.animation.pose_files import pose_library
from mvrender.errors import MvrenderError

CORPUS = Path(__file__).resolve().parents[1] / "data" / "corpus"   # vendored, with its licences
FILES = sorted(CORPUS.glob("**/*.mid")) if CORPUS.exists() else []
CONTACT_TOLERANCE = 2e-3   # metres: every played event, its effector to its hit point (DESIGN.md)
TIME_JITTER = 1e-9         # seconds: event times as another program computes them, a hair off ours
KITS = [("rock", "default"), ("jazz", "default"), ("metal", "default"), ("rock-lefty", "default"),
        ("jazz", "jazz-traditional")]


@pytest.fixture(scope="module")
def kit():
    return load_kit("rock")


@pytest.fixture(scope="module")
def lib(kit):
    return pose_library(kit)


def effector_site(event_type: str, limb: str) -> str:
    if limb in ("L", "R"):
        return f"stick_tip.{limb}"
    side = "R" if limb == "RF" else "L"
    return f"beater.{side}" if event_type == "BASS" else f"foot.{side}"


def contact_errors(motion, sample: np.ndarray | None = None) -> np.ndarray:
    """(N,) metres from each event's effector to its hit point, event i read at the Motion's sample
    ``sample[i]`` (default: sample i)."""
    names = list(motion.site_names)
    sample = np.arange(len(motion.events)) if sample is None else sample
    effector = [names.index(effector_site(ev["type"], ev["limb"])) for ev in motion.events]
    hit = [names.index(f"hit.{ev['type']}") for ev in motion.events]
    return np.linalg.norm(motion.site_world[sample, effector] - motion.site_world[sample, hit], axis=1)


def unplayable(kit, events, drop) -> bool:
    """Whether a dropped note could not have been played: one of 3+ hand notes at once, one of two whose
    types this kit lets only the same single hand play (a reach limit of its layout), or a foot note on a
    pedal already struck at that instant."""
    i, reason = drop
    if "foot notes" in reason:
        return True     # more notes at once than feet on that pedal
    if "hand notes" not in reason:
        return False
    at = [e for e in events if abs(e.time_s - events[i].time_s) <= 1e-3
          and set(kit.events[kit.resolve(e.type)].limbs) & {"L", "R"}]
    if len(at) != 2:
        return len(at) > 2
    a, b = (set(kit.events[kit.resolve(e.type)].limbs) & {"L", "R"} for e in at)
    return not any(x != y for x in a for y in b)


@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_corpus_plays_every_playable_note(path, kit):
    try:
        reading = read_performance(path, kit, "optimal")
    except MvrenderError as exc:
        assert "\n" not in str(exc) and path.name in str(exc)
        return
    assert len(reading.performance.events) > 0
    assert not [d for d in reading.assignment.dropped if not unplayable(kit, reading.midi.events, d)]


def sampled_at_events(tmp_path, path, kit_name, profile) -> tuple | None:
    """``mvrender motion --times`` at every event time, and a hair (TIME_JITTER) before and after each
    → (Motion, (3, N) sample of each event at its time − jitter, time, time + jitter); None for a file
    that is refused (one line, exit 2)."""
    from mvrender.animation.motion import Motion
    from mvrender.cli import main

    out, times_file = tmp_path / "m.npz", tmp_path / "times.txt"
    kit = load_kit(kit_name)
    try:      # the times of every note read (a few may not be played: more samples than events)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            events = read_midi(path, kit.note_map, td11_overrides=kit.td11).events
    except MvrenderError:
        return None
    at = np.unique([e.time_s for e in events])
    samples = np.stack([np.maximum(at - TIME_JITTER, 0.0), at, at + TIME_JITTER], axis=1)
    np.savetxt(times_file, samples.ravel(), fmt="%.17g")        # (exact: %.17g gives the float back)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rc = main(["motion", str(path), "--kit", kit_name, "--profile", profile, "--times", str(times_file),
                   "-o", str(out)])
    assert rc == 0
    motion = Motion.load(out)
    k = np.searchsorted(at, motion.events["time_s"])
    assert np.array_equal(at[k], motion.events["time_s"])
    return motion, 3 * k + np.arange(3)[:, None]


@pytest.mark.parametrize("kit_name, profile", KITS, ids=[f"{k}-{p}" for k, p in KITS])
def test_every_event_is_reached_within_2_mm_on_every_kit(tmp_path, kit_name, profile):
    """DESIGN.md: every played event, hands on swinging cymbals and the hi-hat, beaters and the hi-hat
    foot included, is reached within 2 mm of its hit point, sampled at its time (--times); and so a hair
    before and after it (nothing jumps at a hit: a cymbal still swinging from its last hit is struck
    where it is)."""
    worst = {}
    for path in FILES:
        sampled = sampled_at_events(tmp_path, path, kit_name, profile)
        if sampled is None:
            continue
        motion, samples = sampled
        errs = np.stack([contact_errors(motion, s) for s in samples])
        i = int(errs.max(axis=0).argmax())
        worst[path.name] = (float(errs.max()), str(motion.events[i]["type"]), str(motion.events[i]["limb"]),
                            float(motion.events[i]["time_s"]))
    assert len(worst) >= 20
    bad = {name: w for name, w in worst.items() if w[0] > CONTACT_TOLERANCE}
    assert not bad, f"worst contact (m, type, limb, time s) over {CONTACT_TOLERANCE * 1000:g} mm: {bad}"


def test_foot_splash_presses_the_pedal_at_its_note(kit, lib, tmp_path):
    """A hi-hat pedal note and an open hi-hat hit at the same time: the foot presses at the note (within
    2 mm of the pedal) and lets the hat open for the hit right after; the stick meets the top there."""
    import mido

    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    mid.tracks.append(tr)
    for k in range(8):     # pedal + open hat on every beat, a closed hat between
        tr += [mido.Message("note_on", channel=9, note=44, velocity=90, time=0 if k == 0 else 240),
               mido.Message("note_on", channel=9, note=46, velocity=100, time=0),
               mido.Message("note_on", channel=9, note=42, velocity=80, time=240)]
    p = tmp_path / "splash.mid"
    mid.save(p)
    reading = read_performance(p, kit)
    pedal = np.array([e.time_s for e, limb in zip(reading.performance.events, reading.performance.limbs)
                      if e.type == "HIHATPEDAL" and limb == "LF"])
    assert len(pedal) == 8
    events = reading.performance.events
    m = animate(reading, kit, np.array([e.time_s for e in events]), lib)
    errs = contact_errors(m)
    assert errs.max() < CONTACT_TOLERANCE, errs.max()
    assert len(m.events) == 24 and set(m.events["type"]) == {"HIHATPEDAL", "HIHATOPEN", "HIHATCLOSED"}
    top_y = animate(reading, kit, np.concatenate([pedal, pedal + 0.05]), lib).part("hihat.top")[:, 1, 3]
    assert np.all(top_y[8:] > top_y[:8] + 0.5 * kit.pieces["hihat"].open_gap)   # open after the press


def test_motion_contract_shapes(kit, lib, tmp_path):
    path = CORPUS / "real_drums" / "gmd_drummer1_session1_53_jazz_125_fill_4-4.mid"
    reading = read_performance(path, kit)
    times = frame_times(reading.performance.duration_s, 30.0)
    m = animate(reading, kit, times, lib)
    F = len(times)
    assert m.joint_world.shape == (F, len(m.joint_names), 4, 4) and m.joint_world.dtype == np.float32
    assert m.part_world.shape == (F, len(m.part_names), 4, 4) and m.part_world.dtype == np.float32
    assert m.site_world.shape == (F, len(m.site_names), 3)
    for s in ("stick_tip.L", "stick_tip.R", "foot.L", "foot.R", "beater.R"):
        assert s in m.site_names
    for t in kit.events:
        assert f"hit.{t}" in m.site_names
    assert set(m.events.dtype.names) == {"time_s", "type", "limb", "velocity"}
    assert np.all(np.diff(m.events["time_s"]) >= 0)
    m.save(tmp_path / "m.npz")
    back = type(m).load(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.joint_world, m.joint_world)
    assert list(back.site_names) == list(m.site_names)


def test_cymbal_swings_after_hit_and_hihat_closes_under_left_foot(kit, lib, tmp_path):
    import mido

    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    mid.tracks.append(tr)
    notes = [(0, 49, 120), (480, 46, 100), (960, 44, 90), (1440, 42, 90)]  # crash, open hat, pedal, closed
    now = 0
    for tick, note, vel in notes:
        tr.append(mido.Message("note_on", channel=9, note=note, velocity=vel, time=tick - now))
        tr.append(mido.Message("note_off", channel=9, note=note, velocity=0, time=10))
        now = tick + 10
    p = tmp_path / "x.mid"
    mid.save(p)
    reading = read_performance(p, kit)
    t = np.array([0.0, 0.06, 0.5, 1.0, 1.5])
    m = animate(reading, kit, t, lib)
    crash = m.part("cymbal.crash")
    assert np.allclose(crash[0], crash[0]) and not np.allclose(crash[1][:3, :3], crash[0][:3, :3], atol=1e-4)
    top_y = m.part("hihat.top")[:, 1, 3]
    assert top_y[2] > top_y[3] + 0.01     # open at the open hit, closed under the pedal
    assert top_y[4] == pytest.approx(top_y[3], abs=1e-4)


STICK_CLEARANCE_TOLERANCE = 3e-3   # metres a tip may graze a proxy surface (hoop edges) between hits
CONTACT_WINDOW = 0.04              # seconds around a hit in which the tip may touch the piece it strikes


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in FILES if "tricky" not in str(p)], ids=lambda p: p.name)
def test_stick_tips_stay_out_of_pieces_between_hits(path, kit, lib):
    """Between consecutive hits of a hand, its stick tip stays above every surface it is not striking."""
    from mvrender.animation.obstacles import kit_obstacles

    reading = read_performance(path, kit, "optimal")
    times = frame_times(reading.performance.duration_s, 60.0)
    m = animate(reading, kit, times, lib)
    obs = kit_obstacles(kit, lib.skeleton, lib.base)
    for side in ("L", "R"):
        d, _ = obs.distances(m.site(f"stick_tip.{side}").astype(np.float64))
        mine = m.events[m.events["limb"] == side]
        for c, piece in enumerate(obs.cyl_piece):
            hits = np.array([e["time_s"] for e in mine if kit.events[e["type"]].piece == piece])
            near = np.zeros(len(times), dtype=bool)
            if len(hits):
                k = np.searchsorted(hits, times)
                gap = np.minimum(np.abs(times - hits[np.clip(k, 0, len(hits) - 1)]),
                                 np.abs(times - hits[np.clip(k - 1, 0, len(hits) - 1)]))
                near = gap < CONTACT_WINDOW
            inside = (d[:, c] < -STICK_CLEARANCE_TOLERANCE) & ~near
            assert not inside.any(), (side, piece, times[inside][:5], d[inside, c].min())


def _tiny_motion():
    from mvrender.animation.motion import EVENT_DTYPE, Motion
    F = 3
    eye = np.tile(np.eye(4, dtype=np.float32), (F, 1, 1, 1))
    return Motion(np.arange(F) / 30.0, np.array(["pelvis"]), eye, np.array(["stick.L"]), eye.copy(),
                  np.array(["foot.L"]), np.zeros((F, 1, 3), dtype=np.float32), np.zeros(0, dtype=EVENT_DTYPE))


def test_motion_save_is_atomic(tmp_path, monkeypatch):
    m = _tiny_motion()
    target = tmp_path / "out" / "m.npz"
    m.save(target)
    assert [p.name for p in target.parent.iterdir()] == ["m.npz"]
    np.testing.assert_array_equal(type(m).load(target).frame_times, m.frame_times)
    before = target.read_bytes()

    def half_written(file, **arrays):
        Path(file).write_bytes(b"PK\x03\x04 half")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", half_written)
    with pytest.raises(OSError, match="disk full"):
        m.save(target)
    assert [p.name for p in target.parent.iterdir()] == ["m.npz"]   # no temp file left behind
    assert target.read_bytes() == before
