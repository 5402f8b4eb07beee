"""Render frames: one loaded scene, updated per (sub-)frame, then denoise and tonemap to 8-bit sRGB.

Motion blur: a frame with ``render.motion_blur = s`` (shutter, a fraction of the frame) is the average of
K = ``render.motion_samples`` renders at the sub-frame times t + s·((k + ½)/K − ½)/fps, each with its
share of the frame's spp, so blur costs no extra samples; each sub-frame costs one ``params.update()``
(BVH rebuild, ~70 ms here) and splitting 4 spp into 2 × 2 raises the denoised error by ~15% (4 × 1: 20%).
The camera and the light cues move within the shutter too; a director's cut never falls inside a frame.

Sample pattern over time: by default every frame uses the same seed (``render.seed_per_frame = false``).
Measured on 12 demo frames at 640×360, 4 spp, static three-quarter camera, frame-to-frame RMS in 8-bit
levels on the pixels nothing moves in: raw 12.2 with a new seed per frame, 0 with a fixed one; OIDN 5.2
with a new seed per frame (the old preview), 0.23 fixed; the preview now (OIDN fast, fixed seed, 2
sub-frames) 0.44. The error of one frame against a 256-spp reference does not depend on the seed.

Denoising on the CPU: OIDN 'fast' takes 0.12 s at 640×360 against 0.22 s for 'high' (and 'balanced',
which gives the same result here) for +3% sRGB MSE (6.3e-4 vs 6.1e-4); the filter is built once.
Together these pay for the second sub-frame: the preview costs 1.38 CPU-s per frame against 1.43
before (measured side by side); light cues add ~0.02 CPU-s (a few emitter writes in the same update).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mvrender.animation.motion import Motion
from mvrender.config import Config
from mvrender.errors import MvrenderError
from mvrender.fsio import atomic_path
from mvrender.scene.camera import CameraTrack
from mvrender.scene.update import interpolate_motion
from mvrender.scene.view import LoadedScene, ScenePlan, Staging
from mvrender.variant import choose_variant

MotionAt = Callable[[np.ndarray], Motion]   # seconds (T,) → the Motion at those times


def subframe_offsets(cfg: Config) -> np.ndarray:
    """(K,) seconds from the frame time to each sub-frame, centred on the frame."""
    r = cfg.render
    K = r.subframes
    return r.motion_blur * ((np.arange(K) + 0.5) / K - 0.5) / r.fps


BLOCK = 64   # frames whose sub-frame poses and cameras are computed together (on demand, cached)


class FrameRenderer:
    """Holds one loaded Mitsuba scene for a song; renders any frame of its Motion.

    plan      : the scene to build (scene.view.ScenePlan: kit, skeleton, config, events, meter)
    motion    : the Motion at the frame times (frame i is the song's frame i)
    motion_at : the Motion at other times, for motion-blur sub-frames (exact poses); None: sub-frames
                interpolate ``motion``'s frames
    Sub-frame poses and camera states are computed per block of frames, when a frame of it is asked for.
    """

    def __init__(self, plan: ScenePlan, motion: Motion, motion_at: MotionAt | None = None,
                 variant: str | None = None):
        import mitsuba as mi

        self.variant = choose_variant(variant)
        self.mi = mi
        self.cfg = cfg = plan.cfg
        self.motion, self.motion_at = motion, motion_at
        r = cfg.render
        self.K = r.subframes
        self.spp_k = [r.spp // self.K + (1 if k < r.spp % self.K else 0) for k in range(self.K)]
        self.frame_times = np.asarray(motion.frame_times, dtype=np.float64)
        self.sub_times = (self.frame_times[:, None] + subframe_offsets(cfg)[None]).ravel()
        self.staging = Staging(plan)
        self.cues = self.staging.cues
        # the poses and cameras of the two blocks last asked for
        self._block = functools.lru_cache(maxsize=2)(self._make_block)
        first, track = self._block(0)
        self.scene = LoadedScene(plan, self.staging, first, track)
        self.denoiser = make_denoiser(r.denoise, self.variant, r.denoise_quality)
        # the denoiser's albedo and normal guides: a primary-ray AOV pass, 1 spp a sub-frame
        self.aov = (mi.load_dict({"type": "aov", "aovs": "albedo:albedo,nn:sh_normal"})
                    if r.denoise_aux and self.denoiser is not None and not cfg.output.alpha else None)
        # streaks: where each pixel's surface goes over its sub-frame's slice of the shutter
        streaks = r.motion_streaks and r.motion_blur > 0 and not cfg.output.alpha
        if streaks and self.variant.startswith("scalar"):
            warnings.warn("mvrender: render.motion_streaks needs a vectorised variant (its pass reads the "
                          f"shapes' ids); {self.variant} renders the sub-frames without streaks",
                          RuntimeWarning)
            streaks = False
        self.streaks = Streaks(self) if streaks else None

    # -- sub-frames --------------------------------------------------------------------------------------
    def block_frames(self, b: int) -> tuple[int, int]:
        """The frames [f0, f1) of block ``b``."""
        return b * BLOCK, min((b + 1) * BLOCK, len(self.frame_times))

    def _make_block(self, b: int) -> tuple[Motion, CameraTrack]:
        """Poses and camera at the sub-frame times of the frames of block ``b`` (``_block``: cached)."""
        K = self.K
        f0, f1 = self.block_frames(b)
        times = self.sub_times[f0 * K:f1 * K]
        if K == 1:
            motion = self.motion.frames(f0, f1)
        elif self.motion_at is not None:
            motion = self.motion_at(times)
        else:
            motion = interpolate_motion(self.motion, times)
        track = self.staging.camera(times, np.repeat(self.frame_times[f0:f1], K), motion)
        return motion, track

    def subframe_motion(self, frame: int) -> Motion:
        """The Motion at the K sub-frame times of ``frame``."""
        motion, _ = self._block(frame // BLOCK)
        j = (frame % BLOCK) * self.K
        return motion.frames(j, j + self.K)

    def camera(self, frame: int) -> CameraTrack:
        """The camera at the K sub-frame times of ``frame``."""
        _, track = self._block(frame // BLOCK)
        j = (frame % BLOCK) * self.K
        return CameraTrack(track.to_world[j:j + self.K], track.fov[j:j + self.K],
                           track.focus_distance[j:j + self.K])

    # -- frames -----------------------------------------------------------------------------------------
    def frame_number(self, frame: int) -> int:
        """The song's frame number of the Motion's frame ``frame`` (for file names and seeds)."""
        return int(round(float(self.frame_times[frame]) * self.cfg.render.fps))

    def _seed(self, frame: int, k: int) -> int:
        r = self.cfg.render
        base = r.seed * 1_000_003
        if r.seed_per_frame:
            base += self.frame_number(frame) * self.K
        return int(base + k) & 0x7FFFFFFF

    def render_linear(self, frame: int, seed: int | None = None) -> np.ndarray:
        """(H, W, 3) float32 linear radiance of one frame of the motion (the mean of its sub-frames)."""
        return self.render_passes(frame, seed)[0]

    def render_passes(self, frame: int, seed: int | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """The frame's linear radiance (H, W, 3) float32 and, with ``render.denoise_aux``, its denoiser
        guides (H, W, 6): albedo then shading normal, each the mean over the sub-frames (else None)."""
        motion, track = self._block(frame // BLOCK)
        acc, aux = None, None
        for k in range(self.K):
            j = (frame % BLOCK) * self.K + k
            t = float(self.sub_times[frame * self.K + k])
            self.scene.apply(motion, j, track, j, self.staging.lights_at(t))
            s = self._seed(frame, k) if seed is None else (seed + k) & 0x7FFFFFFF
            img = np.asarray(self.mi.render(self.scene.scene, seed=s, spp=self.spp_k[k]), dtype=np.float32)
            if self.streaks is not None:
                img = self.streaks.smear(img, frame, k, track, j, s)
            acc = img * self.spp_k[k] if acc is None else acc + img * self.spp_k[k]
            if self.aov is not None:
                guide = np.asarray(self.mi.render(self.scene.scene, integrator=self.aov, seed=s, spp=1),
                                   dtype=np.float32)
                aux = guide if aux is None else aux + guide
        return acc / float(sum(self.spp_k)), (None if aux is None else aux / self.K)

    def render(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """(linear float32 (H, W, 3) after denoising, sRGB uint8 (H, W, 3)); with ``output.alpha`` both
        have 4 channels: premultiplied linear RGBA and straight-alpha sRGB RGBA (see alpha_frame)."""
        lin, aux = self.render_passes(frame)
        r = self.cfg.render
        if self.cfg.output.alpha:
            return alpha_frame(lin, self.denoiser, r.tonemap, r.exposure)
        if self.denoiser is not None:
            lin = self.denoiser(lin) if aux is None else self.denoiser(lin, aux)
        return lin, tonemap(lin, r.tonemap, r.exposure)


def make_denoiser(mode: str, variant: str, quality: str = "high"):
    """A function (H, W, 3) → (H, W, 3) or None. 'auto': OIDN on the CPU when available (OptiX on CUDA)."""
    if mode == "off":
        return None
    if mode == "optix" and not variant.startswith("cuda"):
        warnings.warn("mvrender: denoise = 'optix' needs CUDA; using pyoidn", RuntimeWarning)
    if mode in ("optix", "auto") and variant.startswith("cuda"):
        return _Optix(fallback=lambda: make_denoiser("pyoidn", "llvm_ad_rgb", quality))
    try:
        import pyoidn
    except ImportError:
        if mode == "pyoidn":
            raise
        return None
    return _Oidn(pyoidn, quality)


class _Optix:
    """Mitsuba's OptiX denoiser (CUDA variants), one per image size; if OptiX cannot start (no driver
    support), a warning and OIDN instead."""

    def __init__(self, fallback):
        self.cache: dict = {}
        self.fallback = fallback
        self.oidn = None

    def __call__(self, img: np.ndarray, aux: np.ndarray | None = None) -> np.ndarray:
        """Denoise (H, W, 3); the guides ``aux`` go to OIDN's fallback only (OptiX takes the colour alone
        here: its normals must be in the sensor's frame, which this call does not know)."""
        if self.oidn is not None:
            return self.oidn(img) if aux is None else self.oidn(img, aux)
        import mitsuba as mi

        try:
            key = img.shape[:2]
            if key not in self.cache:
                self.cache[key] = mi.OptixDenoiser(input_size=[img.shape[1], img.shape[0]])
            return np.asarray(self.cache[key](mi.TensorXf(np.ascontiguousarray(img, dtype=np.float32))),
                              dtype=np.float32)[..., :3]
        except Exception as exc:  # noqa: BLE001 - any OptiX failure: denoise on the CPU instead
            warnings.warn(f"mvrender: OptiX denoiser unavailable ({exc}); using pyoidn", RuntimeWarning)
            self.oidn = self.fallback() or (lambda x, aux=None: x)
            return self.oidn(img) if aux is None else self.oidn(img, aux)


class _Oidn:
    """One OIDN device and filter, reused for every frame of the same size."""

    def __init__(self, pyoidn, quality: str):
        self.oidn = pyoidn
        self.quality = {"fast": pyoidn.OIDN_QUALITY_FAST, "high": pyoidn.OIDN_QUALITY_HIGH}[quality]
        self.device = pyoidn.Device()
        self.device.commit()
        self.shape = None
        self.filter = None

    def __call__(self, img: np.ndarray, aux: np.ndarray | None = None) -> np.ndarray:
        """Denoise (H, W, 3) linear radiance; ``aux`` (H, W, 6): albedo and normal guides, or None."""
        o = self.oidn
        key = (img.shape, aux is not None)
        if key != self.shape:
            if self.filter is not None:
                self.filter.release()
            self.src = np.zeros(img.shape, dtype=np.float32)
            self.out = np.zeros(img.shape, dtype=np.float32)
            self.filter = o.Filter(self.device, "RT")
            self.filter.set_image(o.OIDN_IMAGE_COLOR, self.src, o.OIDN_FORMAT_FLOAT3)
            if aux is not None:
                self.albedo = np.zeros(img.shape, dtype=np.float32)
                self.normal = np.zeros(img.shape, dtype=np.float32)
                self.filter.set_image(o.OIDN_IMAGE_ALBEDO, self.albedo, o.OIDN_FORMAT_FLOAT3)
                self.filter.set_image(o.OIDN_IMAGE_NORMAL, self.normal, o.OIDN_FORMAT_FLOAT3)
            self.filter.set_image(o.OIDN_IMAGE_OUTPUT, self.out, o.OIDN_FORMAT_FLOAT3)
            self.filter.set_bool("hdr", True)
            self.filter.set_int("quality", self.quality)
            self.filter.commit()
            self.shape = key
        np.copyto(self.src, img)
        if aux is not None:
            np.copyto(self.albedo, np.clip(aux[..., :3], 0.0, 1.0))
            np.copyto(self.normal, np.clip(aux[..., 3:6], -1.0, 1.0))
        self.filter.execute()
        return self.out.copy()


def tonemap(linear: np.ndarray, mode: str = "filmic", exposure: float = 0.0) -> np.ndarray:
    """Linear radiance → 8-bit sRGB. 'srgb': clamp; 'filmic': ACES-like (Narkowicz fit) shoulder."""
    return _to_8bit(display(linear, mode, exposure))


def display(linear: np.ndarray, mode: str = "filmic", exposure: float = 0.0) -> np.ndarray:
    """Linear radiance → sRGB-encoded float in 0..1 (what ``tonemap`` quantises)."""
    x = np.maximum(linear, 0.0) * (2.0 ** exposure)
    if mode == "filmic":
        x = x * 0.8
        x = np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _to_8bit(x: np.ndarray) -> np.ndarray:
    return (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def alpha_frame(img: np.ndarray, denoiser, mode: str = "filmic", exposure: float = 0.0):
    """A transparent frame from the film (scene/catcher.py): ``img`` (H, W, 4) premultiplied RGBA, or
    (H, W, 7) with the shadow catcher's floor, lit and shadowed channels.

    Returns (linear (H, W, 4) float32 premultiplied RGBA, sRGB (H, W, 4) uint8 with straight alpha: what
    PNG, ProRes 4444 and VP9 expect). The colour (premultiplied, over black) is denoised, the alpha is
    not; the shadow on the floor (a black layer under the drummer, see floor_shadow) is smoothed on its own.
    The colour is tonemapped un-premultiplied, then laid over the shadow in display space, the way an
    editor composites the frame."""
    rgb = img[..., :3] if denoiser is None else denoiser(np.ascontiguousarray(img[..., :3]))
    a = np.clip(img[..., 3], 0.0, 1.0)
    rgb = rgb * (a > 0)[..., None]          # nothing where no camera ray hit (the denoiser may spread)
    shadow = np.zeros_like(a)
    if img.shape[-1] >= 7 and img[..., 4].any():
        shadow = floor_shadow(img[..., 4], img[..., 5], img[..., 6], smooth=denoiser is not None)
        shadow = np.clip(shadow, 0.0, 1.0 - a)
    alpha = a + shadow
    colour = display(rgb / np.maximum(a, 1e-6)[..., None], mode, exposure)
    straight = colour * (a / np.maximum(alpha, 1e-6))[..., None]
    linear = np.concatenate([rgb, alpha[..., None]], -1).astype(np.float32)
    return linear, np.concatenate([_to_8bit(straight), _to_8bit(alpha)[..., None]], -1)


SHADOW_SIGMA = 2.0   # pixels


def floor_shadow(floor: np.ndarray, lit: np.ndarray, shadowed: np.ndarray, smooth: bool) -> np.ndarray:
    """(H, W) opacity of the floor's shadow: the share of the direct light that the kit and the drummer
    block (shadowed / lit), times the share of the pixel that is floor. ``smooth``: averaged over a
    Gaussian of SHADOW_SIGMA pixels, weighted by the floor's share, so nothing spreads from the drummer.
    Measured on the demo at 640×360, 4 spp, 2 light samples: 0.043 RMS from a 64-spp shadow raw, 0.011
    smoothed (in ~10 ms), 0.010 through OIDN (in ~0.35 s)."""
    s = floor * np.clip(shadowed / np.maximum(lit, 1e-12), 0.0, 1.0) * (lit > 0)
    if smooth:
        from scipy.ndimage import gaussian_filter

        s = floor * gaussian_filter(s, SHADOW_SIGMA) / np.maximum(gaussian_filter(floor, SHADOW_SIGMA), 1e-6)
    return s


def write_still(output: Path, linear: np.ndarray, rgb: np.ndarray, exr_half: bool = True) -> Path:
    """One rendered frame → ``output`` (.png sRGB, or .exr linear), written atomically; RGBA when the
    frame has alpha (straight in the PNG, premultiplied in the EXR)."""
    from PIL import Image

    from mvrender.video.exr import write_exr

    output = Path(output)
    with atomic_path(output) as tmp:
        if output.suffix.lower() == ".exr":
            write_exr(tmp, linear, half=exr_half)
        else:
            Image.fromarray(rgb).save(tmp, format="PNG")
    return output


def check_still_args(output: Path, time_s: float) -> None:
    """A still's output name and time, checked before anything is computed (MvrenderError)."""
    output = Path(output)
    if output.suffix.lower() not in (".png", ".exr"):
        raise MvrenderError(f"a still is .png or .exr, got {output.suffix or 'no suffix'}", path=output,
                            field="-o")
    if not np.isfinite(time_s) or time_s < 0:
        raise MvrenderError(f"{time_s} is not a time >= 0 in seconds", field="--time")


class Streaks:
    """``render.motion_streaks`` for a FrameRenderer: per sub-frame, the primary-ray pass, the moving
    meshes posed at the start and end of the sub-frame's slice of the shutter, and the smear
    (video.streaks)."""

    def __init__(self, fr: FrameRenderer):
        import drjit as dr

        from mvrender.scene.update import interpolate_motion as lerp
        from mvrender.video import streaks

        self.fr, self.lib = fr, streaks
        self.pass_ = fr.mi.load_dict({"type": "aov", "aovs": streaks.AOVS})
        r = fr.cfg.render
        half = 0.5 * r.motion_blur / r.fps / fr.K                # half a slice, seconds
        self.ends = np.stack([fr.sub_times - half, fr.sub_times + half], axis=1).ravel()
        self._motion_at = fr.motion_at or (lambda times: lerp(fr.motion, times))
        self._ends = functools.lru_cache(maxsize=2)(self._make_ends)   # as FrameRenderer._block
        scene = fr.scene.scene          # the pass writes each shape's registry id (the pointer's index)
        ids = np.asarray(dr.reinterpret_array(fr.mi.UInt32, scene.shapes_dr())).astype(np.int64)
        index = {s.id(): int(i) for s, i in zip(scene.shapes(), ids)}
        parts = fr.scene.parts
        self.faces = {name: (index[name], np.asarray(g.faces, dtype=np.int64))
                      for name, g in [*parts.moving.items(), *parts.skinned.items()] if name in index}

    def _make_ends(self, b: int):
        """The Motion at both ends of every sub-frame's slice of the frames of block ``b`` (``_ends``)."""
        K = self.fr.K
        f0, f1 = self.fr.block_frames(b)
        return self._motion_at(self.ends[2 * f0 * K:2 * f1 * K])

    def smear(self, img: np.ndarray, frame: int, k: int, track: CameraTrack, at: int,
              seed: int) -> np.ndarray:
        """Sub-frame ``k`` of ``frame`` (the scene posed at it, rendered as ``img``) smeared over its slice;
        ``track`` row ``at`` its camera."""
        fr, mi = self.fr, self.fr.mi
        aov = np.asarray(mi.render(fr.scene.scene, integrator=self.pass_, seed=seed, spp=1), dtype=np.float32)
        motion, j = self._ends(frame // BLOCK), 2 * ((frame % BLOCK) * fr.K + k)
        now = fr.scene.posed                                     # as the sub-frame was rendered
        start, end = fr.scene.poser.pose(motion, j), fr.scene.poser.pose(motion, j + 1)
        meshes = {i: (f, now[n][0].astype(np.float64), start[n][0].astype(np.float64),
                      end[n][0].astype(np.float64)) for n, (i, f) in self.faces.items()}
        flow = self.lib.pixel_motion(aov, meshes, track.to_world[at], float(track.fov[at]))
        return self.lib.streak(img, flow, aov[..., 3], seed=seed)
