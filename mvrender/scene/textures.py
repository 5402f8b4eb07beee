"""Bitmaps the finishes need, made procedurally (wood grain, pearl wrap, sparkle flakes, hammer marks) or
from the user's front-head image, and kept as PNG files under ``resources.cache_dir() / "textures"``.

Each file is named by a hash of what it is made from (the generator's version included), written once
through ``fsio.atomic_path`` and read by Mitsuba's ``bitmap`` texture by name; nothing is written into
the package. Tiles repeat seamlessly (noise filtered with wrap-around) in the UV maps of
:class:`mvrender.scene.shapes.UVMap`. Colour images are sRGB; masks and normal maps are raw data
(``raw = true`` in the texture), normals in tangent space encoded as ``0.5 · n + 0.5``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mvrender.fsio import atomic_path
from mvrender.resources import cache_dir

VERSION = "1"
LOGO_SIZE = 1024        # pixels across the front head's texture (the head's diameter)
LOGO_FILL = 0.8         # the image's half-diagonal, as a fraction of the head's radius


def texture_dir() -> Path:
    return cache_dir() / "textures"


def _path(stem: str, key: object) -> Path:
    digest = hashlib.sha256(repr((VERSION, stem, key)).encode()).hexdigest()[:16]
    return texture_dir() / f"{stem}-{digest}.png"


def _cached(stem: str, key: object, make: Callable[[], np.ndarray]) -> Path:
    """The cached PNG for (stem, key), made by ``make`` (uint8 (H, W) or (H, W, 3)) when missing."""
    from PIL import Image

    path = _path(stem, key)
    if not path.exists():
        pixels = make()
        with atomic_path(path) as tmp:
            Image.fromarray(pixels).save(tmp, format="PNG")
    return path


def srgb(linear: np.ndarray) -> np.ndarray:
    """Linear [0, 1] → sRGB-encoded uint8."""
    x = np.clip(linear, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def linear_from_hex(colour: str) -> tuple[float, float, float]:
    """'#rrggbb' (sRGB) → linear RGB."""
    c = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)], dtype=np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return tuple(float(x) for x in lin)


def _noise(shape: tuple[int, int], sigma: tuple[float, float], seed: int) -> np.ndarray:
    """Seamlessly tiling smooth noise: white noise blurred with wrap-around, zero mean, unit deviation."""
    from scipy.ndimage import gaussian_filter

    n = gaussian_filter(np.random.default_rng(seed).standard_normal(shape), sigma, mode="wrap")
    return (n - n.mean()) / max(float(n.std()), 1e-12)


def _encode_normals(n: np.ndarray) -> np.ndarray:
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    return np.round((0.5 * n + 0.5) * 255.0).astype(np.uint8)


# ------------------------------------------------------------------------------------------ drum shells
def wood(colour: tuple[float, float, float]) -> Path:
    """Natural wood (the outer ply under a clear coat): vertical grain in ``colour`` (linear RGB)."""
    def make() -> np.ndarray:
        h, w = 512, 512
        warp = _noise((h, w), (40.0, 12.0), 11)
        fibre = _noise((h, w), (14.0, 0.6), 12)
        x = np.arange(w)[None, :] / w
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (24.0 * x + 0.9 * warp))
        figure = _noise((h, w), (60.0, 25.0), 13)
        shade = 0.80 + 0.16 * grain ** 3 - 0.10 * grain + 0.05 * fibre + 0.06 * figure
        return srgb(np.asarray(colour)[None, None, :] * shade[..., None])

    return _cached("wood", tuple(round(c, 5) for c in colour), make)


def pearl(colour: tuple[float, float, float]) -> Path:
    """A pearl wrap: soft swirled bands of ``colour`` and a paler, silvery tone of it."""
    def make() -> np.ndarray:
        h = w = 512
        a, b = _noise((h, w), (36.0, 36.0), 21), _noise((h, w), (36.0, 36.0), 22)
        y = np.arange(h)[:, None] / h
        x = np.arange(w)[None, :] / w
        bands = 0.5 + 0.5 * np.sin(2 * np.pi * (3.0 * x + 2.0 * y) + 2.4 * a + 1.2 * b)
        t = bands ** 2.5 * (0.85 + 0.15 * _noise((h, w), (3.0, 3.0), 23))
        base = np.asarray(colour)
        pale = 0.55 * base + 0.45 * np.array([0.80, 0.80, 0.82])
        return srgb(base[None, None, :] * (1 - t[..., None]) + pale[None, None, :] * t[..., None])

    return _cached("pearl", tuple(round(c, 5) for c in colour), make)


FLAKE_CELL = 4          # texels per flake (a tile is 1024 texels)


def flakes() -> tuple[Path, Path]:
    """Sparkle flakes: (mask: where a flake is, normals: each flake tilted its own way up to 15°)."""
    cells = 1024 // FLAKE_CELL

    def tilt() -> np.ndarray:
        rng = np.random.default_rng(31)
        theta = np.arccos(1.0 - rng.random((cells, cells)) * (1.0 - np.cos(np.radians(15.0))))
        phi = rng.random((cells, cells)) * 2 * np.pi
        return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)

    def mask() -> np.ndarray:
        on = np.random.default_rng(32).random((cells, cells)) < 0.55
        return np.kron(on, np.ones((FLAKE_CELL, FLAKE_CELL), bool)).astype(np.uint8) * 255

    def normals() -> np.ndarray:
        n = tilt()
        return _encode_normals(np.repeat(np.repeat(n, FLAKE_CELL, axis=0), FLAKE_CELL, axis=1))

    return _cached("flake-mask", cells, mask), _cached("flake-normals", cells, normals)


# ------------------------------------------------------------------------------------------ cymbals
def hammered_bell(bell: float = 0.2) -> Path:
    """Normals of hammer marks over a cymbal's bell (r < ``bell`` · R) in the polar map: columns u = r/R,
    rows v = θ/2π; tangent frame s = radial (outward), t = n × s."""
    def make() -> np.ndarray:
        from scipy.ndimage import map_coordinates

        rng = np.random.default_rng(41)
        ext, grid = bell + 0.03, 1024
        # dimples: smooth caps of radius ~0.03 R scattered over the bell (height field on a square grid)
        centres, radii = [], []
        for c, rad in zip(rng.uniform(-ext, ext, (600, 2)), rng.uniform(0.026, 0.04, 600)):
            if np.hypot(*c) < bell + 0.01 and all(np.hypot(*(c - o)) > 0.8 * (rad + r) for o, r in
                                                  zip(centres, radii)):
                centres.append(c)
                radii.append(rad)
        xs = np.linspace(-ext, ext, grid)
        X, Z = np.meshgrid(xs, xs, indexing="xy")
        hgt = np.zeros_like(X)
        for (cx, cz), rad in zip(centres, radii):
            d2 = ((X - cx) ** 2 + (Z - cz) ** 2) / rad**2
            hgt -= np.where(d2 < 1.0, rad * 0.07 * (1.0 - d2) ** 2, 0.0)
        gz, gx = np.gradient(hgt, xs, xs)
        u = (np.arange(512) + 0.5) / 512
        v = (np.arange(1024) + 0.5) / 1024
        U, V = np.meshgrid(u, v, indexing="xy")
        th = 2 * np.pi * V
        px, pz = U * np.cos(th), U * np.sin(th)
        at = [(pz + ext) / (2 * ext) * (grid - 1), (px + ext) / (2 * ext) * (grid - 1)]
        fade = np.clip((bell + 0.02 - U) / 0.02, 0.0, 1.0)
        sx = map_coordinates(gx, at, order=1, mode="nearest") * fade
        sz = map_coordinates(gz, at, order=1, mode="nearest") * fade
        ds = sx * np.cos(th) + sz * np.sin(th)         # along s (radial)
        dt = sx * np.sin(th) - sz * np.cos(th)         # along t = n × s
        return _encode_normals(np.stack([-ds, -dt, np.ones_like(ds)], axis=-1))

    return _cached("hammered", bell, make)


def lathe_bands(lo: float, hi: float) -> Path:
    """Roughness across a cymbal's lathe grooves, banded the way a lathe leaves it: one row, columns
    u = r/R, values lo..hi (raw, the GGX alpha) in irregular rings ~1/60 R wide."""
    def make() -> np.ndarray:
        u = (np.arange(1024) + 0.5) / 1024
        rng = np.random.default_rng(51)
        wobble = np.cumsum(rng.normal(0.0, 0.35, 1024)) / 40.0
        t = 0.5 + 0.5 * np.sin(2 * np.pi * (60.0 * u + wobble)) * (0.6 + 0.4 * np.sin(2 * np.pi * 7.0 * u))
        alpha = lo + (hi - lo) * t
        return np.round(np.clip(alpha, 0.0, 1.0) * 255.0).astype(np.uint8)[None, :].repeat(4, axis=0)

    return _cached("lathe", (round(lo, 4), round(hi, 4)), make)


# ------------------------------------------------------------------------------------------ front head
def logo(image: Path) -> tuple[str, Path, Path]:
    """The front-head texture of a user image: (digest, colour PNG, alpha PNG), the image centred and
    scaled so its half-diagonal is LOGO_FILL of the head's radius, on a square the head's diameter wide
    (the planar UV map of a head). The image is read here; KitError-worthy problems are caught when the
    kit loads."""
    from PIL import Image

    data = image.read_bytes()
    digest = hashlib.sha256(data).hexdigest()[:16]

    def placed() -> tuple[np.ndarray, np.ndarray]:
        import io

        with Image.open(io.BytesIO(data)) as im:
            rgba = im.convert("RGBA")
        w, h = rgba.size
        scale = LOGO_FILL * LOGO_SIZE / np.hypot(w, h)
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        rgba = rgba.resize(size, Image.Resampling.LANCZOS)
        canvas = Image.new("RGBA", (LOGO_SIZE, LOGO_SIZE), (0, 0, 0, 0))
        canvas.paste(rgba, ((LOGO_SIZE - size[0]) // 2, (LOGO_SIZE - size[1]) // 2))
        px = np.asarray(canvas)
        return px[..., :3].copy(), px[..., 3].copy()

    colour = _cached("logo", (digest, LOGO_SIZE, LOGO_FILL), lambda: placed()[0])
    alpha = _cached("logo-alpha", (digest, LOGO_SIZE, LOGO_FILL), lambda: placed()[1])
    return digest, colour, alpha


def logo_files(digest: str) -> tuple[Path, Path] | None:
    """The cached (colour, alpha) PNGs of a front-head image made by :func:`logo`, or None."""
    colour, alpha = (_path(stem, (digest, LOGO_SIZE, LOGO_FILL)) for stem in ("logo", "logo-alpha"))
    return (colour, alpha) if colour.exists() and alpha.exists() else None
