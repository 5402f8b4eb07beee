"""Every user-facing failure is an MvrenderError: one line, naming the file and the field.

The CLI prints ``str(error)`` on stderr and exits with ``error.exit_code`` (2 for bad input).
"""

from __future__ import annotations


class MvrenderError(Exception):
    """A failure the user can fix; printed as one line, exit code 2."""

    exit_code = 2

    def __init__(self, message: str, *, path: str | None = None, field: str | None = None):
        self.path = str(path) if path is not None else None
        self.field = field
        parts = [p for p in (self.path, field) if p]
        prefix = ": ".join(parts)
        text = f"{prefix}: {message}" if prefix else message
        super().__init__(" ".join(text.split()))  # always one line


class MidiError(MvrenderError):
    """The MIDI file cannot be read, or holds nothing to play."""


class KitError(MvrenderError):
    """A kit, pose or profile file is invalid."""


class ConfigError(MvrenderError):
    """A render config or a --set override is invalid."""


class AudioError(MvrenderError):
    """The audio file cannot be decoded."""


class ModelError(MvrenderError):
    """A trained model a command needs (the transcriber's weights) is missing or unreadable."""


class SceneError(MvrenderError):
    """A scene file or a mesh file named by a kit is missing or invalid."""


class JobError(MvrenderError):
    """A render job cannot start or resume (existing output, changed inputs)."""
