""""Render this frame": a draft path-traced still of the page's view, from a Mitsuba scene that is kept
between clicks. The scene of one look (the config and stage being edited, at the draft's size) is loaded
once (scene.view.LoadedScene); each click poses it at its time, puts the camera where the page's is and
renders it, denoised and tonemapped as a frame of the video is (video.frames).
"""

from __future__ import annotations

import numpy as np

from mvrender import pipeline
from mvrender.config import Config
from mvrender.scene.camera import CameraTrack
from mvrender.scene.stage import look_at_matrix


class DraftRenderer:
    """The loaded scene of ``song`` in the look of ``cfg`` (its render settings, stage and cues)."""

    def __init__(self, song, cfg: Config, variant: str | None = None):
        from mvrender.scene.view import LoadedScene, Staging
        from mvrender.variant import choose_variant
        from mvrender.video.frames import make_denoiser

        self.variant = choose_variant(variant)
        self.song, self.cfg = song, cfg
        events = song.motion(np.zeros(1)).events
        self.staging = Staging(pipeline.scene_plan(song, cfg, events))
        motion = song.motion(np.zeros(1))
        self.scene = LoadedScene(self.staging.plan, self.staging, motion,
                                 self.track((0.0, 1.6, -3.0), (0.0, 0.9, 0.0), cfg.camera.fov))
        self.denoiser = make_denoiser(cfg.render.denoise, self.variant, cfg.render.denoise_quality)

    def track(self, position, target, fov: float) -> CameraTrack:
        """The camera at ``position`` looking at ``target`` (metres), ``fov`` degrees across the width;
        in focus at ``camera.focus_distance`` with ``focus = "distance"``, else at the target."""
        cam = self.cfg.camera
        o, g = np.asarray(position, np.float64), np.asarray(target, np.float64)
        focus = cam.focus_distance if cam.focus == "distance" else max(float(np.linalg.norm(g - o)), 0.06)
        return CameraTrack(look_at_matrix(o, g)[None], np.array([float(fov)]), np.array([float(focus)]))

    def render(self, time_s: float, position, target, fov: float) -> np.ndarray:
        """(H, W, 3) uint8 sRGB: the song at ``time_s`` seen from the view, at the config's spp."""
        import mitsuba as mi

        from mvrender.video.frames import tonemap

        r = self.cfg.render
        motion = self.song.motion(np.array([float(time_s)]))
        self.scene.apply(motion, 0, self.track(position, target, fov), 0, self.staging.lights_at(time_s))
        linear = np.asarray(mi.render(self.scene.scene, seed=r.seed, spp=r.spp), dtype=np.float32)[..., :3]
        if self.denoiser is not None:
            linear = self.denoiser(linear)
        return tonemap(linear, r.tonemap, r.exposure)
