"""Render frames: one loaded scene, updated per frame, then denoise and tonemap to 8-bit sRGB."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from mvrender.animation.kit import Kit
from mvrender.animation.motion import Motion
from mvrender.animation.poses import PoseLibrary
from mvrender.config import Config
from mvrender.scene.builder import collect_parts, scene_dict
from mvrender.scene.camera import camera_matrices
from mvrender.scene.stage import load_stage
from mvrender.scene.update import Poser, SceneUpdater
from mvrender.variant import choose_variant


def integrator_dict(cfg: Config) -> dict:
    return {"type": "path", "max_depth": cfg.render.max_depth}


def sensor_dict(cfg: Config, camera: np.ndarray) -> dict:
    import mitsuba as mi

    r = cfg.render
    return {
        "type": "perspective", "id": "camera", "fov": cfg.camera.fov, "fov_axis": "x",
        "to_world": mi.ScalarTransform4f(camera.tolist()),
        "sampler": {"type": r.sampler, "sample_count": r.spp, "seed": r.seed},
        "film": {"type": "hdrfilm", "width": r.width, "height": r.height, "pixel_format": "rgb",
                 # a 1-pixel box keeps the noise independent per pixel, which the denoiser relies on
                 "rfilter": {"type": "box" if r.denoise != "off" else "gaussian"}},
    }


class FrameRenderer:
    """Holds one loaded Mitsuba scene for a Motion; renders any frame of it."""

    def __init__(self, kit: Kit, lib: PoseLibrary, cfg: Config, motion: Motion, variant: str | None = None):
        import mitsuba as mi

        self.variant = choose_variant(variant)
        self.mi = mi
        self.cfg = cfg
        self.motion = motion
        stage = load_stage(cfg.stage)
        self.parts = collect_parts(kit, lib.skeleton, stage, cfg.render.detail)
        self.poser = Poser(self.parts, motion)
        self.cameras = camera_matrices(cfg.camera, motion.frame_times)
        posed = self.poser.pose(motion, 0)
        d = scene_dict(self.parts, stage, sensor_dict(cfg, self.cameras[0]), integrator_dict(cfg), posed)
        d["camera"] = d.pop("sensor")
        self.scene = mi.load_dict(d, optimize=False)
        self.updater = SceneUpdater(self.scene, self.parts.moving)
        self.denoiser = make_denoiser(cfg.render.denoise, self.variant)

    def render_linear(self, frame: int, seed: int | None = None) -> np.ndarray:
        """(H, W, 3) float32 linear radiance of one frame of the motion."""
        self.updater.apply(self.poser.pose(self.motion, frame), self.cameras[frame])
        s = self.cfg.render.seed * 1_000_003 + frame if seed is None else seed
        img = self.mi.render(self.scene, seed=int(s) & 0x7FFFFFFF, spp=self.cfg.render.spp)
        return np.asarray(img, dtype=np.float32)

    def render(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """(linear float32 (H, W, 3) after denoising, sRGB uint8 (H, W, 3))."""
        lin = self.render_linear(frame)
        if self.denoiser is not None:
            lin = self.denoiser(lin)
        return lin, tonemap(lin, self.cfg.render.tonemap, self.cfg.render.exposure)


def make_denoiser(mode: str, variant: str):
    """A function (H, W, 3) → (H, W, 3) or None. 'auto': OIDN on the CPU when available."""
    if mode == "off":
        return None
    if mode == "optix" and not variant.startswith("cuda"):
        warnings.warn("mvrender: denoise = 'optix' needs CUDA; using pyoidn", RuntimeWarning)
    if mode == "optix" and variant.startswith("cuda"):
        import mitsuba as mi

        cache = {}

        def optix(img):
            key = img.shape[:2]
            if key not in cache:
                cache[key] = mi.OptixDenoiser(input_size=[img.shape[1], img.shape[0]])
            return np.asarray(cache[key](mi.TensorXf(img)), dtype=np.float32)

        return optix
    try:
        import pyoidn
    except ImportError:
        if mode == "pyoidn":
            raise
        return None
    device = pyoidn.Device()
    device.commit()

    def oidn(img: np.ndarray) -> np.ndarray:
        src = np.ascontiguousarray(img, dtype=np.float32)
        out = np.zeros_like(src)
        f = pyoidn.Filter(device, "RT")
        f.set_image(pyoidn.OIDN_IMAGE_COLOR, src, pyoidn.OIDN_FORMAT_FLOAT3)
        f.set_image(pyoidn.OIDN_IMAGE_OUTPUT, out, pyoidn.OIDN_FORMAT_FLOAT3)
        f.set_bool("hdr", True)
        f.commit()
        f.execute()
        f.release()
        return out

    return oidn


def tonemap(linear: np.ndarray, mode: str = "filmic", exposure: float = 0.0) -> np.ndarray:
    """Linear radiance → 8-bit sRGB. 'srgb': clamp; 'filmic': ACES-like (Narkowicz fit) shoulder."""
    x = np.maximum(linear, 0.0) * (2.0 ** exposure)
    if mode == "filmic":
        x = x * 0.8
        x = np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    x = np.clip(x, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (srgb * 255.0 + 0.5).astype(np.uint8)
