"""Our Mitsuba BSDF dicts (scene/materials.py, finishes.py) as the metallic-roughness parameters that
glTF 2.0 and UsdPreviewSurface hold.

The mapping, lobe by lobe (what the formats cannot hold is averaged away):

- ``diffuse``: base colour = reflectance, metallic 0, roughness 1.
- ``roughplastic``: base colour = the diffuse reflectance, metallic 0, roughness = sqrt(GGX alpha) (the
  formats' roughness is the square root of the microfacet alpha); its clear coat is not kept apart.
- ``roughconductor`` / ``conductor``: metallic 1, base colour = the reflectance at normal incidence,
  ((n - 1)² + k²) / ((n + 1)² + k²) per channel from ``eta``/``k`` (or the named metal's), times the
  specular reflectance; anisotropic alphas are averaged.
- ``thindielectric`` / ``dielectric``: transmission 1 (KHR_materials_transmission), roughness 0.
- ``blendbsdf``: the two lobes' parameters mixed by the weight; ``normalmap``: its inner BSDF.

A texture (wood grain, pearl wrap, flakes, lathe bands, a front-head image) becomes its mean value over
the image: the exported materials are uniform.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

# F0 (linear RGB reflectance at normal incidence) of the measured metals the library names
NAMED_METAL_F0 = {"Cr": (0.549, 0.556, 0.554), "Al": (0.913, 0.922, 0.924), "Au": (1.0, 0.766, 0.336),
                  "Cu": (0.955, 0.638, 0.538), "Ag": (0.972, 0.960, 0.915)}


MAX_TEXTURE = 1024      # pixels: a larger bitmap is sampled down to this across its larger side


@dataclass(frozen=True, eq=False)
class PBR:
    """Metallic-roughness parameters: ``base_color`` (3,) linear RGB in 0..1 (a texture's mean where there
    is one), ``metallic``, ``roughness`` and ``transmission`` in 0..1; ``texture``: the base colour as a
    linear RGB image (H, W, 3) float32 over the mesh's texture coordinates, or None (uniform)."""

    base_color: tuple[float, float, float]
    metallic: float
    roughness: float
    transmission: float = 0.0
    texture: np.ndarray | None = None

    def mixed(self, other: "PBR", w: float, w_image: np.ndarray | None = None) -> "PBR":
        """(1 - w) of this and w of ``other``; ``w_image`` (H, W): the weight per texel (mean ``w``), which
        makes the base colour a texture."""
        c = (1 - w) * np.asarray(self.base_color) + w * np.asarray(other.base_color)
        texture = None
        if self.texture is not None or other.texture is not None or w_image is not None:
            images = [x for x in (self.texture, other.texture, w_image) if x is not None]
            shape = max((x.shape[:2] for x in images), key=lambda hw: hw[0] * hw[1])
            a, b = self.colour_image(shape), other.colour_image(shape)
            ww = _resampled(w_image, shape)[..., None] if w_image is not None else w
            texture = ((1 - ww) * a + ww * b).astype(np.float32)
        return PBR(_rgb3(c), (1 - w) * self.metallic + w * other.metallic,
                   (1 - w) * self.roughness + w * other.roughness,
                   (1 - w) * self.transmission + w * other.transmission, texture)

    def colour_image(self, shape: tuple[int, int]) -> np.ndarray:
        """The base colour as an image (H, W, 3) of ``shape``."""
        if self.texture is not None:
            return _resampled(self.texture, shape)
        return np.broadcast_to(np.asarray(self.base_color, dtype=np.float32), (*shape, 3))


def _resampled(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``image`` (h, w, …) at ``shape`` (H, W), nearest texel (textures here tile, so rows and columns
    are sampled evenly)."""
    h, w = image.shape[:2]
    rows = (np.arange(shape[0]) * h) // shape[0]
    cols = (np.arange(shape[1]) * w) // shape[1]
    return image[rows][:, cols]


def _rgb3(c) -> tuple[float, float, float]:
    c = np.clip(np.asarray(c, dtype=np.float64).reshape(-1), 0.0, 1.0)
    c = np.broadcast_to(c, (3,)) if c.size == 1 else c[:3]
    return (float(c[0]), float(c[1]), float(c[2]))


@cache
def _image(filename: str, raw: bool) -> np.ndarray:
    """A bitmap as linear RGB (H, W, 3) float32 (sRGB decoded unless ``raw``), at most MAX_TEXTURE
    across."""
    from PIL import Image

    with Image.open(filename) as im:
        x = np.asarray(im.convert("RGB"), dtype=np.float32) / 255.0
    if not raw:
        x = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)
    k = max(x.shape[:2]) / MAX_TEXTURE
    if k > 1:
        x = _resampled(x, (int(x.shape[0] / k), int(x.shape[1] / k)))
    return x


def image_of(value) -> np.ndarray | None:
    """(H, W, 3) linear image of a ``bitmap`` parameter, None for a number or an ``rgb``."""
    if isinstance(value, dict) and value.get("type") == "bitmap":
        return _image(str(value["filename"]), bool(value.get("raw", False)))
    return None


def spectrum(value) -> np.ndarray:
    """(3,) linear RGB of a BSDF parameter: a number, an ``rgb`` dict or a ``bitmap`` (its mean)."""
    if isinstance(value, dict):
        if value.get("type") == "rgb":
            return np.broadcast_to(np.asarray(value["value"], dtype=np.float64), (3,)).copy()
        if value.get("type") == "bitmap":
            return image_of(value).reshape(-1, 3).mean(axis=0).astype(np.float64)
        raise ValueError(f"cannot average a {value.get('type')!r} texture")
    return np.full(3, float(value))


def _scalar(value) -> float:
    return float(np.mean(spectrum(value)))


def _alpha(d: dict, default: float) -> float:
    if "alpha_u" in d or "alpha_v" in d:
        return 0.5 * (_scalar(d.get("alpha_u", default)) + _scalar(d.get("alpha_v", default)))
    return _scalar(d.get("alpha", default))


def conductor_f0(d: dict) -> np.ndarray:
    """(3,) reflectance at normal incidence of a conductor lobe."""
    if "eta" in d:
        n, k = spectrum(d["eta"]), spectrum(d.get("k", 0.0))
        f0 = ((n - 1) ** 2 + k ** 2) / ((n + 1) ** 2 + k ** 2)
    else:
        f0 = np.asarray(NAMED_METAL_F0.get(d.get("material", "none"), (0.9, 0.9, 0.9)))
    return f0 * spectrum(d.get("specular_reflectance", 1.0))


def pbr_of(bsdf: dict) -> PBR:
    """The metallic-roughness parameters of a Mitsuba BSDF dict (ValueError for an unknown plugin)."""
    kind = bsdf["type"]
    if kind == "diffuse":
        colour = bsdf.get("reflectance", 0.5)
        return PBR(_rgb3(spectrum(colour)), 0.0, 1.0, texture=image_of(colour))
    if kind in ("roughplastic", "plastic"):
        alpha = _alpha(bsdf, 0.1) if kind == "roughplastic" else 0.0
        colour = bsdf.get("diffuse_reflectance", 0.5)
        return PBR(_rgb3(spectrum(colour)), 0.0, float(np.sqrt(alpha)), texture=image_of(colour))
    if kind in ("roughconductor", "conductor"):
        alpha = _alpha(bsdf, 0.1) if kind == "roughconductor" else 0.0
        return PBR(_rgb3(conductor_f0(bsdf)), 1.0, float(np.sqrt(alpha)))
    if kind in ("thindielectric", "dielectric"):
        return PBR((1.0, 1.0, 1.0), 0.0, 0.0, 1.0)
    if kind == "blendbsdf":
        weight = bsdf.get("weight", 0.5)
        w_image = image_of(weight)
        return pbr_of(bsdf["bsdf_0"]).mixed(pbr_of(bsdf["bsdf_1"]), _scalar(weight),
                                            None if w_image is None else w_image[..., 0])
    if kind in ("normalmap", "bumpmap", "twosided"):
        inner = bsdf.get("bsdf") or next(v for v in bsdf.values() if isinstance(v, dict))
        return pbr_of(inner)
    raise ValueError(f"no metallic-roughness equivalent for a {kind!r} BSDF")
