"""Hand/foot assignment: the paper's cases (sections 2.6, 3.1) for all three methods."""

from __future__ import annotations

import itertools
import random
import time

import pytest

from mvrender.animation import hands as H
from mvrender.animation.events import DrumEvent
from mvrender.animation.hands import METHODS, Assignment, assign_limbs, score
from mvrender.animation.kit import Kit, load_kit

NOTE = {"BASS": 36, "SNARE": 38, "RIM": 37, "HIHATCLOSED": 42, "HIHATOPEN": 46, "HIHATPEDAL": 44,
        "RIDE": 51, "RIDEBELL": 53, "CRASH": 49, "CRASH2": 57, "HIGHTOM": 50, "MIDTOM": 47,
        "FLOORTOM": 43}
HAND_TYPES = ["SNARE", "RIM", "HIGHTOM", "MIDTOM", "FLOORTOM", "HIHATCLOSED", "HIHATOPEN", "CRASH",
              "CRASH2", "RIDE", "RIDEBELL"]


def ev(t, typ, vel=0.8, note=None):
    return DrumEvent(round(t, 9), typ, vel, NOTE.get(typ, 60) if note is None else note)


def derive(kit: Kit, events=None, params=None) -> Kit:
    """A copy of ``kit`` with some event specs / params changed."""
    upd = {}
    if events:
        evs = dict(kit.spec.events)
        for name, change in events.items():
            evs[name] = evs[name].model_copy(update=change)
        upd["events"] = evs
    if params:
        upd["params"] = kit.spec.params.model_copy(update=params)
    return Kit(kit.spec.model_copy(update=upd), kit.path, dict(kit.note_map), dict(kit.td11))


@pytest.fixture(scope="module")
def rock():
    return load_kit("rock")


@pytest.fixture(scope="module")
def kit(rock):
    """The rock kit with every hand type playable by both hands, as in the paper."""
    return derive(rock, events={t: {"limbs": ("L", "R")} for t in HAND_TYPES if t in rock.events})


@pytest.fixture(scope="module")
def double(kit):
    return derive(kit, events={"BASS": {"limbs": ("RF", "LF")}})


def hand_seq(a: Assignment, events, types=None):
    return [a.limbs[i] for i, e in enumerate(events) if types is None or e.type in types]


# ---- the paper's cases -------------------------------------------------------------------------
def hhopen_ride(n_groups=1, step=0.125):  # 16ths at 120 bpm
    out, t = [], 0.0
    out.append(ev(t, "HIHATOPEN"))
    for _ in range(n_groups):
        t += step
        out.append(ev(t, "RIDE"))
        t += step
        out.append(ev(t, "HIHATOPEN"))
    return out


@pytest.mark.parametrize("method", ["pairwise", "optimal"])
@pytest.mark.parametrize("n", [1, 4])
@pytest.mark.parametrize("which", ["kit", "rock"])
def test_hihat_ride_hihat_uncrossed(kit, rock, method, n, which):
    events = hhopen_ride(n)
    a = assign_limbs(events, kit if which == "kit" else rock, method)
    assert set(hand_seq(a, events, {"RIDE"})) == {"R"}
    assert set(hand_seq(a, events, {"HIHATOPEN"})) == {"L"}
    assert a.dropped == ()


def test_hihat_ride_hihat_simple_crosses_arms(kit):
    """The flaw the paper describes for algorithm 2.1: the RIDE goes to the left hand."""
    events = hhopen_ride(1)
    assert assign_limbs(events, kit, "simple").limbs == ("R", "L", "R")


def test_hihat_ride_slow_right_hand(kit):
    """Slow: time enough for the right hand to play both; the ride stays right, no crossing."""
    events = hhopen_ride(1, step=0.5)
    assert assign_limbs(events, kit, "optimal").limbs == ("R", "R", "R")
    events = hhopen_ride(3, step=0.5)
    a = assign_limbs(events, kit, "optimal")
    assert set(hand_seq(a, events, {"RIDE"})) == {"R"}


@pytest.mark.parametrize("method", ["pairwise", "optimal"])
def test_simultaneous_toms_pair_table(kit, method):
    events = [ev(0.0, "MIDTOM"), ev(0.0, "FLOORTOM")]
    a = assign_limbs(events, kit, method)
    assert a.limbs == ("L", "R") and a.dropped == ()
    rev = list(reversed(events))
    assert assign_limbs(rev, kit, method).limbs == ("R", "L")


@pytest.mark.parametrize("method", METHODS)
def test_simultaneous_toms_both_played(kit, method):
    events = [ev(1.0, "SNARE"), ev(2.0, "MIDTOM"), ev(2.0005, "FLOORTOM"), ev(3.0, "CRASH")]
    a = assign_limbs(events, kit, method)
    assert a.dropped == () and None not in a.limbs
    assert a.limbs[1] != a.limbs[2]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kit_name", ["rock", "metal", "rock-lefty"])
def test_ride_and_floor_tom_together_both_played(kit_name, method):
    """The ride only ever gets the ride hand; the other hand crosses to the floor tom (a real GMD case)."""
    kit = load_kit(kit_name)
    ride_hand = "L" if kit_name == "rock-lefty" else "R"
    events = [ev(1.0, "RIDE"), ev(1.5, "RIDE"), ev(1.5, "FLOORTOM"), ev(2.0, "RIDE")]
    a = assign_limbs(events, kit, method)
    assert a.dropped == () and None not in a.limbs
    assert a.limbs[1] == a.limbs[0] == ride_hand and a.limbs[2] != ride_hand


def snare_roll(n, bpm=180.0):
    step = 60.0 / bpm / 4
    return [ev(i * step, "SNARE") for i in range(n)]


def strictly_alternating(seq):
    return all(x != y for x, y in zip(seq, seq[1:])) and set(seq) <= {"L", "R"}


@pytest.mark.parametrize("method", METHODS)
def test_single_stroke_roll_alternates(kit, method):
    events = snare_roll(17)   # four beats of 16ths into the one
    a = assign_limbs(events, kit, method)
    assert strictly_alternating(list(a.limbs)), a.limbs


def test_single_stroke_roll_even_length_optimal(kit):
    for n in (2, 8, 16, 32):
        assert strictly_alternating(list(assign_limbs(snare_roll(n), kit, "optimal").limbs))


@pytest.mark.parametrize("method", ["simple", "pairwise"])
def test_single_stroke_roll_even_length_paper_end_effect(kit, method):
    """Algorithm 2.1's rule never changes the last event: an even roll ends with a repeated hand."""
    limbs = list(assign_limbs(snare_roll(16), kit, method).limbs)
    assert strictly_alternating(limbs[:-1]) and limbs[-1] == limbs[-2] == "L"


def rock_groove(bars=2, bpm=90.0, hats="HIHATCLOSED"):
    beat = 60.0 / bpm
    out = []
    for b in range(bars):
        t0 = b * 4 * beat
        for i in range(8):
            t = t0 + i * beat / 2
            if i in (0, 4, 5):
                out.append(ev(t, "BASS"))
            out.append(ev(t, hats))
            if i in (2, 6):
                out.append(ev(t, "SNARE"))
    return out


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("which", ["kit", "rock"])
def test_rock_groove(kit, rock, method, which):
    k = kit if which == "kit" else rock
    events = rock_groove()
    a = assign_limbs(events, k, method)
    assert set(hand_seq(a, events, {"HIHATCLOSED"})) == {"R"}
    assert set(hand_seq(a, events, {"SNARE"})) == {"L"}
    assert set(hand_seq(a, events, {"BASS"})) == {"RF"}
    assert a.dropped == ()


def test_groove_crossing_is_within_margin(kit):
    """The hi-hat/snare groove crosses the arms a little; the margin makes that free."""
    x_hh = H.hit_point(kit, "HIHATCLOSED")[0]
    x_sn = H.hit_point(kit, "SNARE")[0]
    assert 0.0 < x_sn - x_hh < H.CROSS_MARGIN
    x_ride = H.hit_point(kit, "RIDE")[0]
    assert x_ride - x_hh > H.CROSS_MARGIN + 0.3     # ride on the left with hi-hat on the right: costly
    events = rock_groove()
    a = assign_limbs(events, kit, "optimal")
    assert a.cost == pytest.approx(score(events, kit, a.limbs))
    assert a.cost == pytest.approx(0.0, abs=1e-12)   # no preferred-hand, pair, crossing or speed cost


def test_groove_needs_the_crossing_margin(kit, monkeypatch):
    """Why CROSS_MARGIN exists: with no margin, the optimum uncrosses the arms by having the left
    hand leave the snare for the hi-hat note after every backbeat; with it, the groove stays."""
    events = rock_groove(hats="HIHATOPEN")
    a = assign_limbs(events, kit, "optimal")
    assert set(hand_seq(a, events, {"HIHATOPEN"})) == {"R"}
    monkeypatch.setattr(H, "CROSS_MARGIN", 0.0)
    b = assign_limbs(events, kit, "optimal")
    assert set(hand_seq(b, events, {"SNARE"})) == {"L"}
    assert "L" in hand_seq(b, events, {"HIHATOPEN"})


# ---- polyphony ---------------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_three_simultaneous_hand_notes_drop_one(kit, method):
    events = [ev(0.5, "SNARE"), ev(12.345, "HIHATCLOSED", 0.5), ev(12.345, "SNARE", 0.9),
              ev(12.3452, "CRASH", 0.7), ev(12.345, "BASS"), ev(13.0, "SNARE")]
    a = assign_limbs(events, kit, method)
    assert [i for i, _ in a.dropped] == [1]
    assert a.limbs[1] is None
    assert a.dropped[0][1] == ("3 hand notes at 12.345 s: kept SNARE, CRASH; "
                               "dropped HIHATCLOSED (lowest velocity)")
    assert a.limbs[4] == "RF"
    assert {a.limbs[2], a.limbs[3]} == {"L", "R"}
    assert sum(x is None for x in a.limbs) == 1


def test_velocity_tie_drops_higher_note(kit):
    events = [ev(1.0, "SNARE", 0.7), ev(1.0, "HIHATCLOSED", 0.7), ev(1.0, "CRASH", 0.7)]
    a = assign_limbs(events, kit, "optimal")
    assert [i for i, _ in a.dropped] == [2]         # CRASH is note 49, the highest
    assert "velocity tie, higher note number" in a.dropped[0][1]


def random_song(rng: random.Random, n: int, types=HAND_TYPES, with_feet=True):
    out, t = [], 0.0
    while len(out) < n:
        t += rng.choice([0.0625, 0.083, 0.125, 0.16, 0.25, 0.333, 0.5, 1.2])
        k = rng.choice([1, 1, 1, 2])
        for typ in rng.sample(types, k):
            out.append(ev(t + rng.uniform(0, 0.0008), typ, rng.uniform(0.1, 1.0)))
        if with_feet and rng.random() < 0.4:
            out.append(ev(t, rng.choice(["BASS", "HIHATPEDAL"])))
    out.sort(key=lambda e: e.time_s)
    return out


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("which", ["kit", "rock"])
def test_two_simultaneous_never_dropped(kit, rock, method, which):
    k = kit if which == "kit" else rock
    rng = random.Random(7)
    both = [t for t in HAND_TYPES if {"L", "R"} <= set(k.events[t].limbs)]
    for _ in range(25):
        events = random_song(rng, 60, both)
        a = assign_limbs(events, k, method)
        assert a.dropped == ()
        assert None not in a.limbs
        groups = H._groups([H._Ev(i, e.time_s, e.type, e.velocity01, e.note, (0, 1), 1, 0.1)
                            for i, e in enumerate(events) if e.type in HAND_TYPES])
        for g in groups:
            if len(g) == 2:
                assert a.limbs[g[0].index] != a.limbs[g[1].index]
        for i, e in enumerate(events):
            allowed = k.events[e.type].limbs
            assert a.limbs[i] in allowed


def test_unknown_type_and_alias(kit):
    events = [ev(0.0, "SPLASH"), ev(0.5, "COWBELL")]
    a = assign_limbs(events, kit, "optimal")
    assert a.limbs[0] in ("L", "R") and a.limbs[1] in ("L", "R")
    bad = derive(kit)
    assert bad.resolve("TAMBOURINE") is None
    a = assign_limbs([ev(0.0, "TAMBOURINE")], bad, "simple")
    assert a.limbs == (None,) and "not in kit" in a.dropped[0][1]


def test_bad_method(kit):
    with pytest.raises(ValueError, match="unknown hand assignment method"):
        assign_limbs([], kit, "beam")


def test_empty(kit):
    for m in METHODS:
        assert assign_limbs([], kit, m) == Assignment((), (), 0.0)


def test_hand_restricted_types(rock):
    """Types a kit restricts to one hand are never given to the other."""
    restricted = derive(rock, events={"RIDE": {"limbs": ("R",)}, "CRASH2": {"limbs": ("R",)}})
    events = [ev(0.0, "RIDE"), ev(0.0, "CRASH2"), ev(0.3, "HIHATOPEN"), ev(0.3, "RIDE"),
              ev(0.4, "RIDE")]
    for m in METHODS:
        a = assign_limbs(events, restricted, m)
        assert [i for i, _ in a.dropped] == [1]          # both need R: the lower-priority one goes
        assert "only R can play it" in a.dropped[0][1]
        assert a.limbs[0] == "R" and a.limbs[3] == "R" and a.limbs[4] == "R" and a.limbs[2] == "L"


# ---- feet --------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_feet_single_pedal(kit, method):
    events = [ev(i * 0.05, "BASS") for i in range(8)] + [ev(0.5, "HIHATPEDAL"), ev(0.5, "BASS")]
    events.sort(key=lambda e: e.time_s)
    a = assign_limbs(events, kit, method)
    for e, limb in zip(events, a.limbs):
        assert limb == ("RF" if e.type == "BASS" else "LF")


@pytest.mark.parametrize("method", METHODS)
def test_two_kicks_at_once_single_pedal(kit, method):
    events = [ev(1.0, "BASS", 0.9, 36), ev(1.0, "BASS", 0.6, 35)]
    a = assign_limbs(events, kit, method)
    assert a.limbs == ("RF", None)
    assert a.dropped[0][0] == 1 and "foot notes at 1.000 s" in a.dropped[0][1]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("how", ["limbs", "param"])
def test_double_pedal_alternates_fast_kicks(kit, double, method, how):
    k = double if how == "limbs" else derive(kit, params={"double_pedal": True})
    fast = [ev(i * 0.05, "BASS") for i in range(9)]            # 32nds at 150 bpm
    slow = [ev(2.0 + i * 0.25, "BASS") for i in range(4)]      # 8ths at 120 bpm
    a = assign_limbs(fast + slow, k, method)
    assert list(a.limbs[:9]) == ["RF", "LF"] * 4 + ["RF"]
    assert set(a.limbs[9:]) == {"RF"}
    # two kicks at once on a double pedal: both feet
    b = assign_limbs([ev(0.0, "BASS", 0.9), ev(0.0, "BASS", 0.8, 35)], k, method)
    assert sorted(b.limbs) == ["LF", "RF"] and b.dropped == ()
    # the hi-hat pedal keeps the left foot: the kick next to it stays on the right
    c = assign_limbs([ev(0.0, "HIHATPEDAL"), ev(0.02, "BASS"), ev(0.04, "BASS")], k, method)
    assert c.limbs[:2] == ("LF", "RF")


# ---- optimal is optimal, and fast ----------------------------------------------------------------
def brute_force(events, kit):
    """Minimum of score() over every assignment of the hand and foot notes (small inputs)."""
    hand_idx = [i for i, e in enumerate(events) if "L" in kit.events[e.type].limbs]
    foot = [("RF" if "RF" in kit.events[e.type].limbs else "LF") for e in events]
    groups = H._groups([H._Ev(i, events[i].time_s, events[i].type, 1.0, 0, (0, 1), 1, 0.1)
                        for i in hand_idx])
    best = float("inf")
    for choice in itertools.product((0, 1), repeat=len(groups)):
        limbs = list(foot)
        for g, c in zip(groups, choice):
            if len(g) == 1:
                limbs[g[0].index] = "LR"[c]
            else:
                limbs[g[0].index], limbs[g[1].index] = ("L", "R") if c == 0 else ("R", "L")
        best = min(best, score(events, kit, limbs))
    return best


@pytest.mark.parametrize("seed", range(40))
def test_optimal_matches_brute_force(kit, seed):
    rng = random.Random(seed)
    types = rng.sample(HAND_TYPES, rng.choice([2, 3, 5, 11]))
    events = random_song(rng, rng.randint(3, 12), types, with_feet=False)
    a = assign_limbs(events, kit, "optimal")
    assert a.cost == pytest.approx(score(events, kit, a.limbs), abs=1e-9)
    assert a.cost == pytest.approx(brute_force(events, kit), abs=1e-9)


def test_optimal_lag_cap_still_consistent(kit, monkeypatch):
    """With the lag window capped below what exactness needs, the result is still a valid
    assignment whose reported cost is its true cost (and no better than the exact optimum)."""
    rng = random.Random(5)
    events = random_song(rng, 300)
    exact = assign_limbs(events, kit, "optimal")
    monkeypatch.setattr(H, "MAX_LAG", 2)
    approx = assign_limbs(events, kit, "optimal")
    assert approx.cost == pytest.approx(score(events, kit, approx.limbs))
    assert approx.cost >= exact.cost - 1e-9


def test_optimal_beats_pairwise_on_cost(kit):
    rng = random.Random(3)
    events = random_song(rng, 400)
    opt = assign_limbs(events, kit, "optimal")
    for m in ("simple", "pairwise"):
        assert score(events, kit, assign_limbs(events, kit, m).limbs) >= opt.cost - 1e-9


def test_optimal_is_linear(kit):
    rng = random.Random(11)
    long = random_song(rng, 16000)
    short = long[:4000]

    def best(events):
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            assign_limbs(events, kit, "optimal")
            times.append(time.perf_counter() - t0)
        return min(times)

    ts, tl = best(short), best(long)
    assert tl / ts < 8.0, (ts, tl)
