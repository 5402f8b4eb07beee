"""Hits from the network's activations (transcribe/hits.py): peaks above the pick level, one hi-hat stroke
at a time, the toms told apart by pitch, velocities that follow loudness."""

from __future__ import annotations

import numpy as np

from mvrender.transcribe import hits
from mvrender.transcribe.network import CLASSES

C = {name: i for i, (name, _) in enumerate(CLASSES)}


def test_peaks_above_the_level_one_per_flat_top():
    a = np.zeros(100)
    a[[10, 30, 32, 60]] = [0.9, 0.6, 0.8, 0.3]
    a[11] = 0.5                                     # the shoulder of the peak at 10, no peak of its own
    a[80:85] = 0.7                                  # a flat top five frames wide: one peak, its first frame
    assert hits.peak_frames(a, 0.5).tolist() == [10, 32, 80]
    assert hits.peak_frames(np.zeros(0), 0.5).tolist() == []


def test_a_peak_between_frames_is_placed_between_them():
    a = np.zeros(50)
    a[20:23] = [0.6, 0.9, 0.9]
    act = np.stack([a] + [np.zeros(50)] * (len(CLASSES) - 1), axis=1)
    h = hits.pick_hits(act, np.full(len(CLASSES), 0.5))
    assert h.shape == (1, 3) and h[0, 0] == 21.5


def test_two_hi_hat_classes_at_once_are_one_stroke_the_likelier():
    act = np.zeros((60, len(CLASSES)))
    act[20, C["hihat"]], act[21, C["hihat_open"]] = 0.7, 0.9
    act[40, C["hihat"]], act[40, C["snare"]] = 0.8, 0.8          # a snare with it stays
    h = hits.pick_hits(act, np.full(len(CLASSES), 0.5))
    assert [(int(round(f)), int(c)) for f, c, _ in h] == [(21, C["hihat_open"]), (40, C["snare"]),
                                                          (40, C["hihat"])]


def test_hi_hat_strokes_of_one_class_stay_and_each_is_weighed_against_the_last_kept():
    act = np.zeros((60, len(CLASSES)))
    act[[10, 13], C["hihat"]] = 0.9                  # two closed strokes 30 ms apart, peaks pulled together
    act[[11, 12], C["hihat"]] = [0.6, 0.6]
    act[30, C["hihat"]], act[31, C["hihat_pedal"]], act[32, C["hihat_open"]] = 0.9, 0.6, 0.7   # one stroke
    h = hits.pick_hits(act, np.full(len(CLASSES), 0.5))
    assert [(int(round(f)), int(c)) for f, c, _ in h] == [(10, C["hihat"]), (13, C["hihat"]),
                                                          (30, C["hihat"])]


def _tom_song(pitches: list[int], loud: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Band magnitudes (74, T) with one tom hit every 20 frames at band ``pitch``, and its hits rows."""
    raw = np.full((74, 20 * len(pitches) + 10), 1e-3)
    rows = []
    for i, (b, level) in enumerate(zip(pitches, loud)):
        f = 5 + 20 * i
        raw[b - 1: b + 2, f: f + 8] += level
        rows.append((f, C["tom"], 0.9))
    return raw, np.asarray(rows, dtype=np.float64)


def test_the_toms_are_floor_mid_and_high_by_pitch():
    raw, h = _tom_song([6, 14, 20, 6, 20, 14, 7, 21, 13], [1.0] * 9)
    assert hits.notes(h, hits.flux(raw, h[:, 0])).tolist() == [43, 47, 50, 43, 50, 47, 43, 50, 47]
    few = hits.notes(h[:4], hits.flux(raw, h[:4, 0]))          # under 6 toms: one tom note
    assert set(few.tolist()) == {CLASSES[C["tom"]][1][0]}


def test_velocities_follow_the_loudness_of_each_class():
    raw, h = _tom_song([10] * 8, [0.05, 0.2, 0.8, 3.2, 0.1, 0.4, 1.6, 3.0])
    vel = hits.velocities(h, hits.flux(raw, h[:, 0]))
    assert np.all((vel >= 1) & (vel <= 127))
    order = np.argsort([0.05, 0.2, 0.8, 3.2, 0.1, 0.4, 1.6, 3.0])
    assert np.all(np.diff(vel[order]) >= 0) and vel.max() >= 110 and vel.min() <= 30
