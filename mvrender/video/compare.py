"""Regression compares of two renders: relative MSE on linear radiance, SSIM, and a false-colour diff.

- relMSE = mean((a − b)² / (b² + ε)) over pixels and channels, ε = 1e-2 (Mitsuba's test metric family:
  insensitive to absolute brightness, not dominated by dark pixels). ``b`` is the reference.
- SSIM: the structural similarity of the two images' luma after the same tonemap (sRGB clamp), with an
  11×11 Gaussian window (σ = 1.5), K1 = 0.01, K2 = 0.03 (Wang et al. 2004); 1 means identical.
  ``dssim`` = 1 − SSIM, so both metrics grow with the difference.

PNG inputs are linearised from sRGB. ``temporal_flicker`` measures frame-to-frame noise of a sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from mvrender.errors import MvrenderError
from mvrender.fsio import atomic_path

EPS = 1e-2


def load_linear(path: Path) -> np.ndarray:
    path = Path(path)
    if not path.exists():
        raise MvrenderError("file not found", path=path)
    if path.suffix.lower() == ".exr":
        from mvrender.video.exr import read_exr

        return read_exr(path)
    try:
        with Image.open(path) as im:
            srgb = np.asarray(im.convert("RGB"), dtype=np.float32) / 255.0
    except OSError as exc:
        raise MvrenderError(f"cannot read image: {exc}", path=path) from None
    return srgb_to_linear(srgb)


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def relative_mse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean((a - b) ** 2 / (b * b + EPS)))


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM of the sRGB luma of two linear images (H, W, 3)."""
    from scipy.ndimage import gaussian_filter

    w = np.array([0.2126, 0.7152, 0.0722])
    x, y = (linear_to_srgb(np.asarray(im, dtype=np.float64)) @ w for im in (a, b))
    blur = lambda im: gaussian_filter(im, 1.5, truncate=3.5, mode="reflect")  # noqa: E731  11×11 window
    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return float(np.mean(s))


def diff_image(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 false colour of the per-pixel relative error: black → blue → yellow → red."""
    e = np.mean((a - b) ** 2 / (b * b + EPS), axis=-1)
    x = np.clip(np.log10(e + 1e-6) / 6.0 + 1.0, 0.0, 1.0)  # 1e-6 → 0, 1 → 1
    stops = np.array([[0, 0, 0], [0.1, 0.2, 0.9], [1.0, 0.9, 0.1], [1.0, 0.1, 0.05]])
    pos = x * (len(stops) - 1)
    i = np.clip(pos.astype(int), 0, len(stops) - 2)
    f = (pos - i)[..., None]
    rgb = stops[i] * (1 - f) + stops[i + 1] * f
    return (rgb * 255 + 0.5).astype(np.uint8)


@dataclass(frozen=True)
class Comparison:
    relmse: float
    ssim: float

    @property
    def dssim(self) -> float:
        return 1.0 - self.ssim

    def value(self, metric: str) -> float:
        return {"relmse": self.relmse, "dssim": self.dssim}[metric]

    def __str__(self) -> str:
        return (f"relMSE {self.relmse:.6g} (linear, eps {EPS:g})  "
                f"SSIM {self.ssim:.6f} (sRGB luma, 11x11 gaussian)")


def compare_images(a: np.ndarray, b: np.ndarray, diff: Path | None = None) -> Comparison:
    """``a`` against the reference ``b`` (both linear (H, W, 3)); optionally write the diff image."""
    if a.shape != b.shape:
        raise MvrenderError(f"sizes differ: {a.shape[1]}x{a.shape[0]} vs {b.shape[1]}x{b.shape[0]}")
    if diff is not None:
        with atomic_path(diff) as tmp:  # PIL picks the format by the name's suffix, which the temp keeps
            Image.fromarray(diff_image(a, b)).save(tmp)
    return Comparison(relative_mse(a, b), ssim(a, b))


def compare_files(a: Path, b: Path, diff: Path | None = None) -> Comparison:
    A, B = load_linear(a), load_linear(b)
    if A.shape != B.shape:
        raise MvrenderError(f"sizes differ: {A.shape[1]}x{A.shape[0]} vs {B.shape[1]}x{B.shape[0]}", path=a)
    return compare_images(A, B, diff)


def temporal_flicker(frames: list[np.ndarray], mask: np.ndarray | None = None) -> float:
    """Mean frame-to-frame RMS difference of 8-bit frames (F, H, W, 3) in levels, over ``mask`` (H, W)
    pixels (e.g. those nothing moves in): the flicker a viewer sees on a static camera."""
    f = [np.asarray(x, dtype=np.float64) for x in frames]
    if len(f) < 2:
        return 0.0
    sel = (slice(None), slice(None)) if mask is None else (mask,)
    return float(np.mean([np.sqrt(np.mean((f[i] - f[i - 1])[sel] ** 2)) for i in range(1, len(f))]))
