"""Drummer profiles (paper section 3): body, grip, stroke height and playing-style overrides.

A profile is ``poses/<name>.toml`` with a ``[profile]`` table; its solved pose library for a kit is
``poses/<name>.<kit>.toml`` (written by ``mvrender poses solve``; hand edits there are kept).

    [profile]
    description = "jazz: traditional grip in the left hand, lighter strokes"
    hands = "optimal"                 # default limb assignment
    grip = { L = "traditional", R = "matched" }
    stroke_height = 0.22              # metres the stick tip rises from DOWN to UP
    [profile.body]                    # a ~1.75 m adult by default; height scales every length
    model = "human"                   # or "mannequin" (`body = "mannequin"` alone is short for this)
    height = 1.80
    [profile.looks]                   # the human's colours, sRGB 0..1 (skin, hair, shirt, trousers, shoes)
    shirt = [0.16, 0.33, 0.45]
    [profile.params]                  # kit parameter overrides (delta, a, rho, …)
    delta = 0.09
    [profile.elasticity]              # per event type
    RIDE = 0.8
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path
from typing import Annotated, Literal

import pydantic

from mvrender.animation.kit import Kit, KitFile, Params
from mvrender.animation.skeleton import Proportions
from mvrender.errors import KitError
from mvrender.resources import data_dir
from mvrender.tomlio import Frozen, load_model

REFERENCE_HEIGHT = 1.75
Grip = Literal["matched", "traditional"]
Unit = Annotated[float, pydantic.Field(ge=0.0, le=1.0)]
Colour = tuple[Unit, Unit, Unit]


class Body(Frozen):
    model: Literal["mannequin", "human"] = pydantic.Field(
        "human", description="the rendered drummer: a wooden mannequin or a skinned human")
    height: float = pydantic.Field(REFERENCE_HEIGHT, ge=1.3, le=2.2,
                                   description="metres, scales every length")
    upper_arm: float | None = pydantic.Field(None, ge=0.18, le=0.42)
    forearm: float | None = pydantic.Field(None, ge=0.16, le=0.38)
    thigh: float | None = pydantic.Field(None, ge=0.3, le=0.6)
    shin: float | None = pydantic.Field(None, ge=0.3, le=0.6)
    stick_length: float | None = pydantic.Field(None, ge=0.3, le=0.5)


class Looks(Frozen):
    """The human drummer's colours, sRGB in 0..1 (the mannequin has its own)."""

    skin: Colour = (0.80, 0.60, 0.49)
    hair: Colour = (0.22, 0.15, 0.10)
    shirt: Colour = (0.16, 0.33, 0.45)
    trousers: Colour = (0.13, 0.15, 0.20)
    shoes: Colour = (0.12, 0.12, 0.13)


class ParamOverrides(Frozen):
    delta: float | None = pydantic.Field(None, gt=0.0, lt=1.0)
    a: float | None = pydantic.Field(None, gt=0.0, lt=1.0)
    rho: float | None = pydantic.Field(None, gt=0.0, lt=1.0)


class ProfileSpec(Frozen):
    description: str = ""
    kit: str | None = None
    hands: Literal["simple", "pairwise", "optimal"] = "optimal"
    grip: dict[Literal["L", "R"], Grip] = {"L": "matched", "R": "matched"}
    stroke_height: float = pydantic.Field(0.30, ge=0.05, le=0.6, description="metres")
    body: Body = Body()
    looks: Looks = Looks()
    params: ParamOverrides = ParamOverrides()
    elasticity: dict[str, Annotated[float, pydantic.Field(ge=0.0, le=1.0)]] = {}


    @pydantic.field_validator("body", mode="before")
    @classmethod
    def _model_alone(cls, value):
        """``body = "human"`` is short for ``[profile.body] model = "human"``."""
        return {"model": value} if isinstance(value, str) else value


class ProfileFile(Frozen):
    profile: ProfileSpec


class Profile:
    """A loaded profile: its name, settings, body proportions and grips."""

    def __init__(self, name: str, spec: ProfileSpec, path: Path | None):
        self.name, self.spec, self.path = name, spec, path

    @property
    def proportions(self) -> Proportions:
        b = self.spec.body
        k = b.height / REFERENCE_HEIGHT
        base = Proportions()
        scaled = {f.name: getattr(base, f.name) * k for f in fields(Proportions)
                  if f.name not in ("stick_length", "stick_grip")}
        p = replace(base, **scaled)
        extra = {n: getattr(b, n) for n in ("upper_arm", "forearm", "thigh", "shin", "stick_length")
                 if getattr(b, n) is not None}
        return replace(p, **extra)

    @property
    def grips(self) -> dict[str, str]:
        return {"L": self.spec.grip.get("L", "matched"), "R": self.spec.grip.get("R", "matched")}

    def apply(self, kit: Kit) -> Kit:
        """The kit with this profile's parameter and elasticity overrides."""
        spec = kit.spec
        over = {k: v for k, v in self.spec.params.model_dump().items() if v is not None}
        params = Params(**{**spec.params.model_dump(), **over})
        events = dict(spec.events)
        for t, el in self.spec.elasticity.items():
            if t not in events:
                raise KitError(f"event type {t!r} is not in kit {kit.name} ({', '.join(events)})",
                               path=self.path, field=f"profile.elasticity.{t}")
            events[t] = events[t].model_copy(update={"el": el})
        if not over and not self.spec.elasticity:
            return kit
        new = KitFile.model_validate({**spec.model_dump(), "params": params.model_dump(),
                                      "events": {k: v.model_dump() for k, v in events.items()}})
        return Kit(new, kit.path, {n: t for n, t in kit._gm.items()}, {n: t for n, t in kit._td11.items()})


def load_profile(name_or_path: str | Path = "default") -> Profile:
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = data_dir("poses") / f"{name_or_path}.toml"
        if not path.exists():
            known = sorted(p.stem for p in data_dir("poses").glob("*.toml") if "." not in p.stem)
            raise KitError(f"no such drummer profile (known: {', '.join(known)})", path=path)
    spec = load_model(path, ProfileFile, KitError).profile
    return Profile(path.stem, spec, path)
