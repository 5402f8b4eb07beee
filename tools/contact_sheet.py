"""A contact sheet of a few seconds of a Groove MIDI Dataset performance played by the default (human)
drummer: frames of one render at even steps, tiled with their times, into docs/contact_sheet.jpg.

    .venv/bin/python tools/contact_sheet.py            # about a minute on 2 cores
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

SONG = REPO / "tests" / "data" / "corpus" / "real_drums" / "gmd_drummer1_session1_1_funk_80_beat_4-4.mid"
OUT = REPO / "docs" / "contact_sheet.jpg"
START_S, STEP_S, COLUMNS, ROWS = 4.0, 1 / 8, 4, 3     # 12 frames, an eighth of a second apart
SIZE = ["render.width=320", "render.height=180"]


def main() -> int:
    from mvrender.fsio import atomic_path
    from mvrender.pipeline import Request, config_of, frame_renderer, read_song

    req = Request(midi=SONG, config="preview", overrides=tuple(SIZE))
    song, cfg = read_song(req), config_of(req)
    times = START_S + STEP_S * np.arange(COLUMNS * ROWS)
    renderer = frame_renderer(song, cfg, song.motion(times))
    w, h = cfg.render.width, cfg.render.height
    sheet = Image.new("RGB", (COLUMNS * w, ROWS * h))
    draw = ImageDraw.Draw(sheet)
    for i, t in enumerate(times):
        _, rgb = renderer.render(i)
        x, y = (i % COLUMNS) * w, (i // COLUMNS) * h
        sheet.paste(Image.fromarray(rgb[..., :3]), (x, y))
        draw.text((x + 6, y + 4), f"{t:.3f} s", fill=(255, 255, 255))
    with atomic_path(OUT) as tmp:
        sheet.save(tmp, format="JPEG", quality=85, optimize=True)   # small in the repository
    print(f"wrote {OUT.relative_to(REPO)}: {len(times)} frames of {SONG.name} from {START_S:g} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
