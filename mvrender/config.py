"""Render configuration: typed, validated, frozen; layered defaults < preset file < ``--set``.

A preset is ``configs/<name>.toml`` (or a path). ``--set camera.fov=35`` overrides one key; the value is
read as a TOML value (numbers, booleans, strings, arrays), falling back to a plain string.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

import pydantic

from mvrender.errors import ConfigError
from mvrender.tomlio import Frozen, read_toml, validate

CONFIGS_DIR = Path(__file__).resolve().parents[1] / "configs"


class RenderConfig(Frozen):
    width: int = pydantic.Field(640, ge=16, le=7680)
    height: int = pydantic.Field(360, ge=16, le=4320)
    fps: float = pydantic.Field(30.0, gt=1.0, le=240.0)
    spp: int = pydantic.Field(16, ge=1, le=65536)
    sampler: Literal["independent", "stratified", "multijitter", "ldsampler", "orthogonal"] = "multijitter"
    max_depth: int = pydantic.Field(6, ge=1, le=64)
    denoise: Literal["off", "pyoidn", "optix", "auto"] = "auto"
    tonemap: Literal["srgb", "filmic"] = "filmic"
    exposure: float = pydantic.Field(0.0, ge=-10.0, le=10.0, description="stops")
    motion_blur: float = pydantic.Field(0.0, ge=0.0, le=1.0, description="shutter, fraction of a frame")
    detail: float = pydantic.Field(1.0, gt=0.1, le=4.0, description="mesh tessellation scale")
    seed: int = pydantic.Field(0, ge=0)

    @pydantic.model_validator(mode="after")
    def _even(self):
        if self.width % 2 or self.height % 2:
            raise ValueError(f"width and height must be even for H.264 yuv420p, got {self.width}x{self.height}")
        return self


class OutputConfig(Frozen):
    crf: int = pydantic.Field(18, ge=0, le=51)
    preset: Literal["ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower",
                    "veryslow"] = "medium"
    exr: bool = False


class CameraConfig(Frozen):
    rig: Literal["front", "three-quarter", "overhead", "kick-cam", "hihat-close", "orbit", "handheld"] = \
        "three-quarter"
    fov: float = pydantic.Field(38.0, ge=1.0, le=179.0, description="degrees, horizontal")
    position: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None


class Config(Frozen):
    name: str = "default"
    description: str = ""
    stage: str = "studio"
    render: RenderConfig = RenderConfig()
    output: OutputConfig = OutputConfig()
    camera: CameraConfig = CameraConfig()


def _set_path(data: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{k} is not a table", field=dotted)
    node[keys[-1]] = value


def parse_override(text: str):
    if "=" not in text:
        raise ConfigError(f"expected KEY=VALUE, got {text!r}", field="--set")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"empty key in {text!r}", field="--set")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


def config_path(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    path = CONFIGS_DIR / f"{name_or_path}.toml"
    if not path.exists():
        known = sorted(p.stem for p in CONFIGS_DIR.glob("*.toml"))
        raise ConfigError(f"no such config preset (known: {', '.join(known)})", path=path)
    return path


def load_config(name_or_path: str | Path = "preview", overrides: list[str] | tuple[str, ...] = ()) -> Config:
    path = config_path(name_or_path)
    data = read_toml(path, ConfigError)
    for text in overrides:
        key, value = parse_override(text)
        _set_path(data, key, value)
    where = f"{path}" + (" (with --set)" if overrides else "")
    return validate(data, Config, where, ConfigError)
