"""Load TOML files into validated, frozen pydantic models, with one-line errors.

Every error names the file, the key path, the value found and what is allowed, in one wording for
every kind of file, e.g. ``kits/x.toml: pieces.snare.diameter: 5 is out of range > 0.05 and < 1.2``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, TypeVar

import pydantic

from mvrender.errors import MvrenderError
from mvrender.validation import describe

M = TypeVar("M", bound=pydantic.BaseModel)


class Frozen(pydantic.BaseModel):
    """Base for every file-backed model: unknown keys are errors, instances are immutable."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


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


def validate(data: dict[str, Any], model: type[M], path: Path | str, error: type[MvrenderError]) -> M:
    """Validate ``data`` as ``model``; the first problem becomes a one-line ``error`` (see validation.py)."""
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        field, message = describe(exc, model, data)
        raise error(message, path=path, field=field) from None


def load_model(path: Path, model: type[M], error: type[MvrenderError]) -> M:
    return validate(read_toml(path, error), model, path, error)

