"""Render configuration: typed, validated, frozen; layered defaults < preset file(s) < ``--set``.

A preset is ``configs/<name>.toml`` (or a path). A preset may start from another one with
``extends = "preview"`` (tables merge key by key, the extending file wins). ``--set camera.fov=35``
overrides one key; the value is read as a TOML value (numbers, booleans, strings, arrays), falling
back to a plain string.

Every problem is one line naming the file, the key path and what is allowed, e.g.
``configs/x.toml: camera.fov: 260 is out of range 1..179``.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any, Literal

import pydantic

from mvrender.errors import ConfigError
from mvrender.resources import named_file
from mvrender.tomlio import Frozen, read_toml, validate

Vec3 = tuple[float, float, float]
RigName = Literal["front", "three-quarter", "overhead", "kick-cam", "hihat-close", "orbit", "handheld"]
RIG_NAMES: tuple[str, ...] = RigName.__args__


class Strict(Frozen):
    """Config tables are strict: 'yes' is not a boolean and "5" is not a number (TOML arrays become
    tuples before validation)."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True, strict=True)


def _non_negative(v: Vec3, what: str) -> Vec3:
    if any(c < 0 for c in v):
        raise ValueError(f"{what} components must be >= 0, got {list(v)}")
    return v


class RenderConfig(Strict):
    width: int = pydantic.Field(640, ge=16, le=7680)
    height: int = pydantic.Field(360, ge=16, le=4320)
    fps: float = pydantic.Field(30.0, gt=1.0, le=240.0)
    spp: int = pydantic.Field(16, ge=1, le=65536, description="samples per pixel per frame (all sub-frames)")
    sampler: Literal["independent", "stratified", "multijitter", "ldsampler", "orthogonal"] = "multijitter"
    max_depth: int = pydantic.Field(6, ge=1, le=64)
    denoise: Literal["off", "pyoidn", "optix", "auto"] = "auto"
    denoise_quality: Literal["fast", "high"] = pydantic.Field(
        "fast", description="OIDN on the CPU: 'fast' is ~2x quicker for +3% error (measured, see frames.py)")
    denoise_aux: bool = pydantic.Field(
        False, description="albedo and normal guides for OIDN from a 1-spp AOV pass per sub-frame "
                           "(bench/quality.py: no gain at equal time on our stages, so off)")
    tonemap: Literal["srgb", "filmic"] = "filmic"
    exposure: float = pydantic.Field(0.0, ge=-10.0, le=10.0, description="stops")
    motion_blur: float = pydantic.Field(0.0, ge=0.0, le=1.0,
                                        description="shutter, fraction of a frame; 0 = off")
    motion_samples: int = pydantic.Field(
        2, ge=1, le=64, description="sub-frames averaged when motion_blur > 0 (the frame's spp is split)")
    motion_streaks: bool = pydantic.Field(
        False, description="smear each sub-frame along its pixels' motion over its share of the shutter, "
                           "so the sub-frames join into one streak (video.streaks)")
    detail: float = pydantic.Field(1.0, gt=0.1, le=4.0, description="mesh tessellation scale")
    seed: int = pydantic.Field(0, ge=0)
    seed_per_frame: bool = pydantic.Field(
        False, description="false: the same sample pattern every frame (no flicker on static pixels)")

    @pydantic.model_validator(mode="after")
    def _even(self):
        if self.width % 2 or self.height % 2:
            raise ValueError(
                f"width and height must be even for H.264 yuv420p, got {self.width}x{self.height}")
        return self

    @property
    def subframes(self) -> int:
        """Sub-frames actually rendered: 1 without blur, else motion_samples (at most one per sample)."""
        return 1 if self.motion_blur <= 0 else max(1, min(self.motion_samples, self.spp))


class OutputConfig(Strict):
    crf: int = pydantic.Field(18, ge=0, le=51)
    preset: Literal["ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower",
                    "veryslow"] = "medium"
    exr: bool = pydantic.Field(False, description="also write linear EXR frames, <frame>.exr")
    exr_half: bool = pydantic.Field(True, description="half-float ZIP (false: float32 ZIP)")
    alpha: bool = pydantic.Field(
        False, description="transparent background: RGBA frames (straight alpha) and a video with alpha "
                           "(-o .mov: ProRes 4444, -o .webm: VP9); no backdrop or rug, emitters unseen")
    floor: bool = pydantic.Field(
        True, description="with alpha: the floor as a shadow catcher (only the shadows on it are drawn); "
                          "false: no floor at all (no shadows)")

    @pydantic.model_validator(mode="after")
    def _floor_needs_alpha(self):
        if not self.floor and not self.alpha:
            raise ValueError("floor = false applies to transparent output: set output.alpha = true too")
        return self


class Keyframe(Strict):
    """One key of a camera path: at ``time`` seconds, or at ``bar`` (1-based) + ``beat`` (1-based)."""

    time: float | None = pydantic.Field(None, ge=0.0, le=86400.0)
    bar: float | None = pydantic.Field(None, ge=1.0, le=100000.0)
    beat: float = pydantic.Field(1.0, ge=1.0, le=64.0)
    position: Vec3
    target: Vec3
    fov: float | None = pydantic.Field(None, ge=1.0, le=179.0)

    @pydantic.model_validator(mode="after")
    def _when(self):
        if (self.time is None) == (self.bar is None):
            raise ValueError("give exactly one of time (seconds) or bar (+ beat)")
        if self.time is not None and self.beat != 1.0:
            raise ValueError("beat is only allowed with bar")
        return self


class DirectorConfig(Strict):
    """The auto-director (``camera.rig = "auto"``): cuts between ``rigs`` on musical boundaries."""

    rigs: tuple[RigName, ...] = pydantic.Field(
        ("three-quarter", "front", "hihat-close", "kick-cam", "overhead", "orbit"),
        description="the rigs to cut between; the first opens the song")
    phrase_bars: int = pydantic.Field(4, ge=1, le=256, description="cut on the downbeat of every phrase")
    min_shot_bars: float = pydantic.Field(1.0, ge=1.0, le=256.0,
                                          description="never two cuts closer than this")
    crash_after_fill: bool = pydantic.Field(True, description="cut on a crash that ends a fill")
    fill_cut: bool = pydantic.Field(True, description="cut into a fill when it is long enough")
    seed: int = pydantic.Field(0, ge=0, description="breaks ties between equally good shots")

    @pydantic.field_validator("rigs")
    @classmethod
    def _rigs(cls, v):
        if not v:
            raise ValueError("at least one rig")
        if len(set(v)) != len(v):
            raise ValueError(f"a rig is listed twice: {list(v)}")
        return v


class CameraConfig(Strict):
    rig: Literal[RigName, "auto", "path"] = "three-quarter"
    fov: float = pydantic.Field(38.0, ge=1.0, le=179.0, description="degrees, horizontal")
    position: Vec3 | None = None
    target: Vec3 | None = None
    aperture: float = pydantic.Field(0.0, ge=0.0, le=0.5, description="thin-lens radius, metres; 0 = pinhole")
    focus: Literal["snare", "hands", "target", "distance"] = "snare"
    focus_distance: float | None = pydantic.Field(None, gt=0.05, le=1000.0,
                                                  description="metres, focus='distance'")
    orbit_bars: float = pydantic.Field(8.0, gt=0.0, le=4096.0, description="bars per turn of the orbit rig")
    handheld: float = pydantic.Field(0.03, ge=0.0, le=1.0, description="metres of sway of the handheld rig")
    handheld_speed: float = pydantic.Field(1.0, gt=0.0, le=20.0, description="scales the sway's frequencies")
    path: tuple[Keyframe, ...] = ()
    director: DirectorConfig = DirectorConfig()

    @pydantic.model_validator(mode="after")
    def _consistent(self):
        if self.rig == "path" and not self.path:
            raise ValueError("rig 'path' needs at least one [[camera.path]] keyframe")
        if self.focus == "distance" and self.focus_distance is None:
            raise ValueError("focus = 'distance' needs focus_distance (metres)")
        return self


class AccentCue(Strict):
    """Spot lights above the cymbals that flash with their hits and fade like the cymbal rings."""

    enabled: bool = True
    events: tuple[str, ...] = ("CRASH", "CRASH2", "SPLASH", "CHINA")
    intensity: float = pydantic.Field(40.0, ge=0.0, le=1e5, description="W/sr at full velocity")
    colour: Vec3 = (1.0, 0.93, 0.82)
    decay_s: float | None = pydantic.Field(None, gt=0.0, le=60.0,
                                           description="1/e time; default: the cymbal's own decay")
    height: float = pydantic.Field(1.2, gt=0.0, le=20.0, description="metres above the cymbal")
    cone: float = pydantic.Field(30.0, gt=1.0, lt=90.0, description="half-angle, degrees")

    @pydantic.field_validator("colour")
    @classmethod
    def _colour(cls, v):
        return _non_negative(v, "colour")

    @pydantic.field_validator("events")
    @classmethod
    def _events(cls, v):
        bad = [e for e in v if not re.fullmatch(r"[A-Z][A-Z0-9_]*", e)]
        if bad:
            raise ValueError(f"{bad[0]!r} is not an event type (upper case, e.g. 'CRASH')")
        return v


class WashCue(Strict):
    """Coloured spots on the drummer and the backdrop; the colour changes at each section."""

    enabled: bool = True
    colours: tuple[Vec3, ...] = ((0.95, 0.28, 0.16), (0.22, 0.38, 1.0), (0.95, 0.62, 0.12), (0.6, 0.22, 0.95))
    intensity: float = pydantic.Field(14.0, ge=0.0, le=1e5, description="W/sr per wash light")
    section_bars: int = pydantic.Field(8, ge=1, le=4096, description="a new colour every this many bars")
    fade_beats: float = pydantic.Field(1.0, ge=0.0, le=64.0, description="crossfade at a section change")

    @pydantic.field_validator("colours")
    @classmethod
    def _colours(cls, v):
        if not v:
            raise ValueError("at least one colour")
        for c in v:
            _non_negative(c, "colour")
        return v


class CuesConfig(Strict):
    enabled: bool = pydantic.Field(False, description="music-driven light cues")
    accent: AccentCue = AccentCue()
    wash: WashCue = WashCue()


class Config(Strict):
    name: str = "default"
    description: str = ""
    stage: str = "studio"
    render: RenderConfig = RenderConfig()
    output: OutputConfig = OutputConfig()
    camera: CameraConfig = CameraConfig()
    cues: CuesConfig = CuesConfig()


def _set_path(data: dict, dotted: str, value, where: str) -> None:
    """Set ``data[a][b]…`` for ``--set a.b…=value``; ``where``: the config file, for the error."""
    keys = dotted.split(".")
    node = data
    for i, k in enumerate(keys[:-1]):
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{dotted}: {'.'.join(keys[:i + 1])} is {_shown_value(node)}, not a table",
                              path=where, field="--set")
    node[keys[-1]] = value


def _shown_value(value) -> str:
    return repr(list(value) if isinstance(value, tuple) else value)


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


def config_path(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml":
        if relative_to is not None and not path.is_absolute() and not path.exists():
            path = relative_to / path
        return path
    return named_file("configs", str(name_or_path), "config preset", ConfigError)


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read_layers(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The file's table merged over the chain of presets it ``extends``."""
    if path.resolve() in seen:
        chain = [p.name for p in seen[seen.index(path.resolve()):]] + [path.name]
        what = "extends itself" if len(chain) == 2 else f"is in a cycle of presets ({' → '.join(chain)})"
        raise ConfigError(what, path=seen[-1], field="extends")
    data = read_toml(path, ConfigError)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{parent!r} is not a preset name", path=path, field="extends")
    base = _read_layers(config_path(parent, path.parent), seen + (path.resolve(),))
    return _merge(base, data)


def load_config(name_or_path: str | Path = "preview", overrides: list[str] | tuple[str, ...] = ()) -> Config:
    path = config_path(name_or_path)
    data = _read_layers(path)
    for text in overrides:
        key, value = parse_override(text)
        _set_path(data, key, value, _shown(path))
    where = _shown(path) + (" (with --set)" if overrides else "")
    return validate_config(data, where)


def validate_config(data: dict[str, Any], where: str | Path) -> Config:
    """Validate ``data`` as a Config; the first problem becomes a one-line ConfigError (validation.py)."""
    return validate(tuples(data), Config, where, ConfigError)


def tuples(value):
    """TOML or JSON arrays → tuples, recursively (strict models take tuples, and configs are immutable)."""
    if isinstance(value, dict):
        return {k: tuples(v) for k, v in value.items()}
    if isinstance(value, list):
        return tuple(tuples(v) for v in value)
    return value


def _shown(path: Path) -> str:
    """A path as the user typed it: relative to the working directory when inside it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)

