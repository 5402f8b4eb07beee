"""Camera rigs, keyframed paths and the lens: where the camera is, what it looks at, its fov and focus.

The drummer faces -Z, so the audience (and every rig but ``overhead``) is on the -Z side of the kit.
Rigs that move do so with the music: ``orbit`` turns once per ``camera.orbit_bars`` bars (following
tempo changes), ``handheld`` sways with smooth deterministic noise. A ``path`` rig interpolates
``[[camera.path]]`` keyframes (Catmull-Rom), placed in seconds or in bars/beats of the song.
``auto`` is the director's shot list (director.py), one rig per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mvrender.config import CameraConfig
from mvrender.scene.stage import look_at_matrix

KIT_CENTRE = np.array([0.05, 0.85, -0.30])
UP = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class Rig:
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = UP


RIGS = {
    "front": Rig((0.0, 1.45, -3.3), (0.0, 0.86, -0.25)),
    "three-quarter": Rig((1.75, 1.9, -3.2), (0.0, 0.92, -0.22)),
    "overhead": Rig((0.05, 3.4, -0.9), (0.05, 0.7, -0.25), up=(0.0, 0.0, -1.0)),
    "kick-cam": Rig((0.3, 0.52, -1.95), (0.02, 0.95, -0.25)),
    "hihat-close": Rig((-1.05, 1.25, -1.15), (-0.35, 0.92, -0.3)),
    "orbit": Rig((0.0, 1.7, -3.0), (0.02, 0.86, -0.25)),
    "handheld": Rig((1.2, 1.6, -2.9), (0.02, 0.9, -0.25)),
}


@dataclass(frozen=True)
class CameraTrack:
    """Per-time camera state. ``to_world`` (T, 4, 4) float64 (Mitsuba: local +Z looks at the target),
    ``fov`` (T,) degrees horizontal, ``focus_distance`` (T,) metres along the view axis."""

    to_world: np.ndarray
    fov: np.ndarray
    focus_distance: np.ndarray


def rig_pose(rig: str, t: float, cam: CameraConfig, grid, own: bool = False, since: float = 0.0):
    """(origin, target, up, fov) of a rig at ``t`` seconds. ``own``: this is the config's own rig, so
    ``camera.position``/``camera.target`` override it (the director's rigs keep their framing).
    ``since``: when the shot started; an orbit starts its turn there, from the front."""
    r = RIGS[rig]
    origin = np.array(cam.position if own and cam.position is not None else r.origin, dtype=np.float64)
    target = np.array(cam.target if own and cam.target is not None else r.target, dtype=np.float64)
    fov = cam.fov
    if rig == "orbit":
        bars = (float(grid.bar_position(t)) - float(grid.bar_position(since))) if grid is not None else \
            (t - since) / 2.0
        turns = bars / cam.orbit_bars
        rad = math.hypot(origin[0] - target[0], origin[2] - target[2])
        phi = -0.5 * math.pi + 2 * math.pi * turns
        origin = np.array([target[0] + rad * math.cos(phi), origin[1], target[2] + rad * math.sin(phi)])
    elif rig == "handheld" and cam.handheld > 0:
        s, a = cam.handheld_speed, cam.handheld
        origin = origin + a * np.array([_noise(t, 0.31 * s, 1), _noise(t, 0.27 * s, 2),
                                        _noise(t, 0.23 * s, 3)])
        target = target + 0.66 * a * np.array([_noise(t, 0.41 * s, 4), _noise(t, 0.37 * s, 5), 0.0])
    return origin, target, np.array(r.up, dtype=np.float64), float(fov)


def camera_track(cam: CameraConfig, times: np.ndarray, grid=None,
                 shots: list[tuple[str, float]] | None = None,
                 focus_points: np.ndarray | None = None) -> CameraTrack:
    """The camera at ``times`` (T,) seconds.

    shots : per time, (rig, shot start s): the director's shot at that frame; None → ``cam.rig``.
    focus_points : (T, 3) or (3,) world points to focus on (snare, hands); None → the target.
    """
    times = np.asarray(times, dtype=np.float64)
    T = len(times)
    out = np.empty((T, 4, 4))
    fov = np.empty(T)
    focus = np.empty(T)
    keys = _path_keys(cam, grid) if cam.rig == "path" else None
    fp = None if focus_points is None else np.broadcast_to(np.asarray(focus_points, np.float64), (T, 3))
    for i, t in enumerate(times):
        if keys is not None:
            o, g, f = _sample_path(keys, t, cam.fov)
            up = np.array(UP)
        else:
            rig, since = shots[i] if shots is not None else (cam.rig, 0.0)
            o, g, up, f = rig_pose(rig, float(t), cam, grid, own=shots is None, since=since)
        out[i] = look_at_matrix(o, g, up)
        fov[i] = f
        d = out[i][:3, 2]
        p = fp[i] if fp is not None else g
        focus[i] = max(float((p - o) @ d), 0.06)
    if cam.focus == "distance":
        focus[:] = cam.focus_distance
    return CameraTrack(out, fov, focus)


def _path_keys(cam: CameraConfig, grid):
    """Keyframes as (seconds, position, target, fov) sorted by time."""
    keys = []
    for k in cam.path:
        if k.time is not None:
            t = k.time
        elif grid is not None:
            t = grid.time_of(k.bar, k.beat)
        else:
            t = (k.bar - 1) * 2.0 + (k.beat - 1) * 0.5   # 120 bpm 4/4 when the meter is unknown
        keys.append((float(t), np.array(k.position, float), np.array(k.target, float),
                     float(k.fov if k.fov is not None else cam.fov)))
    return sorted(keys, key=lambda k: k[0])


def _sample_path(keys, t: float, default_fov: float):
    """Catmull-Rom (uniform in key index, clamped ends) through the keys' positions, targets and fovs."""
    if len(keys) == 1 or t <= keys[0][0]:
        return keys[0][1], keys[0][2], keys[0][3]
    if t >= keys[-1][0]:
        return keys[-1][1], keys[-1][2], keys[-1][3]
    j = int(np.searchsorted([k[0] for k in keys], t, side="right")) - 1
    t0, t1 = keys[j][0], keys[j + 1][0]
    u = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
    p = [keys[max(j - 1, 0)], keys[j], keys[j + 1], keys[min(j + 2, len(keys) - 1)]]

    def cr(a, b, c, d):
        return 0.5 * ((2 * b) + (-a + c) * u + (2 * a - 5 * b + 4 * c - d) * u * u
                      + (-a + 3 * b - 3 * c + d) * u ** 3)

    return (cr(*(k[1] for k in p)), cr(*(k[2] for k in p)), float(cr(*(np.array(k[3]) for k in p))))


def _noise(t: float, freq: float, seed: int) -> float:
    """Smooth deterministic noise in [-1, 1]: a sum of incommensurate sines."""
    return (math.sin(2 * math.pi * freq * t + seed * 1.7) * 0.6
            + math.sin(2 * math.pi * freq * 2.13 * t + seed * 4.1) * 0.3
            + math.sin(2 * math.pi * freq * 4.71 * t + seed * 2.3) * 0.1)
