"""Camera rigs: where the camera is and what it looks at, for every frame.

The drummer faces -Z, so the audience (and every rig but ``overhead``) is on the -Z side of the kit.
"""

from __future__ import annotations

import math

import numpy as np

from mvrender.config import CameraConfig
from mvrender.scene.stage import look_at_matrix

KIT_CENTRE = np.array([0.05, 0.85, -0.30])

# rig → (origin, target)
RIGS = {
    "front": ((0.0, 1.45, -3.3), (0.0, 0.86, -0.25)),
    "three-quarter": ((1.75, 1.9, -3.2), (0.0, 0.92, -0.22)),
    "overhead": ((0.05, 3.4, -0.9), (0.05, 0.7, -0.25)),
    "kick-cam": ((0.15, 0.42, -1.75), (0.05, 0.8, -0.1)),
    "hihat-close": ((-1.05, 1.25, -1.15), (-0.35, 0.92, -0.3)),
    "orbit": ((0.0, 1.7, -3.0), (0.02, 0.86, -0.25)),
    "handheld": ((1.2, 1.6, -2.9), (0.02, 0.9, -0.25)),
}


def camera_matrices(cfg: CameraConfig, times: np.ndarray, orbit_period_s: float = 16.0) -> np.ndarray:
    """(T, 4, 4) camera-to-world matrices (Mitsuba convention: local +Z looks at the target)."""
    times = np.asarray(times, dtype=np.float64)
    origin, target = RIGS[cfg.rig]
    origin = np.array(cfg.position if cfg.position is not None else origin, dtype=np.float64)
    target = np.array(cfg.target if cfg.target is not None else target, dtype=np.float64)
    out = np.empty((len(times), 4, 4))
    for i, t in enumerate(times):
        o, g = origin.copy(), target.copy()
        if cfg.rig == "orbit":
            r = math.hypot(origin[0] - target[0], origin[2] - target[2])
            phi = -0.5 * math.pi + 2 * math.pi * t / orbit_period_s
            o = np.array([target[0] + r * math.cos(phi), origin[1], target[2] + r * math.sin(phi)])
        elif cfg.rig == "handheld":
            o = o + 0.03 * np.array([_noise(t, 0.31, 1), _noise(t, 0.27, 2), _noise(t, 0.23, 3)])
            g = g + 0.02 * np.array([_noise(t, 0.41, 4), _noise(t, 0.37, 5), 0.0])
        up = (0.0, 0.0, -1.0) if cfg.rig == "overhead" else (0.0, 1.0, 0.0)
        out[i] = look_at_matrix(o, g, up)
    return out


def _noise(t: float, freq: float, seed: int) -> float:
    """Smooth deterministic noise in [-1, 1]: a sum of incommensurate sines."""
    return (math.sin(2 * math.pi * freq * t + seed * 1.7) * 0.6
            + math.sin(2 * math.pi * freq * 2.13 * t + seed * 4.1) * 0.3
            + math.sin(2 * math.pi * freq * 4.71 * t + seed * 2.3) * 0.1)
