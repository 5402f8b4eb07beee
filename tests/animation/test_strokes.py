"""Strokes (paper 2.8, 3.2): key frames, overlap rules, velocity/elasticity, whip scripts, cymbals."""

import numpy as np
import pytest

from mvrender.animation.secondary import beat_nod, cymbal_angles, struck_angles
from mvrender.animation.strokes import ARM_SCRIPT, StrokeEvent, build_track

C = 4
DOWN = np.zeros((C, 3))
DIFF = np.ones((C, 3)) * 10.0  # UP − DOWN: 10° on every axis
IDLE = np.full((C, 3), 5.0)


def ev(t, typ="SNARE", vel=1.0, el=0.5, down=DOWN, diff=DIFF):
    return StrokeEvent(t, typ, vel, el, down, diff)


def test_three_key_frames_with_velocity_and_elasticity():
    tr = build_track([ev(1.0, vel=0.8, el=0.5)], IDLE, 0.1, 0.5, ARM_SCRIPT)
    at = {round(t, 6): p for t, p in zip(tr.times, tr.poses)}
    np.testing.assert_allclose(at[0.9], DOWN + 0.8 * DIFF)        # before = DOWN + vel·diff
    np.testing.assert_allclose(at[1.0], DOWN)                     # contact = DOWN
    np.testing.assert_allclose(at[1.1], DOWN + 0.8 * 0.5 * DIFF)  # after = DOWN + vel·el·diff
    s = tr.sample(np.array([0.9, 1.0, 1.1]))
    np.testing.assert_allclose(s[1], DOWN, atol=1e-12)


def test_softer_notes_are_smaller_strokes():
    loud = build_track([ev(1.0, vel=1.0)], IDLE, 0.1, 0.5, ARM_SCRIPT).sample(np.array([0.9]))
    soft = build_track([ev(1.0, vel=0.3)], IDLE, 0.1, 0.5, ARM_SCRIPT).sample(np.array([0.9]))
    assert np.all(loud - DOWN > soft - DOWN)


def test_overlap_same_type_merges_nearer_down_the_shorter_the_gap():
    def merged(gap):
        tr = build_track([ev(1.0), ev(1.0 + gap)], IDLE, 0.1, 0.5, ARM_SCRIPT)
        mid = [p for t, p in zip(tr.times, tr.poses) if 1.0 < t < 1.0 + gap]
        assert len(mid) == 1  # after₁ and before₂ became one key frame
        return float(mid[0][0, 0])
    assert merged(0.05) < merged(0.15) < 10.0


def test_overlap_different_types_spends_fraction_a_travelling():
    a = 0.6
    tr = build_track([ev(1.0, "SNARE"), ev(1.12, "HIGHTOM")], IDLE, 0.1, a, ARM_SCRIPT)
    inner = sorted(t for t in tr.times if 1.0 < t < 1.12)
    assert len(inner) == 2
    assert inner[1] - inner[0] == pytest.approx(a * 0.12)


def test_contact_exact_and_whip_elbow_leads_wrist_lags():
    tr = build_track([ev(1.0, vel=1.0)], IDLE, 0.1, 0.5, ARM_SCRIPT)
    half = tr.sample(np.array([0.95]))[0]  # half way from before to contact
    progress = 1.0 - (half[:, 0] - DOWN[:, 0]) / DIFF[:, 0]
    clav, shoulder, elbow, wrist = progress
    assert elbow > shoulder > wrist  # elbow leads, wrist (and the stick) lags most


def test_sampled_between_keys_stays_between_key_values():
    events = [ev(0.5 + 0.125 * i, "SNARE" if i % 3 else "HIGHTOM", vel=0.4 + 0.05 * (i % 7))
              for i in range(30)]
    tr = build_track(events, IDLE, 0.1, 0.5, ARM_SCRIPT, lift_travel=False)
    s = tr.sample(np.linspace(0, 5, 2001))
    assert s.min() >= min(tr.poses.min(), 0) - 1e-9
    assert s.max() <= tr.poses.max() + 1e-9


def test_cymbal_vibration_formula_and_override():
    t = np.linspace(0, 3, 301)
    ang = cymbal_angles(np.array([1.0]), np.array([0.5]), t, eta=0.1, alpha_max_deg=8.0, beta=12.0)
    expect = np.where(t >= 1.0, 0.1 ** (t - 1.0) * 8.0 * 0.5 * np.sin(12.0 * (t - 1.0)), 0.0)
    np.testing.assert_allclose(ang, expect, atol=1e-12)
    # a new hit overrides the remaining vibration (fig. 9), from where that has the cymbal: no jump
    hits, vel = np.array([1.0, 1.5]), np.array([1.0, 0.5])
    two = cymbal_angles(hits, vel, np.array([1.5 - 1e-9, 1.5, 1.5 + 1e-9, 1.6]), 0.1, 8.0, 12.0)
    struck = 0.1 ** 0.5 * 8.0 * np.sin(6.0)                 # the first vibration, at the second hit
    assert two[:3] == pytest.approx([struck] * 3, abs=1e-6)
    assert two[3] == pytest.approx(0.1 ** 0.1 * (struck * np.cos(1.2) + 4.0 * np.sin(1.2)))
    np.testing.assert_allclose(struck_angles(hits, vel, 0.1, 8.0, 12.0), [0.0, struck])
    dense = np.linspace(0.0, 6.0, 600_001)                  # 10 µs apart: never a jump, over many hits
    many = np.sort(np.random.default_rng(3).uniform(0.5, 5.0, 40))
    ang = cymbal_angles(many, np.full(40, 1.0), dense, 0.03, 7.0, 17.0)
    assert np.abs(np.diff(ang)).max() < (17.0 - np.log(0.03)) * 3 * 7.0 * 1e-5   # |angle'| <= that


def test_nod_dips_on_beats():
    beats = np.array([1.0, 1.5, 2.0])
    t = np.array([0.98, 1.25, 1.48])
    nod = beat_nod(beats, np.ones(3), t)
    assert nod[0] < -5.0 and nod[2] < -5.0 and nod[1] > -1.0
