"""The stage (``scenes/<name>.toml``): floor, rug, backdrop, fixed studio lights, dim environment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydantic
import trimesh

from mvrender.errors import SceneError
from mvrender.resources import data_dir
from mvrender.tomlio import Frozen, load_model

Vec3 = tuple[float, float, float]


class Floor(Frozen):
    size: tuple[float, float] = (14.0, 14.0)
    material: str = "floor.wood"


class Rug(Frozen):
    size: tuple[float, float] = (2.6, 2.2)
    centre: tuple[float, float] = (0.05, -0.25)
    material: str = "rug"


class Backdrop(Frozen):
    distance: float = pydantic.Field(3.0, gt=0.5, description="metres behind the drummer (+Z)")
    width: float = pydantic.Field(14.0, gt=1.0)
    height: float = pydantic.Field(6.0, gt=1.0)
    material: str = "backdrop"


class AreaLight(Frozen):
    name: str
    position: Vec3
    target: Vec3 = (0.0, 0.9, -0.2)
    size: tuple[float, float] = (1.0, 1.0)
    radiance: float = pydantic.Field(10.0, ge=0.0)
    colour: Vec3 = (1.0, 1.0, 1.0)


class Stage(Frozen):
    name: str
    description: str = ""
    floor: Floor | None = Floor()
    rug: Rug | None = Rug()
    backdrop: Backdrop | None = Backdrop()
    environment: float = pydantic.Field(0.05, ge=0.0, description="constant sky radiance")
    lights: tuple[AreaLight, ...] = ()

    def emitters(self) -> dict:
        import mitsuba as mi

        out: dict = {}
        if self.environment > 0:
            out["environment"] = {"type": "constant", "radiance": {"type": "rgb", "value": self.environment}}
        for light in self.lights:
            to_world = mi.ScalarTransform4f().look_at(origin=list(light.position), target=list(light.target),
                                                      up=[0.0, 1.0, 0.0]) @ \
                mi.ScalarTransform4f().scale([light.size[0] / 2, light.size[1] / 2, 1.0])
            out[f"light_{light.name}"] = {
                "type": "rectangle", "to_world": to_world,
                "emitter": {"type": "area", "radiance": {
                    "type": "rgb", "value": [light.radiance * c for c in light.colour]}},
            }
        return out


def stage_path(name_or_path: str | Path) -> Path:
    """The .toml file a stage name (``scenes/<name>.toml``) or a path stands for."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    path = data_dir("scenes") / f"{name_or_path}.toml"
    if not path.exists():
        known = sorted(p.stem for p in data_dir("scenes").glob("*.toml"))
        raise SceneError(f"no such stage (known: {', '.join(known)})", path=path)
    return path


def load_stage(name_or_path: str | Path) -> Stage:
    return load_model(stage_path(name_or_path), Stage, SceneError)


def stage_meshes(stage: Stage):
    """Floor, rug and backdrop (those the stage has) as static MeshParts (world frame)."""
    from mvrender.scene.shapes import MeshPart

    parts = []
    if stage.floor is not None:
        fx, fz = stage.floor.size
        floor = trimesh.creation.box(extents=(fx, 0.02, fz))
        floor.apply_translation((0.0, -0.01, 0.0))
        parts.append(MeshPart("stage.floor", floor, stage.floor.material, None))
    if stage.rug is not None:
        rx, rz = stage.rug.size
        rug = trimesh.creation.box(extents=(rx, 0.008, rz))
        rug.apply_translation((stage.rug.centre[0], 0.004, stage.rug.centre[1]))
        parts.append(MeshPart("stage.rug", rug, stage.rug.material, None))
    b = stage.backdrop
    if b is not None:
        wall = trimesh.creation.box(extents=(b.width, b.height, 0.05))
        wall.apply_translation((0.0, b.height / 2, b.distance))
        parts.append(MeshPart("stage.backdrop", wall, b.material, None))
    return parts


def look_at_matrix(origin, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """(4, 4) camera-to-world with Mitsuba's convention (local +Z looks at the target)."""
    o, t, u = (np.asarray(x, dtype=np.float64) for x in (origin, target, up))
    d = t - o
    d /= np.linalg.norm(d)
    left = np.cross(u, d)
    left /= np.linalg.norm(left)
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, o
    return m
