"""Linear EXR frames through the OpenEXR package (half-float ZIP by default).

A sequence for compositing is one file per frame, named by the song's frame number (``000123.exr``,
:func:`exr_frame_path`), written atomically (:func:`write_exr_frame`, through fsio.atomic_path).
Half ZIP costs ~80 ms at 1280×720 (shared/PERF.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from mvrender.errors import MvrenderError
from mvrender.fsio import atomic_path


def write_exr(path: Path, linear: np.ndarray, half: bool = True) -> None:
    """Write (H, W, 3) linear RGB or (H, W, 4) premultiplied RGBA, ZIP-compressed, half or full float."""
    data = np.ascontiguousarray(linear, dtype=np.float16 if half else np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGBA" if data.shape[-1] == 4 else "RGB": data}) as f:
        f.write(str(path))


def exr_frame_path(directory: Path, frame_number: int) -> Path:
    return Path(directory) / f"{int(frame_number):06d}.exr"


def write_exr_frame(directory: Path, frame_number: int, linear: np.ndarray, half: bool = True) -> Path:
    """Write one frame of an EXR sequence atomically; returns its path."""
    path = exr_frame_path(directory, frame_number)
    with atomic_path(path) as tmp:
        write_exr(tmp, linear, half)
    return path


def read_exr(path: Path) -> np.ndarray:
    """(H, W, 3) float32 linear RGB of an EXR file (an RGBA file's alpha is left out)."""
    try:
        with OpenEXR.File(str(path)) as f:
            ch = f.channels()
            for key in ("RGB", "RGBA"):
                if key in ch:
                    return np.asarray(ch[key].pixels, dtype=np.float32)[..., :3]
            planes = [ch[c].pixels for c in ("R", "G", "B")]
            return np.stack(planes, -1).astype(np.float32)
    except (OSError, RuntimeError, KeyError) as exc:
        raise MvrenderError(f"cannot read EXR image: {exc}", path=path) from None
