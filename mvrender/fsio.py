"""Atomic file writes: every file mvrender writes appears under its final name whole, or not at all.

``atomic_path(target)`` yields a hidden temporary path in the target's folder
(``.<name>.<pid>.<random>.part<suffix>``; resumable jobs sweep ``.*.part*`` names from their work dir).
The caller writes to it; on a normal exit it is renamed onto the target with ``os.replace`` (atomic on
one file system), on any exception it is removed and the exception goes on. Nothing else writes files.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temp_path_for(target: Path, suffix: str | None = None) -> Path:
    """A fresh hidden name beside ``target``; ``suffix`` (default: the target's) keeps tools that pick a
    format by extension (PIL, ffmpeg, numpy's .npz) writing the right one."""
    target = Path(target)
    tail = target.suffix if suffix is None else suffix
    return target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.part{tail}")


@contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None, *,
                mkdir: bool = True) -> Iterator[Path]:
    """Write to the yielded temporary path; it replaces ``target`` when the block ends without an error,
    and is deleted when it raises (``target`` is then untouched)."""
    target = Path(target)
    if mkdir:
        target.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path_for(target, suffix)
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass


def write_bytes_atomic(target: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    return Path(target)


def write_text_atomic(target: str | os.PathLike, text: str) -> Path:
    return write_bytes_atomic(target, text.encode("utf-8"))
