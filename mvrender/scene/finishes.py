"""The kit's look from its file: which material each drum shell, head and cymbal gets, and the BSDFs of
the generated materials, named by what they are made of.

A piece's ``finish`` (with ``colour``), ``bell``, ``head``, ``reso_head`` and ``front_head`` pick a
material; without them it keeps its ``material`` (and today's heads). Generated materials are named so
that the name alone rebuilds the BSDF in any process:

    finish.<lacquer|sparkle|wood|wrap>.<rrggbb>     a drum shell (sRGB hex colour)
    cymbal.<traditional|brilliant>.<smooth|hammered> B20 bronze with lathe grooves (anisotropic GGX)
    head.logo.<digest>.<coated|clear|black>          a front head with the user's image printed on it

``materials.MATERIALS`` resolves these names through :func:`generated_bsdf`. They need texture
coordinates: kit_meshes gives those parts a :class:`~mvrender.scene.shapes.UVMap`.
"""

from __future__ import annotations

import re

from mvrender.animation.kit import Kit, Piece
from mvrender.scene import textures
from mvrender.scene.materials import material

DEFAULT_COLOUR = {"lacquer": "#ad2c30", "sparkle": "#a01822", "wood": "#c8925a", "wrap": "#e8e6e0"}
HEAD_MATERIAL = {"coated": "head.coated", "clear": "head.clear", "black": "lacquer.black"}
SHELL_TILE = 0.30       # metres of shell per texture tile (cylinder map)

# lathe grooves run around the cymbal: rough across them (u: radial; GGX alpha banded between two values
# ring by ring, as a lathe leaves it), smooth along them (v). Brilliant: the same grooves buffed.
_GROOVES = {"traditional": ((0.18, 0.42), 0.07), "brilliant": ((0.06, 0.14), 0.03)}

_NAME = re.compile(r"^(?:finish\.(lacquer|sparkle|wood|wrap)\.([0-9a-f]{6})"
                   r"|cymbal\.(traditional|brilliant)\.(smooth|hammered)"
                   r"|head\.logo\.([0-9a-f]{16})\.(coated|clear|black))$")


# ------------------------------------------------------------------------------------------ piece → names
def shell_material(pc: Piece) -> str:
    """The shell's (and a kick's wooden hoops') material."""
    if pc.finish is None:
        return pc.material
    return f"finish.{pc.finish}.{(pc.colour or DEFAULT_COLOUR[pc.finish]).lower()[1:]}"


def cymbal_material(pc: Piece) -> str:
    if pc.finish is None:
        return pc.material
    return f"cymbal.{pc.finish}.{pc.bell}"


def head_materials(kit: Kit, name: str) -> tuple[str, str]:
    """(batter head, resonant head) materials of drum ``name``; a kick's front-head image is made into its
    texture here (cached)."""
    pc = kit.pieces[name]
    batter = HEAD_MATERIAL[pc.head or "coated"]
    default_reso = {"kick": "black", "tom": "clear"}.get(pc.kind, pc.head or "coated")
    reso_kind = pc.reso_head or default_reso
    image = kit.front_head_path(name)
    if image is None:
        return batter, HEAD_MATERIAL[reso_kind]
    digest, _, _ = textures.logo(image)
    return batter, f"head.logo.{digest}.{reso_kind}"


def needs_uv(material: str) -> bool:
    """Whether a material reads texture coordinates (all generated ones do)."""
    return _NAME.match(material) is not None


# ------------------------------------------------------------------------------------------ names → BSDFs
def is_generated(name: str) -> bool:
    """A generated material's name (a front head's only while its texture is in the cache)."""
    m = _NAME.match(name)
    return m is not None and (m.group(5) is None or textures.logo_files(m.group(5)) is not None)


def generated_bsdf(name: str) -> dict:
    """The Mitsuba BSDF dict of a generated material name (KeyError if it is none)."""
    m = _NAME.match(name)
    if m is None:
        raise KeyError(name)
    finish, colour, cymbal, bell, digest, base = m.groups()
    if finish is not None:
        return _SHELLS[finish](textures.linear_from_hex(f"#{colour}"))
    if cymbal is not None:
        return _cymbal(cymbal, bell)
    files = textures.logo_files(digest)
    if files is None:
        raise KeyError(f"{name} (its texture is not in {textures.texture_dir()})")
    return {"type": "blendbsdf", "weight": _bitmap(files[1], raw=True),
            "bsdf_0": material(HEAD_MATERIAL[base]),
            "bsdf_1": {"type": "roughplastic", "distribution": "ggx", "alpha": 0.25, "int_ior": 1.5,
                       "diffuse_reflectance": _bitmap(files[0])}}


def _rgb(c) -> dict:
    return {"type": "rgb", "value": [float(x) for x in c]}


def _bitmap(path, raw: bool = False, nearest: bool = False) -> dict:
    d = {"type": "bitmap", "filename": str(path), "raw": raw}
    if nearest:
        d["filter_type"] = "nearest"
    return d


def _coat(diffuse: dict, alpha: float = 0.06) -> dict:
    """A base colour (or texture) under a glossy clear coat."""
    return {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "int_ior": 1.5,
            "diffuse_reflectance": diffuse, "nonlinear": True}


def _lacquer(c) -> dict:
    return _coat(_rgb(c))


def _sparkle(c) -> dict:
    """Metal flakes, each tilted its own way, tinted by the colour, between patches of deep lacquer."""
    mask, normals = textures.flakes()
    flake = {"type": "roughconductor", "material": "Al", "distribution": "ggx", "alpha": 0.3,
             "specular_reflectance": _rgb([0.25 + 0.75 * x ** 0.5 for x in c])}
    return {"type": "blendbsdf", "weight": _bitmap(mask, raw=True, nearest=True),
            "bsdf_0": _coat(_rgb([0.6 * x for x in c]), alpha=0.04),
            "bsdf_1": {"type": "normalmap", "normalmap": _bitmap(normals, raw=True, nearest=True),
                       "bsdf": flake}}


def _wood(c) -> dict:
    return _coat(_bitmap(textures.wood(c)), alpha=0.05)


def _wrap(c) -> dict:
    return _coat(_bitmap(textures.pearl(c)), alpha=0.08)


_SHELLS = {"lacquer": _lacquer, "sparkle": _sparkle, "wood": _wood, "wrap": _wrap}


def _cymbal(finish: str, bell: str) -> dict:
    (lo, hi), av = _GROOVES[finish]
    b20 = material("bronze")    # the library's B20 bronze: its complex IOR
    bronze = {"type": "roughconductor", "distribution": "ggx",
              "alpha_u": _bitmap(textures.lathe_bands(lo, hi), raw=True), "alpha_v": av,
              "eta": b20["eta"], "k": b20["k"]}
    if bell == "smooth":
        return bronze
    return {"type": "normalmap", "normalmap": _bitmap(textures.hammered_bell(), raw=True), "bsdf": bronze}
