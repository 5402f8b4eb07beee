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


@dataclass(frozen=True)
class PBR:
    """Metallic-roughness parameters: ``base_color`` (3,) linear RGB in 0..1, ``metallic``,
    ``roughness`` and ``transmission`` in 0..1."""

    base_color: tuple[float, float, float]
    metallic: float
    roughness: float
    transmission: float = 0.0

    def mixed(self, other: "PBR", w: float) -> "PBR":
        """(1 - w) of this and w of ``other``."""
        c = (1 - w) * np.asarray(self.base_color) + w * np.asarray(other.base_color)
        return PBR(_rgb3(c), (1 - w) * self.metallic + w * other.metallic,
                   (1 - w) * self.roughness + w * other.roughness,
                   (1 - w) * self.transmission + w * other.transmission)


def _rgb3(c) -> tuple[float, float, float]:
    c = np.clip(np.asarray(c, dtype=np.float64).reshape(-1), 0.0, 1.0)
    c = np.broadcast_to(c, (3,)) if c.size == 1 else c[:3]
    return (float(c[0]), float(c[1]), float(c[2]))


@cache
def _image_mean(filename: str, raw: bool) -> tuple[float, float, float]:
    """The mean of a bitmap as linear RGB (sRGB decoded unless ``raw``)."""
    from PIL import Image

    with Image.open(filename) as im:
        x = np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0
    if not raw:
        x = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    return _rgb3(x.reshape(-1, 3).mean(axis=0))


def spectrum(value) -> np.ndarray:
    """(3,) linear RGB of a BSDF parameter: a number, an ``rgb`` dict or a ``bitmap`` (its mean)."""
    if isinstance(value, dict):
        if value.get("type") == "rgb":
            return np.broadcast_to(np.asarray(value["value"], dtype=np.float64), (3,)).copy()
        if value.get("type") == "bitmap":
            return np.asarray(_image_mean(str(value["filename"]), bool(value.get("raw", False))))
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
        return PBR(_rgb3(spectrum(bsdf.get("reflectance", 0.5))), 0.0, 1.0)
    if kind in ("roughplastic", "plastic"):
        alpha = _alpha(bsdf, 0.1) if kind == "roughplastic" else 0.0
        return PBR(_rgb3(spectrum(bsdf.get("diffuse_reflectance", 0.5))), 0.0, float(np.sqrt(alpha)))
    if kind in ("roughconductor", "conductor"):
        alpha = _alpha(bsdf, 0.1) if kind == "roughconductor" else 0.0
        return PBR(_rgb3(conductor_f0(bsdf)), 1.0, float(np.sqrt(alpha)))
    if kind in ("thindielectric", "dielectric"):
        return PBR((1.0, 1.0, 1.0), 0.0, 0.0, 1.0)
    if kind == "blendbsdf":
        return pbr_of(bsdf["bsdf_0"]).mixed(pbr_of(bsdf["bsdf_1"]), _scalar(bsdf.get("weight", 0.5)))
    if kind in ("normalmap", "bumpmap", "twosided"):
        inner = bsdf.get("bsdf") or next(v for v in bsdf.values() if isinstance(v, dict))
        return pbr_of(inner)
    raise ValueError(f"no metallic-roughness equivalent for a {kind!r} BSDF")
