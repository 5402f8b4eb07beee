"""What the studio writes, and where it may: a render config (``configs/<name>.toml``), a stage
(``scenes/<name>.toml``) and the drummer's pose file (wherever ``animation.pose_files`` keeps it: the
project's ``poses/`` or its copy in the user cache). Nothing else, and never outside those folders.

A name from the page is a plain file name (letters, digits, ``-``, ``_``, ``.``; no ``/``, no ``..``);
the file is validated as the renderer reads it (config.validate_config, the Stage model) before it is
written, atomically (fsio). A refused value raises its one-line message and writes nothing.
"""

from __future__ import annotations

import re
from pathlib import Path

import tomli_w

from mvrender.config import Config, tuples, validate_config
from mvrender.errors import MvrenderError
from mvrender.fsio import write_text_atomic
from mvrender.resources import cache_dir, data_dir
from mvrender.scene.stage import Stage

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class SaveRoots:
    """The folders the studio writes into: ``root``/configs and ``root``/scenes (``root``: the
    ``--save-dir``, else the working directory), and the pose folders."""

    def __init__(self, root: Path):
        self.root = Path(root).resolve()

    @property
    def pose_folders(self) -> list[Path]:
        return [data_dir("poses").resolve(), (cache_dir() / "poses").resolve()]

    def file(self, folder: str, name: str) -> Path:
        """``root/folder/name.toml`` for a plain ``name`` (MvrenderError naming the field otherwise)."""
        name = str(name)
        if name.endswith(".toml"):
            name = name[:-5]
        if not NAME.fullmatch(name) or ".." in name:
            raise MvrenderError(f"{name!r} is not a plain file name (letters, digits, - _ . ; no / or ..)",
                                field="name")
        path = (self.root / folder / f"{name}.toml").resolve()
        inside(path, [self.root / folder])
        return path

    def shown(self, path: Path) -> str:
        """``path`` as a render command names it: relative to the working directory when inside it."""
        try:
            return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
        except ValueError:
            return str(path)


def inside(path: Path, folders: list[Path]) -> Path:
    """``path`` resolved, when it lies in one of ``folders`` (MvrenderError otherwise)."""
    p = Path(path).resolve()
    for folder in folders:
        f = Path(folder).resolve()
        if p == f or f in p.parents:
            return p
    raise MvrenderError(f"refused: the studio writes only into {', '.join(map(str, folders))}", path=p)


def _plain(value):
    """A dumped model as TOML can hold it: tuples as lists, no None."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _compact(text: str) -> str:
    """TOML with every array of numbers or strings on one line (``position = [1.5, 1.5, -2.5]``)."""
    def one_line(m: re.Match) -> str:
        return "[" + ", ".join(x.strip().rstrip(",") for x in m.group(1).splitlines()) + "]"

    return re.sub(r"\[\n((?:\s+[^\[\]{}\n]+,\n)+)\s*\]", one_line, text)


def config_toml(cfg: Config) -> str:
    """The config as a preset file: only what differs from the defaults."""
    data = _plain(cfg.model_dump(mode="json", exclude_defaults=True))
    return "# written by `mvrender studio`\n" + _compact(tomli_w.dumps(data))


def stage_toml(stage: Stage) -> str:
    return "# written by `mvrender studio`\n" + _compact(tomli_w.dumps(_plain(stage.model_dump(mode="json"))))


def save_config(roots: SaveRoots, name: str, cfg: Config) -> Path:
    """Write ``cfg`` as ``configs/<name>.toml`` (named ``name``), validated again from the text."""
    import tomllib

    path = roots.file("configs", name)
    cfg = cfg.model_copy(update={"name": path.stem, "description": f"{cfg.name}, edited in mvrender studio"})
    text = config_toml(cfg)
    validate_config(tomllib.loads(text), roots.shown(path))
    return write_text_atomic(path, text)


def save_stage(roots: SaveRoots, name: str, stage: Stage) -> Path:
    """Write ``stage`` as ``scenes/<name>.toml`` (named ``name``)."""
    import tomllib

    from mvrender.errors import SceneError
    from mvrender.tomlio import validate

    path = roots.file("scenes", name)
    stage = stage.model_copy(update={"name": path.stem})
    text = stage_toml(stage)
    validate(tuples(tomllib.loads(text)), Stage, roots.shown(path), SceneError)
    return write_text_atomic(path, text)
