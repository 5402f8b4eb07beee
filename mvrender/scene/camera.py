"""Camera rigs, keyframed paths and the lens: where the camera is, what it looks at, its fov and focus.

A rig is a direction and a subject, not a fixed place: the camera looks at what the rig frames (the
kit, the head and both hands for the wide rigs; the hi-hat and the hand beside it for ``hihat-close``;
the kick pedals and beaters for ``kick-cam``) from the rig's side and height, as near as the frame less
a margin allows, at the config's fov and the frame's aspect. :class:`Framing` places every rig once per
song from the subject's bounds over the whole song (framing.py), so a camera never breathes with the
playing. The drummer faces -Z, so the audience (and every rig but ``overhead``) is on the -Z side.

Rigs that move do so with the music: ``orbit`` turns once per ``camera.orbit_bars`` bars (following
tempo changes) at a radius that frames the subject from every side, ``handheld`` sways with smooth
deterministic noise (its frame leaves room for the sway). A ``path`` rig interpolates ``[[camera.path]]``
keyframes (Catmull-Rom), placed in seconds or in bars/beats of the song. ``auto`` is the director's shot
list (director.py), one rig per frame. The config's own rig takes ``camera.position``/``camera.target``
as given: with a position alone it looks at the rig's target, with a target alone it stands back along
the rig's direction as far as the framing needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mvrender.config import CameraConfig
from mvrender.scene.framing import Subject, fit_camera, fit_distance, half_extents, project
from mvrender.scene.stage import look_at_matrix

UP = (0.0, 1.0, 0.0)
WIDE = ("kit", "head", "hand.L", "hand.R", "body")
ORBIT_STEPS = 72           # directions the orbit's radius is fitted over (every 5 degrees)
LENS = 38.0                # degrees across the frame's long side: the rigs' lens unless they name one
ORBIT_REACH = 2.6          # metres: the orbit's radius, within the studio's backdrop behind the drummer
STAGE_REACH = 6.0          # metres: the farthest a wide shot's camera stands from its target (on the stage)
LIT_REACH = 3.4            # metres: where no lens keeps the lights out, within the studio's lights
LENS_STEP = 1.05           # the lenses a wide shot tries, each this much wider than the last
CAMERA_CLEARANCE = 0.10    # metres a searched camera keeps from the shells, cymbals and the drummer


@dataclass(frozen=True)
class Rig:
    """Where a rig looks from and what it frames.

    azimuth   : degrees about +Y from straight in front of the kit (the audience side, -Z); + is towards
                the drummer's right, or, with ``side``, towards the side away from the hi-hat ("open")
                or the hi-hat's side ("hihat"), so a left-handed kit gets the mirror image of the shot
    elevation : degrees above the subject (looking down)
    frames    : the Subject parts kept inside the frame ("hand.hihat": the hand on the hi-hat's side)
    margin    : the free border around them, a fraction of the frame's width and height on each side
    lens      : degrees across the frame's long side (a ``camera.fov`` the config sets is used instead,
                for every rig, as the horizontal fov)
    sees      : what must be in clear view ("face", "pedals"; Subject.sight_points): the azimuth and the
                elevation are then the preferred ones, and the rig tries ``turn`` and ``tilt`` (degrees,
                ranges in the same sense, every ``step``) and ``back`` (distances, × the nearest that
                frames) for the view least hidden by the kit and the drummer's limbs (sightlines.py);
                ``open_frame`` weighs how much of the whole picture is free of anything in front of the
                subject (a close-up among stands and shells)
    reach     : metres: a wide shot takes the narrowest lens that keeps the stage's lights out of the
                picture (``Framing.keep_out``) and, where none does, the one that brings its camera within
                this reach; the orbit's radius never exceeds it (it stays in front of the backdrop)
    """

    azimuth: float
    elevation: float
    frames: tuple[str, ...] = WIDE
    margin: float = 0.05
    side: Literal["open", "hihat"] | None = None
    up: tuple[float, float, float] = UP
    lens: float = LENS
    sees: str | None = None
    turn: tuple[float, float] = (0.0, 0.0)
    tilt: tuple[float, float] = (0.0, 0.0)
    back: tuple[float, ...] = (1.0,)
    step: tuple[float, float] = (5.0, 4.0)
    open_frame: float = 0.0
    reach: float | None = None


RIGS = {
    "front": Rig(0.0, 10.0, reach=LIT_REACH),
    "three-quarter": Rig(30.0, 14.0, side="open", sees="face", turn=(15.0, 50.0), tilt=(6.0, 28.0),
                         reach=LIT_REACH),
    "overhead": Rig(0.0, 72.0, up=(0.0, 0.0, -1.0), reach=LIT_REACH),
    "kick-cam": Rig(60.0, 15.0, ("pedals",), margin=0.12, side="open", lens=60.0, sees="pedals",
                    turn=(-30.0, 180.0), tilt=(5.0, 60.0), back=(1.0, 1.3, 1.7), step=(10.0, 5.0),
                    open_frame=0.3),
    "hihat-close": Rig(40.0, 20.0, ("hihat", "hand.hihat"), margin=0.08, side="hihat"),
    "orbit": Rig(0.0, 15.0, reach=ORBIT_REACH),
    "handheld": Rig(22.0, 12.0, side="open", sees="face", turn=(10.0, 45.0), tilt=(6.0, 26.0),
                    reach=LIT_REACH),
}


@dataclass(frozen=True)
class Placed:
    """A rig's camera before it moves: ``origin`` and ``target`` (3,) metres, ``up`` (3,), ``fov``
    degrees horizontal."""

    origin: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float


@dataclass(frozen=True)
class CameraTrack:
    """Per-time camera state. ``to_world`` (T, 4, 4) float64 (Mitsuba: local +Z looks at the target),
    ``fov`` (T,) degrees horizontal, ``focus_distance`` (T,) metres along the view axis."""

    to_world: np.ndarray
    fov: np.ndarray
    focus_distance: np.ndarray


class Framing:
    """Every rig placed for one song and one frame shape (each on first use, then fixed for the song).

    cam     : the camera config (fov, overrides, orbit and handheld settings, path keyframes)
    subject : what the shots frame, over the whole song (framing.song_subject)
    aspect  : the frame's width / height
    grid    : the song's beats and bars, for orbit turns and path keys in bars (None: 120 bpm 4/4)
    keep_out: (N, 3) world points a wide shot keeps out of the picture (the stage's light panels,
              ``light_panels``): its lens is the narrowest from which none shows
    """

    def __init__(self, cam: CameraConfig, subject: Subject, aspect: float, grid=None,
                 keep_out: np.ndarray | None = None):
        self.cam, self.subject, self.aspect, self.grid = cam, subject, float(aspect), grid
        self.keep_out = np.zeros((0, 3)) if keep_out is None else np.asarray(keep_out, float).reshape(-1, 3)
        self._placed: dict[tuple[str, bool], Placed] = {}
        self._keys = None

    def direction(self, rig: str, azimuth: float | None = None, elevation: float | None = None) -> np.ndarray:
        """(3,) unit vector from the subject towards the camera of ``rig`` (``azimuth``, ``elevation``:
        instead of the rig's own, in the same sense)."""
        r = RIGS[rig]
        az = r.azimuth if azimuth is None else azimuth
        if r.side is not None:
            az *= -self.subject.hihat_side if r.side == "open" else self.subject.hihat_side
        a, e = math.radians(az), math.radians(r.elevation if elevation is None else elevation)
        return np.array([math.sin(a) * math.cos(e), math.sin(e), -math.cos(a) * math.cos(e)])

    def fov(self, rig: str) -> float:
        """The horizontal fov of ``rig`` before any widening for its reach: ``camera.fov`` when the config
        sets it, else the rig's lens across the frame's long side."""
        if "fov" in self.cam.model_fields_set:
            return float(self.cam.fov)
        lens = RIGS[rig].lens
        if self.aspect >= 1.0:
            return lens
        return math.degrees(2.0 * math.atan(math.tan(math.radians(lens) / 2.0) * self.aspect))

    def frames(self, rig: str) -> tuple[str, ...]:
        """The Subject parts that ``rig`` keeps inside the frame (a close-up of what the kit lacks, e.g. a
        kick-cam without a kick pedal, frames what the wide shots do)."""
        names = tuple(self.subject.hihat_hand if n == "hand.hihat" else n for n in RIGS[rig].frames)
        if not any(len(self.subject.parts.get(n, ())) for n in names):
            return WIDE
        return names

    def placed(self, rig: str, own: bool = False) -> Placed:
        """The rig's camera before it moves; ``own``: with the config's position/target overrides."""
        key = (rig, own)
        if key not in self._placed:
            self._placed[key] = self._orbit(own) if rig == "orbit" else self._place(rig, own)
        return self._placed[key]

    def _place(self, rig: str, own: bool) -> Placed:
        r, cam = RIGS[rig], self.cam
        pts, up = self.subject.points(self.frames(rig)), np.array(r.up)
        margin = r.margin
        if rig == "handheld" and cam.handheld > 0:
            # room for the sway (origin ± a, target ± 0.66 a), as a fraction of the frame: the frame's
            # half-width at the subject, distance × tan(fov / 2), is about the same at any lens
            fov = self.fov(rig)
            origin, target = fit_camera(pts, -self.direction(rig), up, fov, self.aspect, margin)
            reach = float(np.linalg.norm(target - origin)) * min(half_extents(fov, self.aspect))
            margin = min(margin + 0.55 * 1.66 * cam.handheld / reach, 0.4)
        back, origin, target, fov = self._view(rig, pts, margin)
        if own and cam.target is not None:
            target = np.array(cam.target, dtype=np.float64)
            origin = target + back * fit_distance(pts, target, -back, up, fov, self.aspect, margin)
        if own and cam.position is not None:
            origin = np.array(cam.position, dtype=np.float64)
        return Placed(origin, target, up, fov)

    def _fit(self, rig: str, pts: np.ndarray, back: np.ndarray, margin: float):
        """(back, origin, target, fov): the nearest camera along ``back`` framing ``pts``. A rig with a
        reach takes the narrowest lens, from its own up, whose camera stands on the stage (STAGE_REACH)
        and sees none of the ``keep_out`` points; failing that, the lens that brings it within reach."""
        r = RIGS[rig]
        up = np.array(r.up)

        def fit(fov):
            return fit_camera(pts, -back, up, fov, self.aspect, margin)

        fov = self.fov(rig)
        if r.reach is not None and "fov" not in self.cam.model_fields_set:
            for f in fov * LENS_STEP ** np.arange(int(np.log(100.0 / fov) / np.log(LENS_STEP)) + 1):
                origin, target = fit(f)
                if np.linalg.norm(target - origin) <= STAGE_REACH and not self._shows_keep_out(
                        origin, target, up, f):
                    return back, origin, target, float(f)
        fov = self._widened(rig, lambda f: float(np.linalg.norm(np.subtract(*fit(f)))))
        return (back, *fit(fov), fov)

    def _open(self, origin, target, up, fov: float, sight) -> float:
        """The fraction of the picture (a 8 × 5 grid of its points) in which nothing of the kit or the
        drummer stands between the camera and 90% of the target's depth."""
        m = look_at_matrix(origin, target, up)
        tx, ty = half_extents(fov, self.aspect)
        x, y = np.meshgrid(np.linspace(0.06, 0.94, 8), np.linspace(0.1, 0.9, 5))
        local = np.stack([(0.5 - x.ravel()) * 2 * tx, (0.5 - y.ravel()) * 2 * ty, np.ones(x.size)], axis=1)
        depth = 0.9 * float(np.linalg.norm(target - origin))
        return 1.0 - float(np.mean(sight.blocked(origin, origin + depth * local @ m[:3, :3].T, spare=0.0)))

    def _shows_keep_out(self, origin, target, up, fov: float) -> bool:
        """Whether any ``keep_out`` point lies in front of this camera and inside its picture."""
        if not len(self.keep_out):
            return False
        xy, z = project(self.keep_out, look_at_matrix(origin, target, up), fov, self.aspect)
        return bool(np.any((z > 0) & np.all((xy >= -0.02) & (xy <= 1.02), axis=1)))

    def _widened(self, rig: str, need) -> float:
        """The rig's fov, or the narrowest wider one at which ``need(fov)`` (metres from the camera to its
        target) is within the rig's reach; the config's own fov is never changed."""
        fov, reach = self.fov(rig), RIGS[rig].reach
        if reach is None or "fov" in self.cam.model_fields_set or need(fov) <= reach:
            return fov
        lo, hi = fov, 120.0
        for _ in range(16):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if need(mid) <= reach else (mid, hi)
        return hi

    def _view(self, rig: str, pts: np.ndarray, margin: float):
        """(direction to the camera, origin, target, fov): the rig's own view, or for a rig that ``sees``
        something the clearest of the views it may try."""
        r = RIGS[rig]
        seen = self.subject.sight_points(r.sees) if r.sees is not None else ()
        if not len(seen):
            return self._fit(rig, pts, self.direction(rig), margin)
        sight = self.subject.sightlines
        best, best_score = None, -math.inf
        for az in np.arange(r.turn[0], r.turn[1] + 1e-9, r.step[0]):
            for el in np.arange(r.tilt[0], r.tilt[1] + 1e-9, r.step[1]):
                back, origin, target, fov = self._fit(rig, pts, self.direction(rig, az, el), margin)
                for k in r.back:
                    o = target + k * (origin - target)
                    if o[1] < 0.08 or not sight.clear_around(o, CAMERA_CLEARANCE):
                        continue
                    clear = 1.0 - float(np.mean(sight.blocked(o, seen)))
                    if r.open_frame:
                        clear += r.open_frame * self._open(o, target, np.array(r.up), fov, sight)
                    score = (clear - 0.2 * (abs(az - r.azimuth) + abs(el - r.elevation)) / 90.0
                             - 0.03 * (k - 1.0) - self._shows_keep_out(o, target, np.array(r.up), fov))
                    if score > best_score + 1e-9:
                        best, best_score = (back, o, target, fov), score
        return best if best is not None else self._fit(rig, pts, self.direction(rig), margin)

    def _orbit(self, own: bool) -> Placed:
        """The orbit's start (in front) about a pivot at the subject's centre, at the radius and height
        that frame the subject from every direction of the turn, within the rig's reach (a wider fov
        where it needs more, unless the config sets the fov)."""
        cam, up, r = self.cam, np.array(UP), RIGS["orbit"]
        pts = self.subject.points(self.frames("orbit"))
        pivot = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        if own and cam.target is not None:
            pivot = np.array(cam.target, dtype=np.float64)
        turn = [self.direction("orbit", az) for az in np.linspace(0.0, 360.0, ORBIT_STEPS, endpoint=False)]

        def need(fov):
            return 1.01 * max(fit_distance(pts, pivot, -b, up, fov, self.aspect, r.margin) for b in turn)

        fov = self._widened("orbit", need)
        if own and cam.position is not None:
            return Placed(np.array(cam.position, dtype=np.float64), pivot, up, fov)
        return Placed(pivot + self.direction("orbit") * need(fov), pivot, up, fov)

    def pose(self, rig: str, t: float, own: bool = False, since: float = 0.0):
        """(origin, target, up, fov) of ``rig`` at ``t`` seconds. ``own``: this is the config's own rig,
        so ``camera.position``/``camera.target`` override it (the director's rigs keep their framing).
        ``since``: when the shot started; an orbit starts its turn there, from the front."""
        cam, p = self.cam, self.placed(rig, own)
        origin, target = p.origin.copy(), p.target.copy()
        if rig == "orbit":
            grid = self.grid
            bars = (float(grid.bar_position(t)) - float(grid.bar_position(since))) if grid is not None else \
                (t - since) / 2.0
            phi = -0.5 * math.pi + 2 * math.pi * bars / cam.orbit_bars
            rad = math.hypot(origin[0] - target[0], origin[2] - target[2])
            origin = np.array([target[0] + rad * math.cos(phi), origin[1], target[2] + rad * math.sin(phi)])
        elif rig == "handheld" and cam.handheld > 0:
            s, a = cam.handheld_speed, cam.handheld
            origin = origin + a * np.array([_noise(t, 0.31 * s, 1), _noise(t, 0.27 * s, 2),
                                            _noise(t, 0.23 * s, 3)])
            target = target + 0.66 * a * np.array([_noise(t, 0.41 * s, 4), _noise(t, 0.37 * s, 5), 0.0])
        return origin, target, p.up.copy(), float(p.fov)

    def at(self, t: float, rig: str, since: float = 0.0, own: bool = True):
        """(origin, target, up, fov) at ``t`` seconds of ``rig`` (a rig, or "path" for the config's
        keyframes), in a shot that started at ``since``; ``own`` as for ``pose``."""
        if rig == "path":
            if self._keys is None:
                self._keys = _path_keys(self.cam, self.grid)
            o, g, f = _sample_path(self._keys, t, self.cam.fov)
            return o, g, np.array(UP), f
        return self.pose(rig, t, own=own, since=since)

    def track(self, times: np.ndarray, shots: list[tuple[str, float]] | None = None,
              focus_points: np.ndarray | None = None) -> CameraTrack:
        """The camera at ``times`` (T,) seconds.

        shots : per time, (rig, shot start s): the director's shot at that frame; None → ``cam.rig``.
        focus_points : (T, 3) or (3,) world points to focus on (snare, hands); None → the target.
        """
        cam = self.cam
        times = np.asarray(times, dtype=np.float64)
        T = len(times)
        out = np.empty((T, 4, 4))
        fov = np.empty(T)
        focus = np.empty(T)
        fp = None if focus_points is None else np.broadcast_to(np.asarray(focus_points, np.float64), (T, 3))
        for i, t in enumerate(times):
            rig, since = shots[i] if shots is not None else (cam.rig, 0.0)
            o, g, up, f = self.at(float(t), rig, since, own=shots is None)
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


def light_panels(stage) -> np.ndarray:
    """(L·81, 3) a 9 × 9 grid over each of a stage's area lights (stage.Stage), which a shot keeps out of
    its picture (a light seen straight on is a blank panel)."""
    out = []
    for light in stage.lights:
        m = look_at_matrix(light.position, light.target)
        sx, sy = 0.5 * light.size[0], 0.5 * light.size[1]
        grid = np.linspace(-1.0, 1.0, 9)
        out += [m[:3, 3] + a * sx * m[:3, 0] + b * sy * m[:3, 1] for a in grid for b in grid]
    return np.array(out, dtype=np.float64).reshape(-1, 3)
