"""Drum events: what the drummer plays, in seconds, after the MIDI is read."""

from __future__ import annotations

from dataclasses import dataclass

# The paper's animation event types (section 2.4), plus kit extensions.
EVENT_TYPES = (
    "BASS", "SNARE", "RIM", "HIGHTOM", "MIDTOM", "FLOORTOM", "CRASH", "RIDE", "RIDEBELL",
    "SPLASH", "CHINA", "HIHATOPEN", "HIHATCLOSED", "HIHATPEDAL", "COWBELL",
    # extensions a kit may use
    "CRASH2", "LOWTOM", "FLOORTOM2", "SIDESTICK", "TOMRIM",
)


@dataclass(frozen=True, order=True)
class DrumEvent:
    """One percussion hit.

    time_s     : seconds from the start of the song (through the full tempo map)
    type       : animation event type (one of EVENT_TYPES, or a kit-defined one)
    velocity01 : MIDI velocity / 127, in (0, 1]
    note       : the MIDI note number that produced it
    source     : where it came from, e.g. "track 1 ch 10"
    """

    time_s: float
    type: str
    velocity01: float
    note: int
    source: str = ""

    def __post_init__(self):
        if not (self.time_s >= 0.0):
            raise ValueError(f"DrumEvent.time_s must be >= 0, got {self.time_s}")
        if not (0.0 < self.velocity01 <= 1.0):
            raise ValueError(f"DrumEvent.velocity01 must be in (0, 1], got {self.velocity01}")
        if not (0 <= self.note <= 127):
            raise ValueError(f"DrumEvent.note must be in 0..127, got {self.note}")
        if not self.type or not self.type.isupper():
            raise ValueError(f"DrumEvent.type must be an upper-case event type, got {self.type!r}")

    @classmethod
    def many(cls, time_s: list[float], types: list[str], velocity01: list[float], notes: list[int],
             sources: list[str]) -> list["DrumEvent"]:
        """Events from parallel lists, all checked as ``__post_init__`` checks one, but at a fraction of
        the cost of one constructor call each (a long song has tens of thousands of events). When one
        fails a check, the constructor is called for the events in order, so the same error is raised."""
        if not (all(t >= 0.0 for t in time_s) and all(0.0 < v <= 1.0 for v in velocity01)
                and all(0 <= n <= 127 for n in notes) and all(t and t.isupper() for t in set(types))):
            return [cls(*args) for args in zip(time_s, types, velocity01, notes, sources)]
        new, out = object.__new__, []
        for args in zip(time_s, types, velocity01, notes, sources):
            e = new(cls)
            e.__dict__.update(zip(_FIELDS, args))    # frozen: set once, here, as the constructor would
            out.append(e)
        return out


_FIELDS = ("time_s", "type", "velocity01", "note", "source")
assert tuple(DrumEvent.__dataclass_fields__) == _FIELDS and not hasattr(DrumEvent, "__slots__")
