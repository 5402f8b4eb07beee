"""The scene of one song as a frame renderer sees it: what to build, the camera and light cues over time,
and the Mitsuba scene loaded once and updated per (sub-)frame.

    plan = ScenePlan(kit, skeleton, cfg, events, grid, subject)   # plain, picklable: what a worker gets
    staging = Staging(plan)                               # the rigs framed, the director's shots, the cues
    track = staging.camera(times, frame_shot_times, motion)   # CameraTrack at those times
    scene = LoadedScene(plan, staging, motion, track)     # mi.load_dict once
    scene.apply(motion, j, track, j, t)                   # one sub-frame's poses, camera, lights

The Mitsuba dictionaries of the integrator and the sensor (camera, sampler, film) are built here too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvrender.animation.grid import SongGrid
from mvrender.animation.kit import Kit
from mvrender.animation.motion import Motion
from mvrender.animation.profile import Body, Looks
from mvrender.animation.skeleton import Skeleton
from mvrender.config import Config
from mvrender.scene.builder import collect_parts, scene_dict
from mvrender.scene.camera import CameraTrack, Framing, light_panels
from mvrender.scene.catcher import CATCHER_ID, alpha_integrator_dict, alpha_stage, catcher_mesh
from mvrender.scene.director import plan_shots, shot_at
from mvrender.scene.framing import Subject
from mvrender.scene.lights import LightCues
from mvrender.scene.stage import load_stage
from mvrender.scene.update import Poser, SceneUpdater


@dataclass(frozen=True)
class ScenePlan:
    """Everything the scene of a song is built from (plain, picklable data).

    events : the Motion's played events (EVENT_DTYPE), for the director and the light cues
    grid   : the song's beats and bars
    subject: where the kit, the head and the hands are over the whole song, for the rigs' framing
    """

    kit: Kit
    skeleton: Skeleton
    cfg: Config
    events: np.ndarray
    grid: SongGrid
    subject: Subject
    body: Body = Body()          # the profile's body: which drummer is rendered ("human", "mannequin")
    looks: Looks = Looks()       # the human's colours


def integrator_dict(cfg: Config) -> dict:
    if cfg.output.alpha:
        return alpha_integrator_dict(cfg.render.max_depth, cfg.output.floor)
    return {"type": "path", "max_depth": cfg.render.max_depth}


def sensor_dict(cfg: Config, camera: np.ndarray, fov: float | None = None,
                focus_distance: float | None = None) -> dict:
    """The camera with its sampler and film; ``camera`` (4, 4) to_world, ``fov`` degrees (x)."""
    import mitsuba as mi

    r, c = cfg.render, cfg.camera
    d = {
        "type": "perspective", "id": "camera", "fov": float(fov if fov is not None else c.fov),
        "fov_axis": "x", "to_world": mi.ScalarTransform4f(camera.tolist()),
        # each sub-frame renders its share of the spp (passed to mi.render); the sampler is created for
        # that share, so multijitter does not round a count it never draws (128 → 132)
        "sampler": {"type": r.sampler, "sample_count": -(-r.spp // r.subframes), "seed": r.seed},
        # rgba: alpha is the share of camera rays that hit a surface (catcher.py)
        "film": {"type": "hdrfilm", "width": r.width, "height": r.height,
                 "pixel_format": "rgba" if cfg.output.alpha else "rgb",
                 # a 1-pixel box keeps the noise independent per pixel, which the denoiser relies on
                 "rfilter": {"type": "box" if r.denoise != "off" else "gaussian"}},
    }
    if c.aperture > 0:
        d.update(type="thinlens", aperture_radius=c.aperture, focus_distance=float(focus_distance or 3.0))
    return d


def staged_framing(cfg: Config, subject: Subject, grid: SongGrid) -> Framing:
    """The rigs placed for a song in the config's frame shape, keeping the stage's lights out of the wide
    shots (they are not seen in an alpha render)."""
    panels = None if cfg.output.alpha else light_panels(load_stage(cfg.stage))
    return Framing(cfg.camera, subject, cfg.render.width / cfg.render.height, grid, keep_out=panels)


class Staging:
    """The camera and the lights over the song: the rigs framed for the song and the frame's shape, the
    director's shot list (``camera.rig = "auto"``; a cut never falls inside a frame) and the light cues
    (which follow the song)."""

    def __init__(self, plan: ScenePlan):
        cfg = plan.cfg
        self.plan = plan
        self.framing = staged_framing(cfg, plan.subject, plan.grid)
        self.shots = (plan_shots(plan.events, plan.grid, plan.kit, self.framing)
                      if cfg.camera.rig == "auto" else None)
        self.cues = LightCues(cfg.cues, plan.kit, plan.events, plan.grid)

    def shot(self, t: float) -> tuple[str, float, bool]:
        """(rig, shot start s, whether it is the config's own rig) at ``t`` seconds."""
        if self.shots is None:
            return self.plan.cfg.camera.rig, 0.0, True
        s = shot_at(self.shots, float(t))
        return s.rig, s.start_s, False

    def camera(self, times: np.ndarray, shot_times: np.ndarray, motion: Motion) -> CameraTrack:
        """The camera at ``times`` (T,) s; ``shot_times`` (T,) s picks each time's shot (its frame's time,
        so all sub-frames of a frame share a shot); ``motion`` at ``times`` (for focus on the hands)."""
        shots = None
        if self.shots is not None:
            shots = [self.shot(t)[:2] for t in shot_times]
        return self.framing.track(times, shots, self._focus_points(motion))

    def lights_at(self, t: float) -> dict | None:
        """The cue lights' state at ``t`` s (None when the config has no cue spots)."""
        return self.cues.at(t) if self.cues.spots else None

    def _focus_points(self, motion: Motion) -> np.ndarray | None:
        focus, kit = self.plan.cfg.camera.focus, self.plan.kit
        if focus == "snare":
            if "SNARE" in kit.events:
                return kit.hit_point("SNARE")
            snare = next((p for p in kit.pieces.values() if p.kind == "snare"), None)
            return None if snare is None else np.asarray(snare.position, dtype=np.float64)
        if focus == "hands":
            return 0.5 * (motion.joint("grip.L")[:, :3, 3]
                          + motion.joint("grip.R")[:, :3, 3]).astype(np.float64)
        return None


class LoadedScene:
    """The Mitsuba scene of a ScenePlan, loaded once (in the current variant) with ``motion`` frame 0 and
    ``track`` time 0; ``apply`` writes a later state through ``mi.traverse`` (never a rebuild)."""

    def __init__(self, plan: ScenePlan, staging: Staging, motion: Motion, track: CameraTrack):
        import mitsuba as mi

        cfg = plan.cfg
        stage, catcher = load_stage(cfg.stage), None
        if cfg.output.alpha:
            stage, catcher = alpha_stage(stage, cfg.output.floor)
        self.parts = collect_parts(plan.kit, plan.skeleton, stage, cfg.render.detail, body=plan.body.model,
                                   looks=plan.looks)
        self.poser = Poser(self.parts, motion)
        sensor = sensor_dict(cfg, track.to_world[0], track.fov[0], track.focus_distance[0])
        d = scene_dict(self.parts, stage, sensor, integrator_dict(cfg), self.poser.pose(motion, 0))
        d["camera"] = d.pop("sensor")
        d.update(staging.cues.emitters())
        if catcher is not None:
            d[CATCHER_ID] = catcher_mesh(catcher)
        self.scene = mi.load_dict(d, optimize=False)
        self.updater = SceneUpdater(self.scene, self.parts.moving)
        self.thin_lens = cfg.camera.aperture > 0

    def apply(self, motion: Motion, frame: int, track: CameraTrack, at: int, lights: dict | None) -> None:
        """Pose the meshes at ``motion`` frame ``frame``, the camera at ``track`` row ``at``, the cue
        lights."""
        self.posed = self.poser.pose(motion, frame)          # (kept: the streaks start from it)
        self.updater.apply(self.posed, track.to_world[at], track.fov[at],
                           track.focus_distance[at] if self.thin_lens else None, lights)
