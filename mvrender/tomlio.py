"""Load TOML files into validated, frozen pydantic models, with one-line errors.

Every error names the file, the key path and what was found and what is allowed, e.g.
``configs/x.toml: camera.fov: 260 is out of range 1..179`` (the model's own message).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, TypeVar

import pydantic

from mvrender.errors import MvrenderError

M = TypeVar("M", bound=pydantic.BaseModel)


class Frozen(pydantic.BaseModel):
    """Base for every file-backed model: unknown keys are errors, instances are immutable."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True)


def read_toml(path: Path, error: type[MvrenderError]) -> dict[str, Any]:
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise error("file not found", path=path) from None
    except IsADirectoryError:
        raise error("is a directory, expected a TOML file", path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"not valid TOML: {exc}", path=path) from None
    except UnicodeDecodeError as exc:
        raise error(f"not valid TOML (not UTF-8 text: {exc.reason})", path=path) from None


def key_path(loc: tuple) -> str:
    return ".".join(str(p) for p in loc if not (isinstance(p, str) and p.startswith("function-")))


def validate(data: dict[str, Any], model: type[M], path: Path | str, error: type[MvrenderError]) -> M:
    """Validate ``data`` as ``model``; the first problem becomes a one-line ``error``."""
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        loc = key_path(first["loc"]) or "(top level)"
        msg = first["msg"]
        if first["type"] == "extra_forbidden":
            allowed = _allowed_keys(model, first["loc"][:-1])
            msg = f"unknown key{(' (allowed: ' + ', '.join(allowed) + ')') if allowed else ''}"
        elif "input" in first and not isinstance(first["input"], (dict, list)):
            msg = f"{first['input']!r}: {msg}"
        raise error(msg, path=path, field=loc) from None


def load_model(path: Path, model: type[M], error: type[MvrenderError]) -> M:
    return validate(read_toml(path, error), model, path, error)


def _allowed_keys(model: type[pydantic.BaseModel], loc: tuple) -> list[str]:
    """Field names of the sub-model at ``loc`` (best effort, for the error text)."""
    current: Any = model
    for part in loc:
        if isinstance(part, int) or current is None:
            return []
        fields = getattr(current, "model_fields", None)
        if fields is None:
            return []
        if part in fields:
            current = model_in(fields[part].annotation)
        else:  # a dict of models: the key is a user name
            current = current if hasattr(current, "model_fields") else None
    if current is None or not hasattr(current, "model_fields"):
        return []
    return sorted(current.model_fields)


def model_in(annotation: Any):
    """The pydantic model class a field annotation holds (directly, or inside Optional/list/…), or None."""
    if isinstance(annotation, type) and issubclass(annotation, pydantic.BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = model_in(arg)
        if found is not None:
            return found
    return None
