"""Read a Standard MIDI File into drum events, in seconds.

Chunks are split here (unknown chunk types are skipped, as the SMF specification says); track events
are decoded one by one (meta events with mido's helper), so every problem can name its byte offset.
Tracks of ``SCAN_MIN_BYTES`` or more are first decoded vectorised (``_scan_track``), which leaves
anything unusual, every error included, to the event-by-event decoder: the results, warnings and
errors are the same either way (tests/animation/test_midi_scan.py).
Ticks become seconds once, here, through the merged tempo map (or directly for SMPTE division);
nothing downstream sees ticks. Channels are reported 1-based, times in seconds, velocities in 0..1.

Leniency: a track chunk whose declared length runs past the end of the file is read up to the cut
(a RuntimeWarning says so and a half-written last event is dropped); a header format other than 0, 1
and 2 is read as format 1 (a warning); system common and real-time messages (which belong on a cable,
not in a file) are skipped, real-time bytes also among a message's data bytes (one warning per track,
with the first offsets). Everything else that is malformed (no MThd, a cut header, an undefined status
byte, a data byte with no running status, a bad SMPTE frame rate) raises MidiError with one line naming
the file. Running status survives meta, sysex and system events, as in most players.

Drum parts: channel 10, the channels a GS drum-part or XG part-mode SysEx makes drum parts, XG drum
voices (bank select MSB 127) and GM2 rhythm channels (MSB 120); or the channels asked for, merged into one
part.
"""

from __future__ import annotations

import re
import struct
import tomllib
import warnings
from bisect import bisect_right
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from numbers import Integral
from pathlib import Path
from types import MappingProxyType

import numpy as np
from mido.midifiles.meta import build_meta_message

from ..errors import KitError, MidiError
from ..resources import data_dir
from .events import DrumEvent

DEFAULT_TEMPO_US = 500_000                       # 120 bpm
SMPTE_FPS = {-24: 24.0, -25: 25.0, -29: 30000 / 1001, -30: 30.0}
TD11_ONLY_NOTES = frozenset({22, 26})            # hi-hat edge notes only the Roland TD-11 sends
GM_DRUM_CHANNEL = 9                              # 0-based (channel 10)
SCAN_MIN_BYTES = 1024                            # tracks this long are decoded vectorised (_scan_track)
MAX_DURATION_S = 24 * 3600.0                     # longer means corrupt delta times
_TYPE_RE = re.compile(r"[A-Z][A-Z0-9_]*")
# System messages that belong on a MIDI cable, not in a file, and that players skip: status -> number of
# data bytes. System common F1 F2 F3 F6, and every system real-time byte F8..FE (which may also come
# between the data bytes of a channel message). F4 and F5 are undefined: their length is unknown.
SYSTEM_SKIPPED = {0xF1: 1, 0xF2: 2, 0xF3: 1, 0xF6: 0, **dict.fromkeys(range(0xF8, 0xFF), 0)}
SYSTEM_NAMES = {0xF1: "MTC quarter frame", 0xF2: "song position", 0xF3: "song select", 0xF6: "tune request",
                0xF8: "timing clock", 0xF9: "undefined", 0xFA: "start", 0xFB: "continue", 0xFC: "stop",
                0xFD: "undefined", 0xFE: "active sensing"}
REAL_TIME = 0xF8                                 # F8..FE: system real-time (FF in a file is a meta event)
# status and data bytes of an event by the byte after its delta time (0: meta, sysex or illegal): running
# status (two data bytes), channel messages (C0-DF: one data byte), the system messages skipped
_EVENT_BYTES = np.array([2] * 0x80 + [3] * 0x40 + [2] * 0x20 + [3] * 0x10
                        + [1 + SYSTEM_SKIPPED[b] if b in SYSTEM_SKIPPED else 0 for b in range(0xF0, 0x100)],
                        dtype=np.uint8)
_SKIPPED = np.isin(np.arange(256), list(SYSTEM_SKIPPED))


@dataclass(frozen=True)
class NoteMap(Mapping):
    """Note number -> event type. Behaves as the ``gm`` table; ``td11`` holds the TD-11 overrides."""

    gm: Mapping[int, str]
    td11: Mapping[int, str]
    path: str = ""

    def __getitem__(self, note: int) -> str:
        return self.gm[note]

    def __iter__(self):
        return iter(self.gm)

    def __len__(self) -> int:
        return len(self.gm)


def load_note_map(path: str | Path | None = None) -> NoteMap:
    """Read and validate a note-map TOML: tables ``[gm]`` (required) and ``[td11]`` (optional); None: the
    shipped General MIDI map (``kits/notemap-gm.toml``)."""
    path = Path(path) if path is not None else data_dir("kits") / "notemap-gm.toml"
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise KitError(f"cannot read note map: {e.strerror or e}", path=path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise KitError(f"invalid TOML: {e}", path=path) from None
    for key in raw:
        if key not in ("gm", "td11", "description"):
            raise KitError("unknown key (allowed: gm, td11, description)", path=path, field=key)
    if "gm" not in raw:
        raise KitError("missing table [gm]", path=path, field="gm")
    gm, td11 = (_note_table(raw.get(name, {}), path, name) for name in ("gm", "td11"))
    return NoteMap(gm, td11, str(path))


def _note_table(table, path: Path, name: str) -> Mapping[int, str]:
    if not isinstance(table, dict):
        raise KitError(f"must be a table of note = \"TYPE\", got {table!r}", path=path, field=name)
    out = {}
    for key, value in table.items():
        where = f"{name}.{key}"
        if not (key.isascii() and key.isdigit() and 0 <= int(key) <= 127):
            raise KitError(f"note must be an integer 0..127, got {key!r}", path=path, field=where)
        if not (isinstance(value, str) and _TYPE_RE.fullmatch(value)):
            raise KitError(f"event type must be an upper-case name like \"SNARE\", got {value!r}",
                           path=path, field=where)
        out[int(key)] = value
    return MappingProxyType(out)


@dataclass(frozen=True)
class MidiRead:
    """What a MIDI file holds for the drummer. All times are seconds from the start of the song."""

    path: str
    events: tuple[DrumEvent, ...]                         # sorted by (time_s, note); doubles removed
    duration_s: float                                     # end of the chosen part (last event / end of track)
    tempo_changes: tuple[tuple[float, float], ...]        # (time_s, bpm); first at 0.0
    time_signatures: tuple[tuple[float, int, int], ...]   # (time_s, numerator, denominator); first at 0.0
    beats: np.ndarray                                     # (B,) float64 s (x/8 compound: dotted quarters)
    downbeats: np.ndarray                                 # (D,) float64 s, every bar start
    meter_known: bool                                     # the file had a tempo or time-signature event
    hihat_pedal: np.ndarray                               # (K, 2) float64: time_s, openness 0..1 (CC4)
    unmapped: dict[int, int]                              # note -> count of note-ons not in the map
    doubles_removed: int
    drum_channel: int                                     # 1-based: the one most notes came from
    drum_channels: tuple[int, ...]                        # 1-based: those asked for, or the notes came from
    track: str                                            # which track(s) the events came from
    note_map_name: str                                    # "gm" or "td11"
    warnings: tuple[str, ...]


@dataclass
class _Track:
    """One MTrk, decoded. Each event carries ``key`` = (tick, track, position) for a stable merge; the
    note and CC4 tables hold the key as their first three columns (int64, in key order)."""

    index: int
    name: str = ""
    end_tick: int = 0
    notes: np.ndarray = field(default_factory=lambda: _rows([], 6))  # (N, 6) key, channel0, note, velocity>0
    cc4: np.ndarray = field(default_factory=lambda: _rows([], 5))    # (N, 5) key, channel0, value
    bank: np.ndarray = field(default_factory=lambda: _rows([], 5))   # (N, 5) key, channel0, bank select MSB
    tempos: list = field(default_factory=list)    # (key, microseconds per quarter)
    meters: list = field(default_factory=list)    # (key, numerator, denominator)
    drum_parts: list = field(default_factory=list)  # (key, channel0, is_drum): GS / XG part mode SysEx
    resets: list = field(default_factory=list)      # (key, "gs" | "gm" | "xg"): GS reset, GM / XG System On


class _Log(list):
    """One-line warnings, each kept once."""

    def __call__(self, text: str):
        if text not in self:
            self.append(text)


def read_midi(path, note_map: Mapping[int, str], *, td11_overrides: Mapping[int, str] | None = None,
              drum_channel: int | str | tuple[int, ...] | None = None, track: str | int | None = None,
              sequence: int | None = None) -> MidiRead:
    """Read the drum part of ``path``.

    note_map       : note -> event type (a NoteMap also supplies the TD-11 overrides)
    td11_overrides : used instead of the GM entries when the part plays note 22 or 26
                     (None: ``note_map.td11`` if present; {} disables the detection)
    drum_channel   : 1-based channel(s) to read as drums, merged into one part (an int, several, or a text
                     like "10,11"), ignoring channel 10 and the GS / XG drum parts
    track          : read notes only from this track (0-based index or case-insensitive name)
    sequence       : SMF type 2 only: 0-based sequence (default: the first that has drum notes)
    """
    path, log = str(path), _Log()
    try:
        drum_channel = drum_channels(drum_channel, path)
        if td11_overrides is None:
            td11_overrides = getattr(note_map, "td11", None) or {}
        fmt, division, tracks = _parse_file(path, log)
        picked = _select_tracks(tracks, track, path)
        if fmt != 2:
            if sequence not in (None, 0):
                log(f"sequence={sequence} ignored: only SMF type 2 files have sequences")
            parts = [(tracks, picked, "track")]
        elif sequence is not None:
            if not 0 <= sequence < len(tracks):
                raise MidiError(f"must be in 0..{len(tracks) - 1}, got {sequence}", path=path,
                                field="sequence")
            parts = [([tracks[sequence]], [tracks[sequence]], "sequence")]
        else:
            parts = [([t], [t], "sequence") for t in picked]
        for context, chosen, label in parts:
            read = _read_part(path, context, chosen, division, note_map, td11_overrides, drum_channel,
                              label, log)
            if read.events:
                break
        if not read.events:
            raise _nothing_to_play(path, read, [t for p in parts for t in p[1]], drum_channel, fmt)
        if fmt == 2:
            log(f"SMF type 2 (independent sequences): read sequence {chosen[0].index} of {len(tracks)}")
        return MidiRead(**{**read.__dict__, "warnings": tuple(log)})
    finally:
        for text in log:
            warnings.warn(f"{path}: {text}", RuntimeWarning, stacklevel=2)


def drum_channels(value, path: str | None = None) -> tuple[int, ...] | None:
    """The 1-based drum channels asked for: None (channel 10 and the GS / XG drum parts), a channel, several,
    or a text of them separated by commas ("10,11") → sorted, each once; MidiError for anything else."""
    if value is None:
        return None
    if isinstance(value, str):
        channels = [int(c) if re.fullmatch(r"\s*[0-9]{1,2}\s*", c) else None for c in value.split(",")]
    elif isinstance(value, Integral):
        channels = [value]
    else:
        try:
            channels = list(value)
        except TypeError:
            channels = [None]
    if not channels or not all(isinstance(c, Integral) and not isinstance(c, bool) and 1 <= c <= 16
                               for c in channels):
        raise MidiError(f"must be in 1..16, got {value!r} (several: separated by commas, e.g. 10,11)",
                        path=path, field="drum_channel")
    return tuple(sorted({int(c) for c in channels}))


# ---------------------------------------------------------------- chunks and events

def _parse_file(path: str, log) -> tuple[int, int, list[_Track]]:
    """Split MThd / MTrk chunks (skipping unknown ones); returns (format, division, tracks)."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise MidiError(f"cannot read MIDI file: {e.strerror or e}", path=path) from None
    if not data:
        raise MidiError("empty file (0 bytes); expected a Standard MIDI File starting with 'MThd'", path=path)
    if data[:4] != b"MThd":
        raise MidiError(f"not a Standard MIDI File: no 'MThd' header at byte 0 (starts with {data[:8]!r})",
                        path=path)
    if len(data) < 14:
        raise MidiError(f"MThd header cut off: the file has {len(data)} bytes, the header needs 14",
                        path=path)
    hlen = int.from_bytes(data[4:8], "big")
    fmt, ntracks, division = struct.unpack(">HHH", data[8:14])
    if hlen < 6:
        raise MidiError(f"bad MThd header length {hlen} at byte 4 (allowed >= 6)", path=path)
    if fmt > 2:
        log(f"unknown SMF format {fmt} in the MThd header (byte 8; known: 0, 1, 2): read as format 1 "
            "(tracks played together)")
        fmt = 1
    if division & 0x8000:
        fps, tpf = (division >> 8) - 256, division & 0xFF
        if fps not in SMPTE_FPS or tpf == 0:
            raise MidiError(f"bad SMPTE time division 0x{division:04X} at byte 12: {fps} frames per second, "
                            f"{tpf} ticks per frame (allowed -24, -25, -29, -30 and 1..255)", path=path)
    elif division == 0:
        raise MidiError("time division is 0 ticks per quarter note at byte 12 (allowed 1..32767)", path=path)
    tracks, pos = [], 8 + hlen
    while pos < len(data):
        cid, clen = data[pos:pos + 4], int.from_bytes(data[pos + 4:pos + 8], "big")
        if len(data) - pos < 8 or not all(0x20 <= c < 0x7F for c in cid):
            log(f"ignored {len(data) - pos} trailing bytes at byte {pos} (not a chunk)")
            break
        body = pos + 8
        if cid == b"MTrk":
            cut = body + clen > len(data)
            if cut:
                log(f"track {len(tracks)} at byte {pos} declares {clen} bytes but the file ends after "
                    f"{len(data) - body}: file truncated, read up to the cut")
            tracks.append(_parse_track(data, body, min(body + clen, len(data)), len(tracks), cut, path, log))
        else:
            log(f"skipped unknown chunk {cid.decode()!r} ({clen} bytes) at byte {pos}")
        pos = body + clen
    if not tracks:
        raise MidiError(f"no MTrk chunk found (the header promises {ntracks} tracks)", path=path)
    if len(tracks) != ntracks:
        log(f"the header promises {ntracks} tracks, the file has {len(tracks)}")
    return fmt, division, tracks


def _rows(rows: list, width: int) -> np.ndarray:
    """A (N, width) int64 table from a list of N tuples."""
    return np.array(rows, dtype=np.int64).reshape(-1, width)


def _parse_track(data: bytes, pos: int, end: int, index: int, cut: bool, path: str, log) -> _Track:
    """Decode one MTrk body data[pos:end] (offsets in errors are file offsets).

    Long tracks are first tried with :func:`_scan_track` (vectorised); whatever it does not take (anything
    unusual, every error included) is decoded here event by event, which is the reference behaviour.
    System common and real-time messages (SYSTEM_SKIPPED) are skipped, running status kept across them.
    """
    if end - pos >= SCAN_MIN_BYTES:
        tr = _scan_track(data, pos, end, index, log)
        if tr is not None:
            return tr
    tr, tick, status, n = _Track(index), 0, None, 0
    notes, cc4, bank, skipped = [], [], [], []
    body, base = data[pos:end], pos      # indexing past the chunk raises IndexError
    size, at = len(body), 0
    while at < size:
        start, n = at, n + 1
        try:
            delta = body[at]
            if delta < 0x80:
                at += 1
            else:
                delta, at = _varlen(body, at, base, index, path)
            byte = body[at]
            tick += delta
            if byte < 0xF0:
                if byte >= 0x80:
                    status, at = byte, at + 1
                elif status is None:
                    raise MidiError(f"data byte 0x{byte:02X} at byte {base + at} with no running status "
                                    f"(track {index})", path=path)
                kind = status & 0xF0
                if kind == 0xC0 or kind == 0xD0:
                    d0, d1, at = body[at], 0, at + 1
                else:
                    d0, d1, at = body[at], body[at + 1], at + 2
                if d0 >= 0x80 or d1 >= 0x80:   # real-time bytes among the data bytes are skipped
                    count = 1 if kind == 0xC0 or kind == 0xD0 else 2
                    d0, d1, at = _past_real_time(body, at - count, count, skipped, base, start, index, path)
                # decoded by hand: mido's Message objects cost 8 µs each here
                if kind == 0x90 and d1 > 0:
                    notes.append((tick, index, n, status & 0x0F, d0, d1))
                elif kind == 0xB0 and (d0 == 4 or d0 == 0):     # hi-hat pedal, bank select MSB
                    (cc4 if d0 else bank).append((tick, index, n, status & 0x0F, d1))
            elif byte == 0xFF or byte == 0xF0 or byte == 0xF7:
                kind, payload, at = _special_payload(body, at, byte, base, index, path)
                if byte != 0xFF:
                    _sysex(tr, (tick, index, n), byte, payload)
                elif kind == 0x2F:
                    break
                elif kind in (0x03, 0x51, 0x58):
                    _meta(tr, (tick, index, n), kind, payload, base + start, log)
            else:
                at = _system_message(body, at, byte, skipped, base, index, path)
        except IndexError:
            if not cut:
                raise MidiError(f"event at byte {base + start} runs past the end of track {index}'s chunk "
                                f"(bad track length)", path=path) from None
            log(f"track {index}: dropped the event cut off at byte {base + start}")
            break
    _note_skipped(log, index, skipped)
    tr.end_tick, tr.notes, tr.cc4, tr.bank = tick, _rows(notes, 6), _rows(cc4, 5), _rows(bank, 5)
    return tr


def _special_payload(body: bytes, at: int, byte: int, base: int, index: int, path: str):
    """The meta (FF) or sysex (F0, F7) event whose status is at body[at] → (meta type or None, payload,
    offset after it); IndexError where it runs past the body."""
    kind = None
    if byte == 0xFF:
        kind, at = body[at + 1], at + 2
    else:
        at += 1
    length = body[at]
    if length < 0x80:
        at += 1
    else:
        length, at = _varlen(body, at, base, index, path)
    if at + length > len(body):
        raise IndexError
    return kind, body[at:at + length], at + length


def _system_message(body: bytes, at: int, byte: int, skipped: list, base: int, index: int, path: str) -> int:
    """Skip the system common or real-time message whose status is at body[at] (noted in ``skipped`` as
    (status, file offset)) → the offset after it. MidiError for an undefined status (F4, F5)."""
    count = SYSTEM_SKIPPED.get(byte)
    if count is None:
        raise MidiError(f"illegal status byte 0x{byte:02X} at byte {base + at} (track {index}): an "
                        "undefined system message, of unknown length", path=path)
    if at + 1 + count > len(body):
        raise IndexError
    if any(b >= 0x80 for b in body[at + 1:at + 1 + count]):
        raise MidiError(f"status byte inside a system message at byte {base + at} (track {index})", path=path)
    skipped.append((byte, base + at))
    return at + 1 + count


def _past_real_time(body: bytes, at: int, count: int, skipped: list, base: int, start: int, index: int,
                    path: str) -> tuple[int, int, int]:
    """The ``count`` data bytes of the channel message whose data begin at body[at], past the system
    real-time bytes among them (noted in ``skipped``) → (d0, d1 or 0, offset after the message).
    MidiError for any other status byte there."""
    data = []
    while len(data) < count:
        byte = body[at]
        if byte < 0x80:
            data.append(byte)
        elif REAL_TIME <= byte < 0xFF:
            skipped.append((byte, base + at))
        else:
            raise MidiError(f"status byte inside a channel message at byte {base + start} (track {index})",
                            path=path)
        at += 1
    return data[0], data[1] if count == 2 else 0, at


def _note_skipped(log, index: int, skipped: list[tuple[int, int]]) -> None:
    """One warning for the system messages skipped in track ``index``: (status, file offset) each."""
    if not skipped:
        return
    real = all(b >= REAL_TIME for b, _ in skipped)
    what = "system real-time" if real else "system common" if all(
        b < REAL_TIME for b, _ in skipped) else "system real-time and common"
    listed = ", ".join(f"0x{b:02X} ({SYSTEM_NAMES[b]}) at byte {at}" for b, at in skipped[:3])
    more = f" and {len(skipped) - 3} more" if len(skipped) > 3 else ""
    log(f"track {index}: skipped {len(skipped)} {what} message{'s' if len(skipped) > 1 else ''}, which "
        f"belong on a MIDI cable, not in a file (running status kept): {listed}{more}")


def _scan_track(data: bytes, pos: int, end: int, index: int, log) -> _Track | None:
    """Decode one MTrk body data[pos:end] as :func:`_parse_track` does, vectorised; None if the track has
    anything this does not handle: an error or a cut-off event anywhere, running status after a
    program change or channel pressure (one data byte), a real-time byte among a message's data bytes,
    or a number longer than 4 bytes.

    The one sequential part is finding where each event starts (:func:`_event_starts`); the channel
    messages are then decoded all at once (:func:`_channel_messages`), the meta and sysex events one
    by one, and the system messages skipped (:func:`_system_messages`).
    """
    body = data[pos:end]
    starts = _event_starts(body)
    if starts is None:
        return None
    u, dlen, first, ev_at, special = starts
    decoded = _channel_messages(u, dlen, first, ev_at)
    skipped = _system_messages(u, dlen, first, ev_at)
    if decoded is None or skipped is None:
        return None
    tick, status, d0, d1, channel = decoded
    n = len(ev_at)
    kind = status & 0xF0
    number = np.arange(1, n + 1)

    def table(rows: np.ndarray, *columns: np.ndarray) -> np.ndarray:
        """(N, 4 + len(columns)) int64: key (tick, track, position), channel0 and the columns, of ``rows``."""
        return np.stack([tick[rows], np.full(len(rows), index), number[rows], status[rows] & 0x0F,
                         *(c[rows] for c in columns)], axis=1, dtype=np.int64)

    is_note = np.flatnonzero(channel & (kind == 0x90) & (d1 > 0))
    is_cc4 = np.flatnonzero(channel & (kind == 0xB0) & (d0 == 4))
    is_bank = np.flatnonzero(channel & (kind == 0xB0) & (d0 == 0))
    tr = _Track(index, end_tick=int(tick[-1]) if n else 0, notes=table(is_note, d0, d1),
                cc4=table(is_cc4, d1), bank=table(is_bank, d1))
    if special:
        where = np.searchsorted(ev_at, [ev[0] for ev in special]).tolist()
        for k, (start, status_byte, meta_type, payload) in zip(where, special):
            key = (int(tick[k]), index, k + 1)
            if status_byte != 0xFF:
                _sysex(tr, key, status_byte, payload)
            elif meta_type in (0x03, 0x51, 0x58):
                _meta(tr, key, meta_type, payload, pos + start, log)
    _note_skipped(log, index, [(b, pos + at) for b, at in skipped])
    return tr


def _system_messages(u: np.ndarray, dlen: np.ndarray, first: np.ndarray, ev_at: np.ndarray):
    """The system common and real-time messages among the events at ``ev_at`` (see :func:`_event_starts`),
    which the track skips: [(status, offset in the body)], or None if one has a status byte among its
    data bytes."""
    byte = first[ev_at]
    at = np.flatnonzero(_SKIPPED[byte])
    if not len(at):
        return []
    status_at = ev_at[at] + dlen[ev_at[at]]
    count = _EVENT_BYTES[byte[at]] - 1                     # data bytes (system common only)
    for k in (1, 2):
        if (u[status_at[count >= k] + k] >= 0x80).any():
            return None
    return list(zip(byte[at].tolist(), status_at.tolist()))


def _event_starts(body: bytes):
    """Where every event of an MTrk body starts, or None if one is out of the ordinary (see
    :func:`_scan_track`). The length that an event starting at a byte would have is worked out for
    all bytes at once (0 for meta and sysex events, whose lengths are read one by one in
    :func:`_special_event`), then a short loop hops from event to event.

    Returns (u, dlen, first, ev_at, special):
    u       : (size + 8,) uint8, the body and 8 zeros (events that read past the end overrun into them)
    dlen    : (size,) uint8, the length of the delta time that would start at each byte (1 … 4)
    first   : (size,) uint8, the byte after that delta time (a status or the first data byte)
    ev_at   : (n,) int, each event's first byte, in order
    special : the meta and sysex events, (start, status byte, meta type or None, payload), in order
    """
    size = len(body)
    u = np.frombuffer(body + bytes(8), dtype=np.uint8)    # zeros past the end: such events overrun
    hi = u >= 0x80
    h0 = hi[:size]                                         # delta-time bytes 1, 2, 3 continue
    h1 = h0 & hi[1:size + 1]
    h2 = h1 & hi[2:size + 2]
    dlen = h0.view(np.uint8) + h1.view(np.uint8) + h2.view(np.uint8) + np.uint8(1)
    first = u[1:size + 1].copy()                           # the byte after the delta time
    longer = np.flatnonzero(h0)
    first[longer] = u[longer + dlen[longer]]
    per = _EVENT_BYTES[first]                              # status and data bytes (running status: data)
    length = dlen + per                                    # delta, status and data bytes
    length[per == 0] = 0                                   # meta, sysex or illegal: looked at one by one
    if h2.any():
        length[h2 & hi[3:size + 3]] = 0                    # a delta time longer than 4 bytes
    hop = length.tobytes() + bytes(8)                      # zeros past the end stop the hops

    starts = bytearray(size)                               # 1 at every event's first byte
    special = []                                           # (start, status byte, meta type, payload)
    at = 0
    while True:
        while step := hop[at]:
            starts[at] = 1
            at += step
        if at >= size:
            break
        ev = _special_event(body, at)
        if ev is None:
            return None
        starts[at] = 1
        special.append(ev[:4])
        at = ev[4]
        if ev[1] == 0xFF and ev[2] == 0x2F:                # end of track
            break
    if at > size:                                          # the last event runs past the chunk
        return None
    return u, dlen, first, np.frombuffer(starts, dtype=np.bool_).nonzero()[0], special


def _channel_messages(u: np.ndarray, dlen: np.ndarray, first: np.ndarray, ev_at: np.ndarray):
    """The n events at ``ev_at`` (see :func:`_event_starts`) decoded all at once → (tick, status, d0, d1,
    channel), each (n,): the absolute tick (int64), the channel status in effect (running status
    included), the two data bytes (d1 = 0 for a one-byte message), and whether the event is a channel
    message (status and data bytes mean nothing where it is not). None for a data byte with no running
    status, running status after a one-data-byte message, or a status byte inside a channel message."""
    dl = dlen[ev_at]
    delta = u[ev_at].astype(np.int64) & 0x7F
    for k in (1, 2, 3):
        longer = np.flatnonzero(dl > k)
        if not len(longer):
            break
        delta[longer] = (delta[longer] << 7) | (u[ev_at[longer] + k] & 0x7F)
    tick = np.cumsum(delta)
    byte = first[ev_at]
    explicit = (byte >= 0x80) & (byte < 0xF0)
    running = byte < 0x80
    last = np.cumsum(explicit) - 1                         # running status survives meta and sysex
    if (running & (last < 0)).any():                       # a data byte with no running status
        return None
    status = byte[explicit][last] if len(last) and last[-1] >= 0 else byte   # (no status: no channel event)
    kind = status & 0xF0
    single = (kind == 0xC0) | (kind == 0xD0)
    if (running & single).any():
        return None
    at_data = ev_at + dl + explicit
    d0 = u[at_data]
    d1 = np.where(single, np.uint8(0), u[at_data + 1])
    channel = explicit | running
    if (channel & ((d0 | d1) >= 0x80)).any():             # a status byte inside a channel message
        return None
    return tick, status, d0, d1, channel


def _special_event(body: bytes, start: int):
    """The meta or sysex event at body[start] → (start, status byte, meta type or None, payload, end), or
    None for anything else or anything out of the ordinary (left to the event-by-event decoder)."""
    try:
        at = start
        while body[at] >= 0x80:                 # delta time
            at += 1
        at += 1
        if at - start > 4:
            return None
        byte = body[at]
        if byte == 0xFF:
            kind, at = body[at + 1], at + 2
        elif byte == 0xF0 or byte == 0xF7:
            kind, at = None, at + 1
        else:
            return None
        length, field_at = 0, at
        while body[at] >= 0x80:
            length, at = (length << 7) | (body[at] & 0x7F), at + 1
        length, at = (length << 7) | body[at], at + 1
        if at - field_at > 4 or at + length > len(body):
            return None
    except IndexError:
        return None
    return start, byte, kind, body[at:at + length], at + length


def _varlen(body: bytes, at: int, base: int, index: int, path: str) -> tuple[int, int]:
    """The variable-length number at body[at] → (value, offset after it); ``base``: body's file offset."""
    value = 0
    for i in range(4):
        byte = body[at + i]
        value = (value << 7) | (byte & 0x7F)
        if byte < 0x80:
            return value, at + i + 1
    raise MidiError(f"variable-length number longer than 4 bytes at byte {base + at} (track {index})",
                    path=path)


def _meta(tr: _Track, key, kind: int, body: bytes, at: int, log):
    try:
        msg = build_meta_message(kind, list(body))
    except (IndexError, ValueError):
        log(f"ignored malformed meta event 0x{kind:02X} at byte {at}")
        return
    if kind == 0x03 and not tr.name:
        tr.name = msg.name.strip()
    elif kind == 0x51 and len(body) == 3 and msg.tempo > 0:
        tr.tempos.append((key, msg.tempo))
    elif kind == 0x58 and len(body) >= 2 and msg.numerator > 0 and body[1] <= 6:
        tr.meters.append((key, msg.numerator, msg.denominator))
    elif kind != 0x03:
        log(f"ignored bad {'tempo' if kind == 0x51 else 'time signature'} {body.hex(' ')} at byte {at}")


def _sysex(tr: _Track, key, byte: int, body: bytes):
    """Drum parts and resets: Roland GS drum-part SysEx (41 dev 42 12 40 1x 15 mm), Yamaha XG part mode
    (43 1n 4C 08 pp 07 mm), GS reset, XG System On and GM (GM2) System On."""
    b = body[:-1] if body.endswith(b"\xF7") else body
    if byte != 0xF0:
        return
    if len(b) >= 8 and b[0] == 0x41 and b[2:5] == b"\x42\x12\x40":
        if b[5] & 0xF0 == 0x10 and b[6] == 0x15:
            x = b[5] & 0x0F                     # part 10, 1..9, 11..16 -> channel
            tr.drum_parts.append((key, 9 if x == 0 else (x - 1 if x <= 9 else x), b[7] != 0))
        elif b[5:8] == b"\x00\x7F\x00":
            tr.resets.append((key, "gs"))
    elif len(b) >= 7 and b[0] == 0x43 and b[1] & 0xF0 == 0x10 and b[2] == 0x4C:
        if b[3] == 0x08 and b[4] < 16 and b[5] == 0x07:
            tr.drum_parts.append((key, b[4], b[6] != 0))       # part pp listens to channel pp + 1
        elif b[3:7] == b"\x00\x00\x7E\x00":
            tr.resets.append((key, "xg"))
    elif b[:1] == b"\x7E" and b[2:3] == b"\x09" and b[3:4] in (b"\x01", b"\x03"):
        tr.resets.append((key, "gm"))


def _select_tracks(tracks: list[_Track], track, path: str) -> list[_Track]:
    if track is None:
        return tracks
    if isinstance(track, int) or str(track).isdigit():
        if 0 <= int(track) < len(tracks):
            return [tracks[int(track)]]
    else:
        hits = [t for t in tracks if t.name.casefold() == str(track).strip().casefold()]
        if hits:
            return hits
    names = ", ".join(f"{t.index} {t.name!r}" if t.name else str(t.index) for t in tracks)
    raise MidiError(f"no track {track!r} (tracks: {names})", path=path, field="track")


# ---------------------------------------------------------------- tempo map and meter

@dataclass(frozen=True)
class _TempoMap:
    """Piecewise-linear map between seconds and quarter notes; one row per tempo change."""

    sec: np.ndarray   # (N,) seconds at each change, sec[0] = 0
    qn: np.ndarray    # (N,) quarter notes at each change, qn[0] = 0
    spq: np.ndarray   # (N,) seconds per quarter note from that change on

    @classmethod
    def build(cls, changes: list[tuple[float, int]], per_quarter: bool) -> _TempoMap:
        """changes: (position, us per quarter) sorted, position in quarters (PPQ) or seconds (SMPTE)."""
        pos, spq = [0.0], [DEFAULT_TEMPO_US / 1e6]
        for p, us in changes:
            if p == pos[-1]:
                spq[-1] = us / 1e6               # same instant: the last one wins
            else:
                pos.append(p), spq.append(us / 1e6)
        pos, spq = np.array(pos), np.array(spq)
        steps = np.diff(pos) * (spq[:-1] if per_quarter else 1 / spq[:-1])
        other = np.concatenate([[0.0], np.cumsum(steps)])
        return cls(other, pos, spq) if per_quarter else cls(pos, other, spq)

    def q_to_s(self, q):
        j = np.searchsorted(self.qn, q, side="right") - 1
        return self.sec[j] + (q - self.qn[j]) * self.spq[j]

    def s_to_q(self, s):
        j = np.searchsorted(self.sec, s, side="right") - 1
        return self.qn[j] + (s - self.sec[j]) / self.spq[j]


def _beat_grid(tmap: _TempoMap, meters: list[tuple[float, int, int]], end_q: float):
    """Beats and bar starts, (B,) and (D,) float64 seconds, from [(quarter position, num, den)] to end_q."""
    beats, bars = [], []
    for i, (q0, num, den) in enumerate(meters):
        last = i + 1 == len(meters)
        q1 = end_q if last else meters[i + 1][0]
        compound = num % 3 == 0 and num > 3 and den == 8
        for step, out in ((4.0 / den * (3 if compound else 1), beats), (4.0 * num / den, bars)):
            count = int(np.floor((min(q1, end_q) - q0) / step + 1e-9)) + 1 if q0 <= end_q + 1e-9 else 0
            grid = q0 + step * np.arange(max(count, 0))
            out.append(grid if last else grid[grid < q1 - 1e-9])
    return tuple(np.asarray(tmap.q_to_s(np.concatenate(x)), dtype=np.float64) for x in (beats, bars))


# ---------------------------------------------------------------- the drum part

def _merged(tracks: list[_Track], attr: str):
    """The tracks' ``attr`` events together, in key order: a list, or for notes / cc4 / bank a table."""
    if len(tracks) == 1:  # one track's events are in key order already
        return getattr(tracks[0], attr)
    if attr in ("notes", "cc4", "bank"):
        rows = np.concatenate([getattr(t, attr) for t in tracks])
        return rows[np.lexsort((rows[:, 2], rows[:, 1], rows[:, 0]))]
    return sorted(e for t in tracks for e in getattr(t, attr))


# bank select MSBs that make a channel a drum part: 127, the XG drum voices (in GS mode: the MT-32 sound set),
# and 120, GM2's rhythm channel bank (a GS variation tone in GS mode)
DRUM_BANKS = (120, 127)


def _drum_switches(context: list[_Track]) -> dict[int, tuple[list, list]]:
    """Where channels become drum parts or stop being one, from the ``context`` tracks' messages in key
    order: per 0-based channel that ever changes, (keys, is_drum from that key on), starting at
    ((-1,), its default). Channel 10 is a drum part to begin with. A GS drum-part or XG part-mode SysEx
    sets a part; an XG drum voice or a GM2 rhythm bank (bank select MSB 127 or 120, except in GS mode)
    makes its channel one until another bank is selected there; a GS reset, XG or GM System On sets every
    channel back."""
    merged = sorted([(key, 0, ch, drum) for key, ch, drum in _merged(context, "drum_parts")]
                    + [(key, 1, None, mode) for key, mode in _merged(context, "resets")]
                    + [((t, i, n), 2, ch, msb) for t, i, n, ch, msb in _merged(context, "bank").tolist()])
    drum = [c == GM_DRUM_CHANNEL for c in range(16)]
    by_bank = [False] * 16                  # made a drum part by a bank select
    gs_mode = False
    out: dict[int, tuple[list, list]] = {}

    def switch(key, c: int, value: bool) -> None:
        if drum[c] != value:
            drum[c] = value
            keys, states = out.setdefault(c, ([(-1,)], [c == GM_DRUM_CHANNEL]))
            keys.append(key)
            states.append(value)

    for key, what, ch, value in merged:
        if what == 0:
            by_bank[ch] = False
            switch(key, ch, value)
        elif what == 1:
            gs_mode = value == "gs"
            for c in range(16):
                by_bank[c] = False
                switch(key, c, c == GM_DRUM_CHANNEL)
        elif value in DRUM_BANKS and not gs_mode and not drum[ch]:
            by_bank[ch] = True
            switch(key, ch, True)
        elif value not in DRUM_BANKS and by_bank[ch]:
            by_bank[ch] = False
            switch(key, ch, ch == GM_DRUM_CHANNEL)
    return out


def _drum_part(context: list[_Track], drum_channels: tuple[int, ...] | None):
    """A filter of note or CC rows (key, channel0, ...) to those played on a drum part, in order: on
    ``drum_channels`` (1-based) if given, else on channel 10 and the channels that the ``context``
    tracks make drum parts, from their key on (:func:`_drum_switches`)."""
    switches = _drum_switches(context) if drum_channels is None else {}

    def on_drums(rows: np.ndarray) -> np.ndarray:
        if drum_channels is not None:
            keep = np.isin(rows[:, 3], [c - 1 for c in drum_channels])
        else:
            keep = rows[:, 3] == GM_DRUM_CHANNEL
            for c, (keys, states) in switches.items():
                on_c = np.flatnonzero(rows[:, 3] == c)
                keep[on_c] = [states[bisect_right(keys, (t, i, n)) - 1]
                              for t, i, n in rows[on_c, :3].tolist()]
        return rows if keep.all() else rows[keep]

    return on_drums


def _read_part(path, context: list[_Track], chosen: list[_Track], division: int, note_map, td11,
               drum_channels: tuple[int, ...] | None, label: str, log) -> MidiRead:
    """Read drum events from ``chosen`` tracks, with tempo, meter and SysEx from ``context`` tracks."""
    smpte = bool(division & 0x8000)
    tick_s = 1.0 / (SMPTE_FPS[(division >> 8) - 256] * (division & 0xFF)) if smpte else 0.0
    where = (lambda tick: tick * tick_s) if smpte else (lambda tick: tick / division)  # s or quarters
    tempos, meters = _merged(context, "tempos"), _merged(context, "meters")
    tmap = _TempoMap.build([(where(k[0]), us) for k, us in tempos], per_quarter=not smpte)
    seconds = (lambda tick: tick * tick_s) if smpte else (lambda tick: float(tmap.q_to_s(tick / division)))
    quarters = (lambda tick: float(tmap.s_to_q(tick * tick_s))) if smpte else (lambda tick: tick / division)

    on_drums = _drum_part(context, drum_channels)
    hits = on_drums(_merged(chosen, "notes"))
    twin = _doubles(hits)
    doubles, hits = int(twin.sum()), hits[~twin] if twin.any() else hits
    name, table = "gm", dict(note_map)
    if td11 and TD11_ONLY_NOTES & set(np.unique(hits[:, 4]).tolist()):
        name, table = "td11", {**table, **td11}
        log("notes 22/26 (hi-hat edge) found: using the Roland TD-11 / Groove MIDI note map")
    mapped = np.array([n in table for n in range(128)])[hits[:, 4]]
    unmapped = Counter(hits[~mapped, 4].tolist())
    hits = hits[mapped]
    ticks = hits[:, 0].astype(np.float64)
    secs = ticks * tick_s if smpte else np.asarray(tmap.q_to_s(ticks / division), dtype=np.float64)
    events = _drum_events(hits, secs, table)
    if doubles:
        log(f"removed {doubles} double events (same channel, time, note and velocity)")
    if unmapped:
        listed = ", ".join(f"{n}x{c}" for n, c in sorted(unmapped.items()))
        log(f"{sum(unmapped.values())} note-ons not in the {name} note map were skipped "
            f"(note x count: {listed})")

    cc = on_drums(_merged(chosen, "cc4"))
    cc_ticks = cc[:, 0].astype(np.float64)
    cc_secs = cc_ticks * tick_s if smpte else np.asarray(tmap.q_to_s(cc_ticks / division), dtype=np.float64)
    pedal = np.stack([cc_secs, 1.0 - cc[:, 4].astype(np.float64) / 127], -1) if len(cc) else []
    duration = max([seconds(max(t.end_tick for t in chosen))] + [e.time_s for e in events[-1:]])
    if duration > MAX_DURATION_S:
        raise MidiError(f"the song would last {duration / 3600:.0f} hours (corrupt delta times?)", path=path)
    meter_q = [(0.0, 4, 4)] + [(quarters(k[0]), n, d) for k, n, d in meters]
    meter_q = [m for i, m in enumerate(meter_q) if i + 1 == len(meter_q) or meter_q[i + 1][0] > m[0]]
    beats, bars = _beat_grid(tmap, meter_q, float(tmap.s_to_q(duration)))
    channels = Counter((hits[:, 3] + 1).tolist())
    asked = drum_channels or (GM_DRUM_CHANNEL + 1,)
    used = sorted(set(hits[:, 1].tolist())) or [t.index for t in chosen]
    names = {t.index: t.name for t in chosen}
    track = f"{label}{'s' if len(used) > 1 else ''} " + ", ".join(
        f"{i} {names[i]!r}" if names[i] else str(i) for i in used)
    return MidiRead(
        path=path, events=tuple(events), duration_s=float(duration),
        tempo_changes=tuple((float(s), 60.0 / p) for s, p in zip(tmap.sec, tmap.spq)),
        time_signatures=tuple((float(tmap.q_to_s(q)), n, d) for q, n, d in meter_q),
        beats=beats, downbeats=bars, meter_known=bool(tempos or meters),
        hihat_pedal=np.array(pedal, dtype=np.float64).reshape(-1, 2),
        unmapped=dict(sorted(unmapped.items())), doubles_removed=doubles,
        drum_channel=channels.most_common(1)[0][0] if channels else asked[0],
        drum_channels=drum_channels or tuple(sorted(channels)) or asked,
        track=track, note_map_name=name, warnings=(),
    )


def _doubles(hits: np.ndarray) -> np.ndarray:
    """(N,) bool: the note rows (key, channel0, note, velocity) with the same channel, tick, note and
    velocity as an earlier row."""
    if len(hits) and hits[:, 0].max() < 1 << 44:     # all four in one number: tick, channel, note, velocity
        same = [((hits[:, 0] << 18) | (hits[:, 3] << 14) | (hits[:, 4] << 7) | hits[:, 5])]
    else:
        same = [hits[:, 5], hits[:, 4], hits[:, 3], hits[:, 0]]
    order = np.lexsort(same)                          # stable: the first of equal rows comes first
    twin = np.zeros(len(hits), dtype=bool)
    twin[order[1:]] = np.logical_and.reduce([k[order[1:]] == k[order[:-1]] for k in same])
    return twin


def _drum_events(hits: np.ndarray, secs: np.ndarray, table: Mapping[int, str]) -> list[DrumEvent]:
    """The DrumEvents of the note rows ``hits`` (key, channel0, note, velocity) at times ``secs``, sorted
    by (time, note); ties keep the rows' order."""
    order = np.lexsort((hits[:, 4], secs))
    hits, secs = hits[order], secs[order]
    source = hits[:, 1] * 16 + hits[:, 3]                  # track and channel
    names = {k: f"track {k // 16} ch {k % 16 + 1}" for k in np.unique(source).tolist()}
    type_of = {n: table[n] for n in np.unique(hits[:, 4]).tolist()}
    notes = hits[:, 4].tolist()
    return DrumEvent.many(secs.tolist(), [type_of[n] for n in notes], (hits[:, 5] / 127).tolist(), notes,
                          [names[k] for k in source.tolist()])


def _nothing_to_play(path: str, read: MidiRead, tracks: list[_Track], drum_channels, fmt: int) -> MidiError:
    asked = drum_channels or (GM_DRUM_CHANNEL + 1,)
    where = f"channel{'s' if len(asked) > 1 else ''} {', '.join(map(str, asked))}" + (
        f" in {len(tracks)} sequence(s) of SMF type 2" if fmt == 2 else "")
    if read.unmapped:
        listed = ", ".join(f"{n}x{c}" for n, c in read.unmapped.items())
        return MidiError(f"no percussion notes in the {read.note_map_name} note map on {where} "
                         f"(unmapped notes: {listed}); use a kit with a note map for them", path=path)
    found = sorted({c + 1 for t in tracks for c in t.notes[:, 3].tolist()})
    seen = f"notes found on channels {', '.join(map(str, found))}" if found else "the file has no notes"
    return MidiError(f"no percussion notes on {where} ({seen}); use --drum-channel / --track", path=path)
