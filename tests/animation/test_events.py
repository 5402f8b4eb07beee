"""DrumEvent: validated on construction, also when many are made at once."""

import pytest

from mvrender.animation.events import DrumEvent


def test_many_equals_one_by_one():
    args = ([0.0, 0.5, 0.5], ["SNARE", "BASS", "HIHATCLOSED"], [1.0, 0.25, 0.5], [38, 36, 42],
            ["track 1 ch 10"] * 3)
    many = DrumEvent.many(*args)
    assert many == [DrumEvent(*row) for row in zip(*args)]
    assert all(type(e) is DrumEvent for e in many)
    with pytest.raises(AttributeError):
        many[0].time_s = 2.0   # frozen like any other


@pytest.mark.parametrize("field, value, match", [
    (0, -0.1, "time_s must be >= 0"),
    (2, 0.0, r"velocity01 must be in \(0, 1\]"),
    (2, 1.5, r"velocity01 must be in \(0, 1\]"),
    (3, 128, "note must be in 0..127"),
    (1, "snare", "upper-case event type"),
])
def test_many_raises_what_the_constructor_raises(field, value, match):
    rows = [[0.0, "SNARE", 0.5, 38, ""], [1.0, "BASS", 0.5, 36, ""]]
    rows[1][field] = value
    with pytest.raises(ValueError, match=match):
        DrumEvent.many(*map(list, zip(*rows)))
