"""The vectorised track scanner (``midi._scan_track``) against the event-by-event decoder.

Tracks of at least ``SCAN_MIN_BYTES`` are decoded by the scanner, which leaves anything unusual to the
decoder; the results, warnings and errors must be the same either way. The inline MIDI fixtures of
test_midi.py are all shorter than that, so here seeded random files above the threshold cover every
feature (running status, also across meta and sysex events, note on/off and velocity-0 note-offs, CC,
program change, pitch bend, aftertouch, F0 and F7 sysex, meta events, 1-4 byte delta times, several
tracks, SMF type 0 and 1), each track is decoded both ways, and the files are read both ways.
"""

from __future__ import annotations

import random
import struct
import warnings
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from mvrender.animation import midi
from mvrender.animation.midi import SCAN_MIN_BYTES, load_note_map, read_midi
from mvrender.errors import MidiError

NOTE_MAP = load_note_map()
ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
CORPUS = DATA / "corpus"   # vendored, with its licences
REAL_FILES = sorted(CORPUS.glob("**/*.mid"))
EOT = b"\x00\xFF\x2F\x00"
NEVER = 1 << 62        # a SCAN_MIN_BYTES no track reaches: every track is decoded event by event
DRUM_NOTES = (35, 36, 38, 40, 42, 44, 46, 49, 51, 53, 57, 22, 26, 99)   # 22/26: TD-11; 99: not mapped


# ---------------------------------------------------------------- random SMF files

def varlen(n: int) -> bytes:
    """The SMF variable-length number of ``n`` (1 to 4 bytes for n < 2**28)."""
    out = [n & 0x7F]
    while n := n >> 7:
        out.append(0x80 | (n & 0x7F))
    return bytes(reversed(out))


def random_delta(rng: random.Random) -> int:
    """Mostly short delta times, sometimes 2, 3 or (rarely: they add up, and a song longer than a day
    is refused) 4 bytes long."""
    r = rng.random()
    if r < 0.3:
        return 0
    if r < 0.85:
        return rng.randrange(1, 128)
    if r < 0.97:
        return rng.randrange(128, 2000)
    if r < 0.999:
        return rng.randrange(1 << 14, (1 << 14) + 500)
    return rng.randrange(1 << 21, (1 << 21) + 100)


def meta(kind: int, payload: bytes) -> bytes:
    return bytes([0xFF, kind]) + varlen(len(payload)) + payload


def random_meta(rng: random.Random) -> bytes:
    """A tempo, time signature, track name, text, marker or unknown meta event (some of them malformed:
    a tempo of 2 bytes, a time signature denominator of 2**7 — the decoders warn about both)."""
    kind = rng.choice(["tempo", "tempo", "meter", "name", "text", "marker", "unknown", "bad tempo",
                       "bad meter"])
    if kind == "tempo":
        return meta(0x51, rng.randrange(200_000, 1_000_000).to_bytes(3, "big"))
    if kind == "meter":
        return meta(0x58, bytes([rng.choice([2, 3, 4, 5, 6, 7, 12]), rng.choice([1, 2, 3]), 24, 8]))
    if kind == "bad tempo":
        return meta(0x51, b"\x07\xa1")
    if kind == "bad meter":
        return meta(0x58, bytes([4, 7, 24, 8]))
    text = bytes(rng.choice(b"abcdefgh XYZ") for _ in range(rng.randrange(0, 40)))
    return meta({"name": 0x03, "text": 0x01, "marker": 0x06, "unknown": 0x7F}[kind], text)


def random_sysex(rng: random.Random) -> bytes:
    """F0 sysex (a GS drum-part change, GS reset, XG part mode, XG System On, GM System On or random
    bytes) or an F7 escape."""
    kind = rng.choice(["gs part", "gs reset", "xg part", "xg on", "gm on", "random", "escape", "escape"])
    if kind == "gs part":
        part = rng.choice([0x10, 0x11, 0x19, 0x1A])
        body = bytes([0x41, 0x10, 0x42, 0x12, 0x40, part, 0x15, rng.choice([0, 1, 2]), 0x00, 0xF7])
    elif kind == "gs reset":
        body = bytes([0x41, 0x10, 0x42, 0x12, 0x40, 0x00, 0x7F, 0x00, 0x41, 0xF7])
    elif kind == "xg part":
        body = bytes([0x43, 0x10, 0x4C, 0x08, rng.choice([0, 9, 10, 11]), 0x07, rng.choice([0, 1, 3]), 0xF7])
    elif kind == "xg on":
        body = bytes([0x43, 0x10, 0x4C, 0x00, 0x00, 0x7E, 0x00, 0xF7])
    elif kind == "gm on":
        body = bytes([0x7E, 0x7F, 0x09, 0x01, 0xF7])
    elif kind == "random":
        body = bytes(rng.randrange(128) for _ in range(rng.randrange(0, 200))) + b"\xF7"
    else:   # an escape: any bytes at all, even status bytes
        return b"\xF7" + varlen(n := rng.randrange(0, 12)) + bytes(rng.randrange(256) for _ in range(n))
    return b"\xF0" + varlen(len(body)) + body


def random_channel(rng: random.Random, drums: bool) -> tuple[int, bytes]:
    """(status, data bytes) of a random channel message, on the drum channel (10) mostly if ``drums``."""
    ch = 9 if drums and rng.random() < 0.8 else rng.randrange(16)
    kind = rng.choices(["on", "on0", "off", "cc", "cc4", "bank", "program", "pressure", "poly", "bend"],
                       [40, 8, 6, 6, 6, 2, 3, 3, 3, 3])[0]
    note = rng.choice(DRUM_NOTES) if ch == 9 else rng.randrange(128)
    if kind == "on":
        return 0x90 | ch, bytes([note, rng.randrange(1, 128)])
    if kind == "on0":
        return 0x90 | ch, bytes([note, 0])
    if kind == "off":
        return 0x80 | ch, bytes([note, rng.randrange(128)])
    if kind in ("cc", "cc4"):
        return 0xB0 | ch, bytes([4 if kind == "cc4" else rng.randrange(128), rng.randrange(128)])
    if kind == "bank":       # bank select MSB: 127 is an XG drum voice
        return 0xB0 | ch, bytes([0, rng.choice([0, 8, 126, 127, 127])])
    if kind == "program":
        return 0xC0 | ch, bytes([rng.randrange(128)])
    if kind == "pressure":
        return 0xD0 | ch, bytes([rng.randrange(128)])
    if kind == "poly":
        return 0xA0 | ch, bytes([note, rng.randrange(128)])
    return 0xE0 | ch, bytes([rng.randrange(128), rng.randrange(128)])


def random_system(rng: random.Random) -> bytes:
    """A system real-time byte (F8 … FE) or system common message (F1, F2, F3, F6): no part of a MIDI
    file, but found in some; the decoders skip them."""
    status = rng.choice([0xF1, 0xF2, 0xF3, 0xF6, *range(0xF8, 0xFF)])
    return bytes([status]) + bytes(rng.randrange(128) for _ in range(midi.SYSTEM_SKIPPED[status]))


def with_real_time(rng: random.Random, data: bytes, first: int = 0) -> bytes:
    """``data`` (a channel message's data bytes) with a system real-time byte before one of them, from
    the ``first`` on (1 for running status: a real-time byte first would be an event of its own)."""
    if len(data) <= first:
        return data
    at = rng.randrange(first, len(data))
    return data[:at] + bytes([rng.randrange(0xF8, 0xFF)]) + data[at:]


def random_track(rng: random.Random, n_events: int, *, drums: bool = True, scannable: bool = True,
                 name: bytes | None = None) -> bytes:
    """An MTrk body of ``n_events`` random events, running status wherever allowed (also across meta,
    sysex and system events); in most tracks a few system real-time and common messages. Unless
    ``scannable``, running status after a one-data-byte message (program change, channel pressure) and
    real-time bytes among a message's data bytes: valid things the scanner leaves to the decoder."""
    out = bytearray()
    if name is not None:
        out += b"\x00" + meta(0x03, name)
    running = None
    system = 0.02 if rng.random() < 0.7 else 0.0     # how often a system message comes
    for _ in range(n_events):
        out += varlen(random_delta(rng))
        r = rng.random()
        if r < 0.04:
            out += random_meta(rng)
        elif r < 0.07:
            out += random_sysex(rng)
        elif r < 0.07 + system:
            out += random_system(rng)
        else:
            status, data = random_channel(rng, drums)
            if running is not None and rng.random() < 0.5:
                status = running      # the same status again, so that it can be left out
                data = data[:1] if status & 0xF0 in (0xC0, 0xD0) else (data + b"\x40")[:2]
            one_byte = status & 0xF0 in (0xC0, 0xD0)
            interleave = not scannable and rng.random() < 0.01
            if status == running and (not scannable or not one_byte) and rng.random() < 0.8:
                out += with_real_time(rng, data, first=1) if interleave else data
            else:
                out += bytes([status]) + (with_real_time(rng, data) if interleave else data)
            running = status
    ending = rng.random()
    if ending < 0.8:
        out += varlen(random_delta(rng)) + meta(0x2F, b"")
        if ending < 0.1:
            out += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 30)))   # ignored after it
    return bytes(out)


def random_smf(rng: random.Random, *, scannable: bool = True) -> bytes:
    """A type 0 or type 1 file, tracks above and below SCAN_MIN_BYTES, PPQ or SMPTE time division."""
    fmt = rng.choice([0, 1, 1])
    division = rng.choice([96, 480, 960, 0xE728])          # 0xE728: SMPTE 25 fps, 40 ticks per frame
    if fmt == 0:
        bodies = [random_track(rng, rng.randrange(400, 1500), scannable=scannable, name=b"all")]
    else:
        bodies = [b"\x00" + meta(0x51, b"\x07\xa1\x20") + b"\x00" + meta(0x58, b"\x04\x02\x18\x08")
                  + random_track(rng, rng.randrange(5, 40), drums=False, scannable=scannable)]
        for k in range(rng.randrange(1, 4)):
            bodies.append(random_track(rng, rng.randrange(400 if k == 0 else 30, 1200),
                                       drums=k == 0 or rng.random() < 0.5,
                                       scannable=scannable, name=f"track {k}".encode()))
    data = b"MThd" + struct.pack(">IHHH", 6, fmt, len(bodies), division)
    return data + b"".join(b"MTrk" + struct.pack(">I", len(b)) + b for b in bodies)


# ---------------------------------------------------------------- both ways

def track_fields(tr) -> dict:
    """Everything a decoded track holds, exactly (the tables with their dtypes, the lists by repr)."""
    out = {"index": tr.index, "name": tr.name, "end_tick": tr.end_tick,
           **{name: (t.dtype, t.shape, t.tolist()) for name, t in (("notes", tr.notes), ("cc4", tr.cc4),
                                                                  ("bank", tr.bank))},
           "tempos": repr(tr.tempos), "meters": repr(tr.meters), "drum_parts": repr(tr.drum_parts),
           "resets": repr(tr.resets)}
    assert set(out) == {f.name for f in fields(tr)}, "a _Track field the comparison does not cover"
    return out


def decode_both(data: bytes, pos: int, end: int, index: int = 0):
    """(scanner's track or None, its log), (the decoder's track, its log) for data[pos:end]."""
    fast_log, slow_log = midi._Log(), midi._Log()
    fast = midi._scan_track(data, pos, end, index, fast_log)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(midi, "SCAN_MIN_BYTES", NEVER)
        slow = midi._parse_track(data, pos, end, index, False, "x.mid", slow_log)
    return (fast, list(fast_log)), (slow, list(slow_log))


def outcome(fn, *args, **kw):
    """What a call gives: ("ok", result, warnings) or ("error", message, warnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = ("ok", fn(*args, **kw))
        except MidiError as e:
            result = ("error", str(e))
    return (*result, [str(w.message) for w in caught])


def parse_both(path: Path):
    """_parse_file's outcome with the scanner, and with every track decoded event by event."""
    def parsed(limit):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(midi, "SCAN_MIN_BYTES", limit)
            log = midi._Log()
            kind, value, _ = outcome(midi._parse_file, str(path), log)
            if kind == "ok":
                fmt, division, tracks = value
                value = (fmt, division, [track_fields(t) for t in tracks])
            return kind, value, list(log)
    return parsed(SCAN_MIN_BYTES), parsed(NEVER)


def read_both(path: Path, **kw):
    """read_midi's outcome with the scanner, and with every track decoded event by event."""
    with pytest.MonkeyPatch.context() as mp:
        fast = outcome(read_midi, path, NOTE_MAP, **kw)
        mp.setattr(midi, "SCAN_MIN_BYTES", NEVER)
        slow = outcome(read_midi, path, NOTE_MAP, **kw)
    return fast, slow


def assert_same_read(fast, slow):
    assert fast[0] == slow[0] and fast[2] == slow[2], (fast, slow)   # same kind, same warnings
    if fast[0] == "error":
        assert fast[1] == slow[1]
        return
    a, b = fast[1], slow[1]
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


def count_scanned(monkeypatch) -> list:
    """Record the scanner's answers (True: it decoded the track) while a test runs."""
    answers = []
    scan = midi._scan_track

    def counted(*args):
        tr = scan(*args)
        answers.append(tr is not None)
        return tr

    monkeypatch.setattr(midi, "_scan_track", counted)
    return answers


# ---------------------------------------------------------------- random tracks and files

@pytest.mark.parametrize("seed", range(60))
def test_scanner_decodes_random_tracks_as_the_decoder_does(seed):
    rng = random.Random(seed)
    body = random_track(rng, rng.randrange(350, 3000), name=b"drums" if seed % 2 else None)
    assert len(body) >= SCAN_MIN_BYTES
    data = b"\x00" * 22 + body          # the body at a file offset, as in a file (offsets in warnings)
    (fast, fast_log), (slow, slow_log) = decode_both(data, 22, len(data), index=seed % 5)
    assert fast is not None, "the scanner gave up on a track it handles"
    assert track_fields(fast) == track_fields(slow)
    assert fast_log == slow_log
    assert len(slow.notes) > 0


@pytest.mark.parametrize("seed", range(30))
def test_scanner_leaves_one_data_byte_running_status_to_the_decoder(seed):
    rng = random.Random(1000 + seed)
    body = random_track(rng, rng.randrange(350, 2000), scannable=False)
    (fast, fast_log), (slow, slow_log) = decode_both(body, 0, len(body))
    if fast is not None:
        assert track_fields(fast) == track_fields(slow) and fast_log == slow_log
    path_tracks = midi._parse_track(body, 0, len(body), 0, False, "x.mid", midi._Log())
    assert track_fields(path_tracks) == track_fields(slow)


@pytest.mark.parametrize("seed", range(40))
@pytest.mark.parametrize("scannable", [True, False])
def test_read_midi_is_the_same_with_and_without_the_scanner(tmp_path, monkeypatch, seed, scannable):
    rng = random.Random(seed * 7 + scannable)
    path = tmp_path / "random.mid"
    path.write_bytes(random_smf(rng, scannable=scannable))
    scanned = count_scanned(monkeypatch)
    assert parse_both(path)[0] == parse_both(path)[1]
    fast, slow = read_both(path)
    assert_same_read(fast, slow)
    fast, slow = read_both(path, drum_channel=1, td11_overrides={})
    assert_same_read(fast, slow)
    if scannable:
        assert scanned and all(scanned), "the scanner gave up on a file it handles"


@pytest.mark.parametrize("seed", range(60))
def test_damaged_files_fail_or_read_the_same_with_and_without_the_scanner(tmp_path, seed):
    """Flipped, dropped and inserted bytes and cut files: every error and warning is the decoder's."""
    rng = random.Random(5000 + seed)
    data = bytearray(random_smf(rng))
    for _ in range(rng.randrange(1, 4)):
        at = rng.randrange(22, len(data))
        damage = rng.choice(["flip", "status", "drop", "insert", "cut"])
        if damage == "flip":
            data[at] = rng.randrange(256)
        elif damage == "status":
            data[at] = rng.choice([0x80, 0x9A, 0xC3, 0xF1, 0xF2, 0xF4, 0xF5, 0xF8, 0xFC, 0xFE, 0xFF, 0xF0,
                                   0xF7, 0x8F])
        elif damage == "drop":
            del data[at]
        elif damage == "insert":
            data[at:at] = bytes([rng.randrange(256)])
        else:
            del data[at:]
            break
    path = tmp_path / "damaged.mid"
    path.write_bytes(bytes(data))
    fast, slow = parse_both(path)
    assert fast == slow
    assert_same_read(*read_both(path))


@pytest.mark.parametrize("body, why", [
    (b"\x00\xC9\x10\x00\x20" * 300, "running status after a program change"),
    (b"\x00\xD9\x10\x00\x20" * 300, "running status after channel pressure"),
    (b"\x00\x99\x24\x40" * 300 + b"\x81\x80\x80\x80\x00\x99\x24\x40", "a delta time of 5 bytes"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\xF4", "an illegal status byte"),
    (b"\x00\x24\x40" + b"\x00\x99\x24\x40" * 300, "a data byte with no running status"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\x99\x24\x99", "a status byte inside a channel message"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\x99\xF8\x24\x40", "a real-time byte among a message's data bytes"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\x24\xFE\x40", "a real-time byte among running status data bytes"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\xF2\x10\x99", "a status byte inside a system common message"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\xF5", "an undefined system common status"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\x99\x24", "an event cut off by the end of the chunk"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\xFF\x01\x10abc", "a meta event running past the chunk"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\xFF\x01\x81\x80\x80\x80\x00", "a meta length of 5 bytes"),
    (b"\x00\x99\x24\x40" * 300 + b"\x00\xFF\x01\x80\x80\x80\x80\x03abc" + EOT, "a short length in 5 bytes"),
    (b"\x00\x99\x24\x40" * 300 + b"\x80\x80\x80\x80\x00\xFF\x01\x00" + EOT, "a 5-byte delta before a meta"),
    (b"\x00\x99\x24\x40" * 300 + b"\x80\x80\x80\x80\x00\xF0\x01\xF7" + EOT, "a 5-byte delta before a sysex"),
])
def test_scanner_gives_up_on_the_unusual(body, why):
    assert len(body) >= SCAN_MIN_BYTES
    assert midi._scan_track(body, 0, len(body), 0, midi._Log()) is None, why
    slow = outcome(midi._parse_track, body, 0, len(body), 0, False, "x.mid", midi._Log())
    default = outcome(midi._parse_track, body, 0, len(body), 0, False, "x.mid", midi._Log())
    assert default[0] == slow[0]
    if slow[0] == "ok":
        assert track_fields(default[1]) == track_fields(slow[1])
    else:
        assert default[1] == slow[1]


def test_tracks_from_scan_min_bytes_on_go_to_the_scanner(monkeypatch):
    scanned = []
    monkeypatch.setattr(midi, "_scan_track", lambda data, pos, end, *rest: scanned.append(end - pos))
    for size in (SCAN_MIN_BYTES - 4, SCAN_MIN_BYTES, SCAN_MIN_BYTES + 4):
        body = b"\x00\x99\x24\x40" * (size // 4)
        tr = midi._parse_track(body, 0, len(body), 0, False, "x.mid", midi._Log())
        assert len(tr.notes) == size // 4          # (the scanner gave up: the decoder's)
    assert scanned == [SCAN_MIN_BYTES, SCAN_MIN_BYTES + 4]
    track = midi._Track(0)
    monkeypatch.setattr(midi, "_scan_track", lambda *args: track)
    assert midi._parse_track(body, 0, len(body), 0, False, "x.mid", midi._Log()) is track


def test_scanner_keeps_running_status_across_meta_and_sysex():
    body = (b"\x00\x99\x24\x40" + b"\x00\xFF\x01\x02hi" + b"\x10\x26\x50" + b"\x00\xF0\x03\x7E\x00\xF7"
            + b"\x10\x2A\x60" + b"\x00\xF7\x02\x90\x01" + b"\x10\x24\x00") * 100
    (fast, _), (slow, _) = decode_both(body, 0, len(body))
    assert fast is not None and track_fields(fast) == track_fields(slow)
    assert fast.notes[:3, 4].tolist() == [0x24, 0x26, 0x2A] and len(fast.notes) == 300   # vel 0: off


def test_scanner_skips_system_messages_and_keeps_running_status():
    # 99 24 40 | 10 FC | 00 26 50 (running) | 00 F2 01 02 | 10 2A 60 (running) | 00 F8 x3 | 00 F6
    body = (b"\x00\x99\x24\x40" + b"\x10\xFC" + b"\x00\x26\x50" + b"\x00\xF2\x01\x02" + b"\x10\x2A\x60"
            + b"\x00\xF8" * 3 + b"\x00\xF6") * 100
    data = b"\x00" * 30 + body
    (fast, fast_log), (slow, slow_log) = decode_both(data, 30, len(data), index=2)
    assert fast is not None and track_fields(fast) == track_fields(slow) and fast_log == slow_log
    assert fast.notes[:3, 4].tolist() == [0x24, 0x26, 0x2A] and len(fast.notes) == 300
    assert fast.notes[:3, 0].tolist() == [0, 16, 32] and fast.end_tick == 100 * 32
    assert fast_log == ["track 2: skipped 600 system real-time and common messages, which belong on a MIDI "
                        "cable, not in a file (running status kept): 0xFC (stop) at byte 35, 0xF2 (song "
                        "position) at byte 40, 0xF8 (timing clock) at byte 47 and 597 more"]


def test_scanner_reads_four_byte_delta_times():
    body = b"\x00\x99\x24\x40" * 300 + b"\x81\x80\x80\x00\x99\x26\x40" + b"\xFF\xFF\xFF\x7F\x26\x41"
    (fast, _), (slow, _) = decode_both(body, 0, len(body))
    assert fast is not None and track_fields(fast) == track_fields(slow)
    assert fast.notes[-2:, 0].tolist() == [1 << 21, (1 << 21) + (1 << 28) - 1]


# ---------------------------------------------------------------- real files

@pytest.mark.parametrize("path", REAL_FILES, ids=lambda p: p.name)
def test_real_file_reads_the_same_with_and_without_the_scanner(path):
    fast, slow = parse_both(path)
    assert fast == slow
    assert_same_read(*read_both(path))


def test_scanner_decodes_the_long_real_tracks(monkeypatch):
    """Not a vacuous comparison: the scanner itself decodes long tracks of the real files."""
    scanned = count_scanned(monkeypatch)
    for path in REAL_FILES:
        outcome(midi._parse_file, str(path), midi._Log())
    if not scanned:
        pytest.skip("no track of the real files is as long as SCAN_MIN_BYTES")
    assert sum(scanned) >= 0.5 * len(scanned), f"the scanner decoded {sum(scanned)} of {len(scanned)}"
