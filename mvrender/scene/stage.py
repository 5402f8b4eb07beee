"""The stage (``scenes/<name>.toml``): floor, rug, backdrop (flat, or a pleated curtain), fixed area lights
and spot lights, a dim environment. ``--set stage=<name>`` picks one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydantic
import trimesh

from mvrender.errors import SceneError
from mvrender.resources import named_file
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
    folds: int = pydantic.Field(0, ge=0, le=200, description="pleats across the width (a curtain); 0: flat")
    fold_depth: float = pydantic.Field(0.08, gt=0.0, le=0.5, description="metres, front to back of a pleat")


class AreaLight(Frozen):
    name: str
    position: Vec3
    target: Vec3 = (0.0, 0.9, -0.2)
    size: tuple[float, float] = (1.0, 1.0)
    radiance: float = pydantic.Field(10.0, ge=0.0)
    colour: Vec3 = (1.0, 1.0, 1.0)


class SpotLight(Frozen):
    """A spot: a cone of light from ``position`` at ``target`` (a pool on the kit, a wash on a wall)."""

    name: str
    position: Vec3
    target: Vec3 = (0.0, 0.9, -0.2)
    intensity: float = pydantic.Field(30.0, ge=0.0, description="W/sr on the axis")
    colour: Vec3 = (1.0, 1.0, 1.0)
    cone: float = pydantic.Field(20.0, gt=1.0, lt=90.0, description="degrees from the axis to the cutoff")


class Stage(Frozen):
    name: str
    description: str = ""
    floor: Floor | None = Floor()
    rug: Rug | None = Rug()
    backdrop: Backdrop | None = Backdrop()
    environment: float = pydantic.Field(0.05, ge=0.0, description="constant sky radiance")
    lights: tuple[AreaLight, ...] = ()
    spots: tuple[SpotLight, ...] = ()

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
        for spot in self.spots:
            out[f"spot_{spot.name}"] = {
                "type": "spot", "cutoff_angle": spot.cone, "beam_width": 0.7 * spot.cone,
                "to_world": mi.ScalarTransform4f().look_at(origin=list(spot.position),
                                                           target=list(spot.target), up=[0.0, 1.0, 0.0]),
                "intensity": {"type": "rgb", "value": [spot.intensity * c for c in spot.colour]},
            }
        return out


def stage_path(name_or_path: str | Path) -> Path:
    """The .toml file a stage name (``scenes/<name>.toml``) or a path stands for."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    return named_file("scenes", str(name_or_path), "stage", SceneError)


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
    if stage.backdrop is not None:
        parts.append(MeshPart("stage.backdrop", _backdrop(stage.backdrop), stage.backdrop.material, None))
    return parts


def _backdrop(b: Backdrop) -> trimesh.Trimesh:
    """A flat wall, or a curtain hanging from the floor up in ``folds`` smooth pleats."""
    if b.folds == 0:
        wall = trimesh.creation.box(extents=(b.width, b.height, 0.05))
        wall.apply_translation((0.0, b.height / 2, b.distance))
        return wall
    n = 12 * b.folds + 1
    x = np.linspace(-b.width / 2, b.width / 2, n)
    z = b.distance + 0.5 * b.fold_depth * (1.0 - np.cos(2 * np.pi * b.folds * (x + b.width / 2) / b.width))
    verts = np.concatenate([np.stack([x, np.zeros(n), z], 1), np.stack([x, np.full(n, b.height), z], 1)])
    i = np.arange(n - 1)
    faces = np.concatenate([np.stack([i, i + n, i + 1], 1), np.stack([i + 1, i + n, i + n + 1], 1)])
    return trimesh.Trimesh(verts, faces, process=False)   # one sheet, facing the kit (-Z)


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
