"""Pydantic's first validation error → one line: the key path, the value found and what is allowed.

One wording for every file kind (render configs, kits, stages, drummer profiles), e.g.

    camera.fov: 260 is out of range 1..179
    pieces.snare.kind: 'drum' is not allowed (allowed: 'kick', 'snare', … or 'cowbell')
    lights.0.radiance: 'x' is not a number
    lights.0.position: [1, 2] has too few elements (must have 3)
    render.widht: unknown key (allowed: denoise, denoise_quality, …)

Ranges, lengths and allowed keys are read from the model's own fields, so the text cannot drift from
what is validated.
"""

from __future__ import annotations

import types
import typing
from typing import Annotated, Any, get_args, get_origin

import pydantic
from pydantic.fields import FieldInfo

_RANGE = {"greater_than", "greater_than_equal", "less_than", "less_than_equal"}
_TYPES = {"int_parsing": "an integer", "int_from_float": "an integer", "int_type": "an integer",
          "float_parsing": "a number", "float_type": "a number", "bool_parsing": "true or false",
          "bool_type": "true or false", "string_type": "a string", "tuple_type": "an array",
          "list_type": "an array", "model_type": "a table", "dict_type": "a table",
          "model_attributes_type": "a table", "finite_number": "a finite number"}
_BOUNDS = (("ge", True, False), ("gt", True, True), ("le", False, False), ("lt", False, True))


def describe(exc: pydantic.ValidationError, model: type[pydantic.BaseModel], data: Any) -> tuple[str, str]:
    """(key path, message) for the first error of ``exc``, raised validating ``data`` as ``model``."""
    first = exc.errors(include_url=False)[0]
    loc, kind, ctx = first["loc"], first["type"], first.get("ctx", {})
    value = first.get("input")
    field = key_path(loc) or "(top level)"
    if kind in _RANGE:
        return field, f"{_show(value)} is out of range {_range_text(model, loc, ctx)}"
    if kind == "literal_error":
        return field, f"{_show(value)} is not allowed (allowed: {ctx.get('expected', '')})"
    if kind in _TYPES:
        return field, f"{'a table' if isinstance(value, dict) else _show(value)} is not {_TYPES[kind]}"
    if kind in ("too_short", "too_long"):
        return field, f"{_show(value)} must have {_length_text(model, loc, ctx)} elements"
    if kind == "missing" and loc and isinstance(loc[-1], int):
        n = _fixed_length(model, loc[:-1])
        return key_path(loc[:-1]), (f"{_show(_value_at(data, loc[:-1]))} has too few elements"
                                    + (f" (must have {n})" if n else ""))
    if kind == "missing":
        return field, "required key is missing"
    if kind == "extra_forbidden":
        allowed = allowed_keys(model, loc[:-1])
        return field, "unknown key" + (f" (allowed: {', '.join(allowed)})" if allowed else "")
    if kind in ("value_error", "assertion_error"):
        return field, str(ctx.get("error", first["msg"]))
    if "input" in first and not isinstance(value, (dict, list, tuple)):
        return field, f"{value!r}: {first['msg']}"
    return field, first["msg"]


def key_path(loc: tuple) -> str:
    """``("pieces", "snare", "diameter")`` → ``pieces.snare.diameter`` (pydantic's own parts dropped)."""
    return ".".join(str(p) for p in loc if not _internal(p))


def allowed_keys(model: type[pydantic.BaseModel], loc: tuple) -> list[str]:
    """The keys of the table at ``loc`` (sorted), or [] where it is not a model's table."""
    node, _ = _node_at(model, loc)
    return sorted(node.model_fields) if _is_model(node) else []


def _internal(part) -> bool:
    return isinstance(part, str) and (part.startswith("function-") or part == "[key]")


def _show(value) -> str:
    """A value as the user wrote it (arrays as [..])."""
    def lists(v):
        return [lists(x) for x in v] if isinstance(v, (tuple, list)) else v
    return repr(lists(value))


def _value_at(data, loc: tuple):
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


# -- what the model allows at a key path ------------------------------------------------------------------
def _node_at(model: type[pydantic.BaseModel], loc: tuple) -> tuple[Any, list]:
    """The type at ``loc`` inside ``model`` and its constraints (``Ge(1)``, …); (None, []) where lost."""
    node, constraints = model, []
    for part in loc:
        if _internal(part):
            continue
        node, _ = _unwrap(node)
        if _is_model(node):
            info = node.model_fields.get(part)
            if info is None:
                return None, []
            node, constraints = info.annotation, list(info.metadata)
            continue
        origin, args = get_origin(node), get_args(node)
        if origin is dict and len(args) == 2:
            node = args[1]
        elif origin in (tuple, list) and isinstance(part, int) and args:
            variadic = origin is list or args[-1] is Ellipsis
            node = args[0] if variadic else (args[part] if part < len(args) else None)
        else:
            return None, []
        constraints = []
    node, more = _unwrap(node)
    return node, constraints + more


def _unwrap(node) -> tuple[Any, list]:
    """``Annotated[X, …]`` and ``X | None`` → X, with the Annotated constraints."""
    constraints: list = []
    while True:
        origin = get_origin(node)
        if origin is Annotated:
            node, *extra = get_args(node)
            for e in extra:
                constraints += e.metadata if isinstance(e, FieldInfo) else [e]
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in get_args(node) if a is not type(None)]
            node = next((a for a in members if _is_model(a)), members[0])
        else:
            return node, constraints


def _is_model(node) -> bool:
    return isinstance(node, type) and issubclass(node, pydantic.BaseModel)


def _fixed_length(model, loc: tuple) -> int | None:
    """The number of elements of the fixed-length array (``tuple[float, float, float]``) at ``loc``."""
    node, _ = _node_at(model, loc)
    args = get_args(node)
    if get_origin(node) is tuple and args and args[-1] is not Ellipsis:
        return len(args)
    return None


def _length_text(model, loc: tuple, ctx: dict) -> str:
    """'3' for a fixed-length array; 'at least 1' / 'at most 4' for a bounded one."""
    if "min_length" in ctx:
        return f"at least {ctx['min_length']}"
    n = _fixed_length(model, loc)
    return str(n) if n is not None else f"at most {ctx.get('max_length')}"


def _range_text(model, loc: tuple, ctx: dict) -> str:
    """'1..179', '> 1 and <= 240', '>= 0' for the numeric value at ``loc`` (the model's bounds, else the
    one pydantic reports)."""
    found = {}
    for c in _node_at(model, loc)[1]:
        for attr, is_lo, open_ in _BOUNDS:
            if getattr(c, attr, None) is not None:
                found["lo" if is_lo else "hi"] = (getattr(c, attr), open_)
    if not found:
        found = {"lo" if is_lo else "hi": (ctx[attr], open_) for attr, is_lo, open_ in _BOUNDS if attr in ctx}
    lo, hi = found.get("lo"), found.get("hi")
    if lo is not None and hi is not None and not lo[1] and not hi[1]:
        return f"{lo[0]:g}..{hi[0]:g}"
    parts = [f"{'>' if lo[1] else '>='} {lo[0]:g}"] if lo is not None else []
    if hi is not None:
        parts.append(f"{'<' if hi[1] else '<='} {hi[0]:g}")
    return " and ".join(parts) or "(see the docs)"
