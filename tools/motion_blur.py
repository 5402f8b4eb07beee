"""Motion blur before and after streaks: the demo's fastest stroke (11.25 s) at the preview preset, cropped
around the hands and enlarged, into docs/motion_blur.jpg. Left to right: the old preview (two sub-frames,
two ghost hands), the preview (one sub-frame smeared into streaks, at the same cost) and the motion blur
both stand for (32 sub-frames, 1024 spp, no denoiser).

    .venv/bin/python tools/motion_blur.py            # about two minutes on 2 cores
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

OUT = REPO / "docs" / "motion_blur.jpg"
TIME_S = 11.25
CROP = (270, 66, 402, 162)          # x0, y0, x1, y1 of the 640x360 frame
SCALE = 3
PANELS = [
    ("2 sub-frames (before)", ["render.motion_samples=2", "render.motion_streaks=false"]),
    ("1 sub-frame + streaks (preview)", []),
    ("32 sub-frames, 1024 spp", ["render.motion_samples=32", "render.motion_streaks=false", "render.spp=1024",
                                 "render.denoise=off"]),
]


def main() -> int:
    from mvrender.fsio import atomic_path
    from mvrender.pipeline import Request, config_of, demo_request, frame_renderer, read_song

    warnings.simplefilter("ignore")
    song = read_song(demo_request())
    x0, y0, x1, y1 = CROP
    w, h = (x1 - x0) * SCALE, (y1 - y0) * SCALE
    sheet = Image.new("RGB", (len(PANELS) * (w + 6) - 6, h + 22), (16, 16, 18))
    draw = ImageDraw.Draw(sheet)
    for k, (label, overrides) in enumerate(PANELS):
        cfg = config_of(Request(midi=demo_request().midi, config="preview", overrides=tuple(overrides)))
        _, rgb = frame_renderer(song, cfg, song.motion(np.array([TIME_S]))).render(0)
        crop = Image.fromarray(rgb).crop(CROP).resize((w, h), Image.LANCZOS)
        sheet.paste(crop, (k * (w + 6), 22))
        draw.text((k * (w + 6) + 4, 5), label, fill=(220, 220, 220))
        print(f"{label}: done", flush=True)
    with atomic_path(OUT) as tmp:
        sheet.save(tmp, format="JPEG", quality=88)
    print(OUT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
