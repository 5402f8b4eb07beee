"""Draw the front-head logos of the shipped kits (kits/logo-<kit>.png, RGBA): `python tools/kit_logos.py`.

They are ordinary user images as far as mvrender is concerned (``front_head = "logo-rock.png"`` in a kit
file); this script only makes them reproducible. Uses Pillow's bundled scalable font.
"""

from __future__ import annotations

from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

KITS = Path(__file__).resolve().parents[1] / "kits"


def _font(size: int) -> ImageFont.FreeTypeFont:
    return ImageFont.load_default(size=size)


def rock() -> Image.Image:
    """A red disc in a white ring, the name across it (on a black front head)."""
    im = Image.new("RGBA", (800, 800), (0, 0, 0, 0))
    d = ImageDraw.Draw(im)
    d.ellipse((20, 20, 780, 780), outline=(238, 236, 230, 255), width=34)
    d.ellipse((90, 90, 710, 710), fill=(200, 24, 30, 255))
    d.rectangle((0, 320, 800, 480), fill=(238, 236, 230, 255))
    d.text((400, 402), "MVRENDER", fill=(20, 20, 22, 255), font=_font(118), anchor="mm")
    return im


def jazz() -> Image.Image:
    """A dark brown oval badge with cream lettering (on a coated front head)."""
    im = Image.new("RGBA", (900, 420), (0, 0, 0, 0))
    d = ImageDraw.Draw(im)
    brown, cream = (74, 40, 20, 255), (236, 226, 200, 255)
    d.rounded_rectangle((10, 10, 890, 410), radius=200, fill=brown)
    d.rounded_rectangle((34, 34, 866, 386), radius=178, outline=cream, width=8)
    d.text((450, 180), "Jazz", fill=cream, font=_font(200), anchor="mm")
    d.text((450, 320), "MVRENDER DRUM CO.", fill=cream, font=_font(56), anchor="mm")
    return im


def metal() -> Image.Image:
    """Silver letters over a red slash (on a black front head)."""
    im = Image.new("RGBA", (1000, 420), (0, 0, 0, 0))
    d = ImageDraw.Draw(im)
    d.polygon([(40, 330), (960, 150), (960, 230), (40, 410)], fill=(190, 16, 20, 255))
    d.text((500, 200), "METAL", fill=(214, 218, 226, 255), font=_font(230), anchor="mm",
           stroke_width=8, stroke_fill=(24, 24, 28, 255))
    return im


def main() -> None:
    for name, draw in (("rock", rock), ("jazz", jazz), ("metal", metal)):
        path = KITS / f"logo-{name}.png"
        draw().save(path, optimize=True)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
