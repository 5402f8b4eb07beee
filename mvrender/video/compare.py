"""Regression compares of two renders: relative MSE on linear radiance, and a false-colour diff image.

relMSE = mean((a − b)² / (b² + ε)) over pixels and channels, ε = 1e-2 (Mitsuba's test metric family:
insensitive to absolute brightness, not dominated by dark pixels). PNG inputs are linearised from sRGB.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from mvrender.errors import MvrenderError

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
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4).astype(np.float32)


def relative_mse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean((a - b) ** 2 / (b * b + EPS)))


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


def compare_files(a: Path, b: Path, diff: Path | None = None) -> float:
    A, B = load_linear(a), load_linear(b)
    if A.shape != B.shape:
        raise MvrenderError(f"sizes differ: {A.shape[1]}x{A.shape[0]} vs {B.shape[1]}x{B.shape[0]}", path=a)
    if diff is not None:
        Image.fromarray(diff_image(A, B)).save(diff)
    return relative_mse(A, B)
