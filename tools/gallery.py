"""Render the README's gallery: stills of every kit, several rigs, both bodies and the club stage, at the
preview preset (640×360), into docs/gallery/<name>.jpg. One command, rerun after any look change:

    .venv/bin/python tools/gallery.py              # all shots (~2 minutes on 2 cores)
    .venv/bin/python tools/gallery.py rock-front   # only the shots named

Each still is ``mvrender still`` of the demo song at one moment, with the profile's and the preset's
defaults (camera rig included) unless the shot names its own. A shot with the mannequin uses a copy of
the default profile with ``body = "mannequin"`` (its pose library is solved once, into the user cache).
The PNGs are written atomically and kept small (optimised, 8-bit).
"""

from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "gallery"
JPEG_QUALITY = 85      # about 50 KB a still: quick to open from the README's links
DEMO_MID = REPO / "demo" / "demo.mid"


@dataclass(frozen=True)
class Shot:
    name: str
    caption: str
    kit: str
    time_s: float
    sets: tuple[str, ...] = ()
    mannequin: bool = False


SHOTS = [
    Shot("rock", "red sparkle, traditional cymbals, a logo on the front head; the preset's rig", "rock", 6.2),
    Shot("jazz", "natural wood, hammered bells, a coated front head with a logo", "jazz", 6.2),
    Shot("metal", "black pearl wrap, clear batter heads, brilliant cymbals", "metal", 6.2),
    Shot("rock-lefty", "the rock kit mirrored for a left-handed drummer", "rock-lefty", 6.2),
    Shot("rock-front", "front", "rock", 11.6, ("camera.rig='front'",)),
    Shot("rock-hihat-close", "hihat-close: lathe grooves on the hats and the crash", "rock", 6.2,
         ("camera.rig='hihat-close'",)),
    Shot("jazz-kick-cam", "kick-cam: the pedal and its beater", "jazz", 4.1, ("camera.rig='kick-cam'",)),
    Shot("metal-overhead", "overhead", "metal", 12.3, ("camera.rig='overhead'",)),
    Shot("club-rock", "the club stage (--set stage=club)", "rock", 13.15, ("stage=club",)),
    Shot("club-metal-front", "the club stage, front", "metal", 6.2, ("stage=club", "camera.rig='front'")),
    Shot("rock-mannequin", "the mannequin (a profile with body = \"mannequin\")", "rock", 6.2,
         mannequin=True),
]


def mannequin_profile(folder: Path) -> Path | None:
    """The default profile with the mannequin body, or None when profiles have no body model."""
    import tomllib

    import tomli_w

    from mvrender.animation.profile import Body
    from mvrender.resources import data_dir

    if "model" not in Body.model_fields:
        return None
    doc = tomllib.loads((data_dir("poses") / "default.toml").read_text())
    doc.setdefault("profile", {}).setdefault("body", {})["model"] = "mannequin"
    path = folder / "mannequin.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


def shoot(shot: Shot, profile: Path | None) -> Path:
    """One still of ``shot`` into docs/gallery/, re-saved small (JPEG, ~50 KB) through atomic_path."""
    from PIL import Image

    from mvrender.fsio import atomic_path
    from mvrender.pipeline import Request, still

    req = Request(midi=DEMO_MID, kit=shot.kit, overrides=shot.sets,
                  **({"profile": profile} if profile is not None else {}))
    target = OUT / f"{shot.name}.jpg"
    with tempfile.TemporaryDirectory() as tmp:
        raw = still(req, shot.time_s, Path(tmp) / "still.png")
        with Image.open(raw) as im, atomic_path(target) as part:
            im.convert("RGB").save(part, format="JPEG", quality=JPEG_QUALITY, optimize=True)
    return target


def main(names: list[str]) -> int:
    chosen = [s for s in SHOTS if not names or s.name in names]
    unknown = set(names) - {s.name for s in SHOTS}
    if unknown:
        print(f"unknown shots: {', '.join(sorted(unknown))} (known: {', '.join(s.name for s in SHOTS)})")
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        mannequin = mannequin_profile(Path(tmp)) if any(s.mannequin for s in chosen) else None
        for shot in chosen:
            if shot.mannequin and mannequin is None:
                print(f"skipped {shot.name}: profiles have no body model")
                continue
            t = time.perf_counter()
            path = shoot(shot, mannequin if shot.mannequin else None)
            print(f"wrote {path.relative_to(REPO)} ({path.stat().st_size // 1024} KB, "
                  f"{time.perf_counter() - t:.1f} s)", flush=True)
    write_index()
    return 0


def write_index() -> None:
    """docs/gallery/README.md: every shot with its caption (made with the stills, never committed)."""
    from mvrender.fsio import write_text_atomic

    lines = ["# Gallery", "", "Stills of the demo song at the preview preset, by `tools/gallery.py`.", ""]
    for shot in SHOTS:
        if (OUT / f"{shot.name}.jpg").exists():
            sets = f" (`{' '.join(shot.sets)}`)" if shot.sets else ""
            lines += [f"**{shot.name}**: {shot.caption} (kit `{shot.kit}`, {shot.time_s:g} s{sets})", "",
                      f"![{shot.name}]({shot.name}.jpg)", ""]
    write_text_atomic(OUT / "README.md", "\n".join(lines))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
