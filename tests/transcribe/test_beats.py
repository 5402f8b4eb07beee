"""The beat tracker (transcribe/beats.py) on made-up onset envelopes: the tempo and beats of a steady
pulse, and a song shorter than the envelope's one-second window."""

from __future__ import annotations

import numpy as np
import pytest

from mvrender.transcribe import beats

FRAME_S = 0.01


def _pulse(n_frames: int, period: int, weights=(1.0,)) -> np.ndarray:
    act = np.zeros((len(weights), n_frames))
    act[:, 7::period] = 1.0
    return act


def test_a_steady_pulse_gives_its_tempo_and_its_beats():
    act = _pulse(2000, 50)                                 # 120 bpm for 20 s, first beat at 70 ms
    env = beats.envelope(act, np.ones(1))
    assert beats.tempo_period(env, FRAME_S) == pytest.approx(50, abs=0.5)
    b = beats.track_beats(env, FRAME_S)
    np.testing.assert_allclose(b, 0.07 + 0.5 * np.arange(len(b)), atol=0.011)
    assert len(b) == 40


@pytest.mark.parametrize("n_frames", [30, 100, 150])
def test_a_song_shorter_than_the_envelope_window_keeps_its_beats_inside_it(n_frames):
    act = _pulse(n_frames, 25)
    env = beats.envelope(act, np.ones(1))
    assert env.shape == (n_frames,)
    b = beats.track_beats(env, FRAME_S)
    assert b.size and b.max() < n_frames * FRAME_S
