"""Drum events: what the drummer plays, in seconds, after the MIDI is read."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class Limb(str, Enum):
    """The four limbs that play: left/right hand, left/right foot."""

    L = "L"
    R = "R"
    LF = "LF"
    RF = "RF"


HANDS = (Limb.L, Limb.R)
FEET = (Limb.LF, Limb.RF)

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
