"""The material library: material name → Mitsuba 3 BSDF plugin dict.

Kits name materials (``pieces.<name>.material``); the scene builder looks them up here. Every entry
is a plain dict for ``mitsuba.load_dict`` (no Mitsuba import needed to read this module). Colours are
linear RGB reflectances; conductors use measured (``material``) or RGB ``eta``/``k`` values.
"""

from __future__ import annotations

import copy


def _rgb(r: float, g: float, b: float) -> dict:
    return {"type": "rgb", "value": [r, g, b]}


def _lacquer(r: float, g: float, b: float, alpha: float = 0.06) -> dict:
    """Deep-coloured base under a glossy clear coat (a drum finish)."""
    return {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "int_ior": 1.5,
            "diffuse_reflectance": _rgb(r, g, b), "nonlinear": True}


def _diffuse(r: float, g: float, b: float) -> dict:
    return {"type": "diffuse", "reflectance": _rgb(r, g, b)}


def _satin(r: float, g: float, b: float, alpha: float) -> dict:
    return {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "int_ior": 1.5,
            "diffuse_reflectance": _rgb(r, g, b)}


# B20 cymbal bronze (≈ 80 % Cu, 20 % Sn): between copper and gold; RGB-fitted complex IOR
_BRONZE_ETA = [0.24, 0.58, 1.22]
_BRONZE_K = [3.55, 2.55, 2.05]

class _Library(dict):
    """The named materials below, and the generated ones (``finish.*``, ``cymbal.*``, ``head.logo.*``: a
    kit's finishes, see finishes.py), whose names say how to build them: ``name in MATERIALS`` and
    ``MATERIALS[name]`` accept both; iterating lists the named ones."""

    def __contains__(self, name: object) -> bool:
        from mvrender.scene.finishes import is_generated

        return dict.__contains__(self, name) or (isinstance(name, str) and is_generated(name))

    def __missing__(self, name: str) -> dict:
        from mvrender.scene.finishes import generated_bsdf

        return generated_bsdf(name)


MATERIALS: dict[str, dict] = _Library({
    # drum finishes
    "lacquer.red": _lacquer(0.42, 0.025, 0.03),
    "lacquer.black": _lacquer(0.012, 0.012, 0.014),
    "lacquer.blue": _lacquer(0.02, 0.07, 0.36),
    "lacquer.white": _lacquer(0.75, 0.74, 0.70),
    "wrap.sparkle": {  # metal flakes under a clear coat
        "type": "blendbsdf", "weight": 0.45,
        "bsdf_0": _lacquer(0.18, 0.18, 0.22, alpha=0.04),
        "bsdf_1": {"type": "roughconductor", "material": "Al", "distribution": "ggx", "alpha": 0.28,
                   "specular_reflectance": _rgb(0.85, 0.86, 0.95)},
    },
    "chrome.shell": {"type": "roughconductor", "material": "Cr", "distribution": "ggx", "alpha": 0.035},
    # metals
    "bronze": {"type": "roughconductor", "distribution": "ggx", "alpha": 0.18,
               "eta": _rgb(*_BRONZE_ETA), "k": _rgb(*_BRONZE_K)},
    "chrome": {"type": "roughconductor", "material": "Cr", "distribution": "ggx", "alpha": 0.05},
    "metal.black": _satin(0.025, 0.025, 0.027, alpha=0.3),   # powder-coated cast parts (pedal bases)
    # heads, felts, sticks
    "head.coated": _diffuse(0.80, 0.78, 0.72),
    "head.clear": {  # a clear film with a faint haze
        "type": "blendbsdf", "weight": 0.12,
        "bsdf_0": {"type": "thindielectric", "int_ior": 1.6, "ext_ior": 1.0},
        "bsdf_1": _diffuse(0.8, 0.8, 0.8),
    },
    "felt": _diffuse(0.62, 0.60, 0.56),
    "wood.stick": _diffuse(0.72, 0.52, 0.30),
    # the mannequin drummer
    "mannequin": _satin(0.60, 0.43, 0.27, alpha=0.32),        # satin-varnished beech
    "mannequin.joint": _satin(0.32, 0.20, 0.11, alpha=0.28),  # darker walnut balls
    "shoe": _satin(0.03, 0.03, 0.035, alpha=0.45),
    # the human drummer (scene/human.py tints the first colour of each to the profile's looks; a blend's
    # other lobes keep their ratio to it)
    "skin": {  # a soft sheen over a redder diffuse lobe: light scattered under the skin comes back redder
        "type": "blendbsdf", "weight": 0.35,
        "bsdf_0": {"type": "roughplastic", "distribution": "ggx", "alpha": 0.38, "int_ior": 1.4,
                   "diffuse_reflectance": _rgb(0.52, 0.33, 0.24)},
        "bsdf_1": _diffuse(0.50, 0.25, 0.16),
    },
    "cloth.shirt": _diffuse(0.06, 0.12, 0.20),     # cotton
    "cloth.trousers": _diffuse(0.025, 0.035, 0.06),  # dark denim
    "hair": _satin(0.035, 0.022, 0.014, alpha=0.3),
    "eye.white": _satin(0.60, 0.58, 0.55, alpha=0.08),
    "eye.iris": _satin(0.045, 0.03, 0.02, alpha=0.05),
    # throne, rubber
    "cloth.seat": _satin(0.025, 0.025, 0.028, alpha=0.55),
    "rubber": _diffuse(0.02, 0.02, 0.02),
    # the room
    "floor.wood": _satin(0.30, 0.17, 0.08, alpha=0.15),
    "rug": _diffuse(0.20, 0.05, 0.05),
    "backdrop": _diffuse(0.08, 0.08, 0.08),
    "floor.stage": _satin(0.018, 0.018, 0.02, alpha=0.22),   # black-painted stage boards
    "curtain": _diffuse(0.05, 0.012, 0.015),                 # deep red stage velvet
    "rug.dark": _diffuse(0.05, 0.05, 0.055),
})


def material(name: str) -> dict:
    """A fresh copy of the BSDF dict for ``name`` (KeyError naming the known ones if unknown)."""
    try:
        return copy.deepcopy(MATERIALS[name])
    except KeyError:
        raise KeyError(f"unknown material {name!r} (known: {', '.join(sorted(MATERIALS))})") from None
