"""Light cues driven by the music (``[cues]`` in a config; off unless ``cues.enabled``).

- accent: one spot above each cymbal that the song crashes on; it flashes at each hit, scaled by the
  velocity, and fades like the cymbal rings (the kit's ``eta``: intensity × eta^Δt), or with
  ``decay_s`` as an exponential time constant.
- wash: coloured spots (two rim lights behind the drummer, one pool on the backdrop); the colour
  changes at every section, that is every ``section_bars`` bars and at each crash that ends a fill,
  with a crossfade of ``fade_beats`` beats.

The spots are added to the scene once (only those the song uses); each frame writes their intensity
and sampling weight through ``mi.traverse`` (an unlit cue then costs no light samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvrender.animation.grid import SongGrid
from mvrender.config import CuesConfig
from mvrender.scene.director import find_fills

# (position, target, gain) of the wash spots: two rims from behind, one pool on the dark backdrop (it is
# farther away and reflects 8%, hence the gain)
WASH_SPOTS = (((-1.5, 3.3, 1.7), (-0.1, 1.0, -0.25), 1.0),
              ((1.5, 3.3, 1.7), (0.15, 1.0, -0.25), 1.0),
              ((0.0, 3.9, -1.8), (0.0, 1.7, 2.6), 5.0))
WASH_CONE = 34.0


@dataclass(frozen=True)
class Spot:
    name: str
    position: tuple[float, float, float]
    target: tuple[float, float, float]
    cone: float


class LightCues:
    """Cue spots and their per-time intensities for one song."""

    def __init__(self, cfg: CuesConfig, kit, events: np.ndarray, grid: SongGrid):
        self.cfg = cfg
        self.spots: list[Spot] = []
        self._accent: list[tuple[str, np.ndarray, np.ndarray, float | None, float]] = []
        times = events["time_s"].astype(np.float64)
        types = events["type"].astype(str)
        vel = events["velocity"].astype(np.float64)
        if cfg.enabled and cfg.accent.enabled and cfg.accent.intensity > 0:
            for piece_name, piece in kit.pieces.items():
                sel = np.array([t in cfg.accent.events and t in kit.events
                                and kit.events[t].piece == piece_name for t in types], dtype=bool)
                if not sel.any():
                    continue
                p = np.array(piece.position, dtype=np.float64)
                pos = p + np.array([0.0, cfg.accent.height, -0.45])
                name = "cue_accent_" + "".join(c if c.isalnum() else "_" for c in piece_name)
                self.spots.append(Spot(name, tuple(pos), tuple(p), cfg.accent.cone))
                eta = kit.cymbal_params(piece_name)[0] if piece.kind == "cymbal" else 0.05
                self._accent.append((name, times[sel], vel[sel], cfg.accent.decay_s, float(eta)))
        self._wash: list[tuple[str, float]] = []
        self._sections = np.zeros(1)
        if cfg.enabled and cfg.wash.enabled and cfg.wash.intensity > 0:
            for i, (pos, tgt, gain) in enumerate(WASH_SPOTS):
                self.spots.append(Spot(f"cue_wash_{i}", pos, tgt, WASH_CONE))
                self._wash.append((f"cue_wash_{i}", gain))
            self._sections = section_starts(events, grid, cfg.wash.section_bars)
        self._grid = grid

    def emitters(self) -> dict:
        """Mitsuba scene-dict entries of the cue spots (all dark until the first write)."""
        import mitsuba as mi

        out = {}
        for s in self.spots:
            out[s.name] = {"type": "spot", "cutoff_angle": s.cone, "beam_width": 0.75 * s.cone,
                           "to_world": mi.ScalarTransform4f().look_at(origin=list(s.position),
                                                                      target=list(s.target),
                                                                      up=[0.0, 1.0, 0.0]),
                           "intensity": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}
        return out

    def at(self, t: float) -> dict[str, tuple[np.ndarray, float]]:
        """{spot name: (rgb intensity (3,), sampling weight)} at ``t`` seconds."""
        out = {}
        a = self.cfg.accent
        for name, times, vel, decay_s, eta in self._accent:
            dt = t - times
            near = (dt >= -1e-9) & (dt < 20.0)
            dt = np.maximum(dt[near], 0.0)
            fall = np.exp(-dt / decay_s) if decay_s is not None else np.power(eta, dt)
            level = min(float(np.sum(vel[near] * fall)), 1.5)
            out[name] = (level * a.intensity * np.asarray(a.colour), level)
        if self._wash:
            w = self.cfg.wash
            colour = self.wash_colour(t)
            for name, gain in self._wash:
                out[name] = (gain * w.intensity * colour, 1.0)
        return out

    def wash_colour(self, t: float) -> np.ndarray:
        w = self.cfg.wash
        cols = [np.asarray(c, dtype=np.float64) for c in w.colours]
        k = int(np.searchsorted(self._sections, t, side="right")) - 1
        cur = cols[max(k, 0) % len(cols)]
        if k <= 0 or w.fade_beats <= 0:
            return cur
        start = self._sections[k]
        fade = w.fade_beats * self._grid.beat_length(start)
        u = min(max((t - start) / fade, 0.0), 1.0)
        u = u * u * (3 - 2 * u)
        return (1 - u) * cols[(k - 1) % len(cols)] + u * cur


def section_starts(events: np.ndarray, grid: SongGrid, section_bars: int) -> np.ndarray:
    """Section boundaries (s, sorted, first 0): every ``section_bars`` bars, and each crash that ends a fill
    (a boundary within a bar of such a crash moves onto it)."""
    crashes = [f.crash_s for f in find_fills(events, grid) if f.crash_s is not None]
    last = float(events["time_s"].max()) if len(events) else 0.0
    starts = [0.0]
    for i, t in enumerate(grid.downbeats):
        if 0 < t <= last + 1e-9 and i % section_bars == 0:
            starts.append(float(t))
    for c in crashes:
        bar = grid.bar_length(c)
        starts = [s for s in starts if s == 0.0 or abs(s - c) >= bar - 1e-6] + [float(c)]
    return np.array(sorted(set(starts)))

