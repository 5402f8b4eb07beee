"""Secondary motion: cymbal vibration, head follow and the nod on the beat (the pedals and the hi-hat
follow the feet in motion.py and parts.py)."""

from __future__ import annotations

import math

import numpy as np

from mvrender.animation.strokes import sample_smooth, scalar_track


def struck_angles(hit_times: np.ndarray, velocities: np.ndarray, eta: float, alpha_max_deg: float,
                  beta: float) -> np.ndarray:
    """The angle (N,) degrees a cymbal has when each of its hits (N,) s (sorted) strikes it: what the
    vibrations of the hits before have left (0 for the first)."""
    theta = np.zeros(len(hit_times))
    prev_t, prev_theta, prev_amp = 0.0, 0.0, 0.0
    for k, (t0, vel) in enumerate(zip(np.asarray(hit_times, dtype=float).tolist(),
                                      np.asarray(velocities, dtype=float).tolist())):
        if k:
            dt = t0 - prev_t
            prev_theta = eta**dt * (prev_theta * math.cos(beta * dt) + prev_amp * math.sin(beta * dt))
            theta[k] = prev_theta
        prev_t, prev_amp = t0, vel * alpha_max_deg
    return theta


def cymbal_angles(hit_times: np.ndarray, velocities: np.ndarray, t: np.ndarray, eta: float,
                  alpha_max_deg: float, beta: float, struck: np.ndarray | None = None) -> np.ndarray:
    """Vibration angle (T,) degrees at times ``t`` (T,) s, from the most recent hit t₀ (fig. 9):

        angle(t) = η^(t−t₀) · (θ₀ cos(β (t−t₀)) + α_max · vel · sin(β (t−t₀)))

    θ₀ is the angle the cymbal had when that hit struck it (``struck``: :func:`struck_angles`, computed
    if None). A new hit overrides what is left of the previous vibration, as in the paper, but from where
    that vibration has the cymbal: the angle never jumps (the paper's footnote 2), so a stick meets the
    cymbal where it is, and a Motion sampled a hair before or after a hit sees the same cymbal.
    """
    t = np.asarray(t, dtype=np.float64)
    if len(hit_times) == 0:
        return np.zeros_like(t)
    theta0 = struck_angles(hit_times, velocities, eta, alpha_max_deg, beta) if struck is None else struck
    k = np.searchsorted(hit_times, t, side="right") - 1
    valid = k >= 0
    k = np.maximum(k, 0)
    dt = np.where(valid, t - hit_times[k], 0.0)
    amp = np.where(valid, velocities[k], 0.0) * alpha_max_deg
    phase = beta * dt
    return np.where(valid, eta**dt * (theta0[k] * np.cos(phase) + amp * np.sin(phase)), 0.0)


def beat_nod(beats: np.ndarray, strengths: np.ndarray, t: np.ndarray, amplitude_deg: float = 7.0,
             lead: float = 0.02) -> np.ndarray:
    """Neck pitch offsets (T,) degrees: the head dips onto each beat and comes back up.

    Each beat is a smooth dip centred slightly before the beat (the head arrives with the sound).
    """
    t = np.asarray(t, dtype=np.float64)
    if len(beats) == 0:
        return np.zeros_like(t)
    out = np.zeros_like(t)
    k = np.searchsorted(beats, t)
    for off in (-1, 0):
        kk = np.clip(k + off, 0, len(beats) - 1)
        d = t - (beats[kk] - lead)
        period = np.diff(beats).mean() if len(beats) > 1 else 0.5
        sigma = max(0.06, 0.22 * period)
        out = np.minimum(out, -amplitude_deg * strengths[kk] * np.exp(-0.5 * (d / sigma) ** 2))
    return out


def head_follow(event_times: np.ndarray, head_poses: np.ndarray, rest: np.ndarray, t: np.ndarray,
                tau: float = 0.12) -> np.ndarray:
    """Head/neck angles (T, 2, 3) that look at each piece just before it is hit, smoothed.

    event_times : (N,) hand events (sorted); head_poses : (N, 2, 3) look-at poses per event.
    The gaze arrives ~tau before contact and moves between pieces along smoothstep curves.
    """
    t = np.asarray(t, dtype=np.float64)
    if len(event_times) == 0:
        return np.repeat(rest[None], len(t), axis=0)
    keys_t = np.concatenate([[event_times[0] - 1.0], event_times - tau])
    keys_v = np.concatenate([rest[None], head_poses])
    keys_t, keys_v = scalar_track(keys_t, keys_v.reshape(len(keys_v), -1))
    return sample_smooth(keys_t, keys_v, t).reshape(len(t), 2, 3)
