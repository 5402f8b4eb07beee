"""Linear EXR frames through the OpenEXR package (half-float ZIP by default)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from mvrender.errors import MvrenderError


def write_exr(path: Path, linear: np.ndarray, half: bool = True) -> None:
    """Write (H, W, 3) linear RGB."""
    data = np.ascontiguousarray(linear, dtype=np.float16 if half else np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": data}) as f:
        f.write(str(path))


def read_exr(path: Path) -> np.ndarray:
    """(H, W, 3) float32 linear RGB of an EXR file."""
    try:
        with OpenEXR.File(str(path)) as f:
            ch = f.channels()
            if "RGB" in ch:
                return np.asarray(ch["RGB"].pixels, dtype=np.float32)[..., :3]
            planes = [ch[c].pixels for c in ("R", "G", "B")]
            return np.stack(planes, -1).astype(np.float32)
    except (OSError, RuntimeError, KeyError) as exc:
        raise MvrenderError(f"cannot read EXR image: {exc}", path=path) from None
