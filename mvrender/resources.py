"""Where the data folders are — from a checkout and from an installed wheel alike — and where generated
files go.

The repository keeps ``kits/ poses/ scenes/ configs/ demo/ bodies/`` at its top level; a wheel carries
the same folders inside the package, as ``mvrender/data/<name>/`` (pyproject.toml maps them).
``data_dir(name)`` finds whichever is there. Files mvrender generates (solved pose libraries, the demo's
assets) are written beside the shipped ones when that folder is writable (a checkout), else under
``cache_dir()``: ``$MVRENDER_CACHE_DIR``, else ``$XDG_CACHE_HOME/mvrender``, else ``~/.cache/mvrender``.
"""

from __future__ import annotations

import os
from functools import cache
from importlib.resources import files
from pathlib import Path

DATA_FOLDERS = ("kits", "poses", "scenes", "configs", "demo", "bodies")


@cache
def package_root() -> Path:
    """The folder of the ``mvrender`` package itself."""
    return Path(str(files("mvrender")))


@cache
def data_dir(name: str) -> Path:
    """The shipped data folder ``name`` (one of DATA_FOLDERS): the wheel's copy inside the package, or
    the checkout's top-level folder. Raises FileNotFoundError naming both places when neither exists."""
    if name not in DATA_FOLDERS:
        raise ValueError(f"unknown data folder {name!r} ({', '.join(DATA_FOLDERS)})")
    installed = package_root() / "data" / name
    if installed.is_dir():
        return installed
    checkout = package_root().parent / name
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"mvrender's {name}/ folder is missing (looked in {installed} and {checkout})")


def cache_dir() -> Path:
    """The user cache folder for generated files (not created here)."""
    explicit = os.environ.get("MVRENDER_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "mvrender"


def is_writable(folder: Path) -> bool:
    """Whether files can be created in ``folder`` (an existing folder)."""
    return folder.is_dir() and os.access(folder, os.W_OK | os.X_OK)


def generated_dir(name: str) -> Path:
    """Where generated files of data folder ``name`` go: the shipped folder when it is writable, else the
    same name under the cache dir."""
    try:
        shipped = data_dir(name)
    except FileNotFoundError:
        shipped = None
    if shipped is not None and is_writable(shipped):
        return shipped
    return cache_dir() / name


def named_file(folder: str, name: str, what: str, error) -> Path:
    """``<data folder>/<name>.toml``, or ``error`` ("no such <what> (known: …)") naming the shipped ones."""
    path = data_dir(folder) / f"{name}.toml"
    if not path.exists():
        known = sorted(p.stem for p in data_dir(folder).glob("*.toml"))
        raise error(f"no such {what} (known: {', '.join(known)})", path=path)
    return path
