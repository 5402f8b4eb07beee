"""mvrender.animation.midi: SMF -> DrumEvents in seconds, on inline fixtures and the shared corpus."""

from __future__ import annotations

import csv
import json
import re
import struct
import warnings
from pathlib import Path

import mido
import numpy as np
import pytest

from mvrender.animation import midi
from mvrender.animation.events import EVENT_TYPES
from mvrender.animation.midi import MidiRead, load_note_map, read_midi
from mvrender.cli import main
from mvrender.errors import KitError, MidiError

NOTE_MAP = load_note_map()
CORPUS = Path(__file__).resolve().parents[1] / "data" / "corpus"   # vendored, with its licences


# ---------------------------------------------------------------- fixtures

def on(note, t=0, vel=100, ch=9):
    return mido.Message("note_on", channel=ch, note=note, velocity=vel, time=t)


def off(note, t=0, ch=9):
    return mido.Message("note_off", channel=ch, note=note, velocity=0, time=t)


def tempo(bpm, t=0):
    return mido.MetaMessage("set_tempo", tempo=round(60e6 / bpm), time=t)


def meter(num, den, t=0):
    return mido.MetaMessage("time_signature", numerator=num, denominator=den, time=t)


def save(tmp_path, *tracks, ppq=480, smf_type=1, name="song.mid") -> Path:
    """Write a small SMF with mido (which writes running status); tracks are lists of messages."""
    mid = mido.MidiFile(type=smf_type, ticks_per_beat=ppq)
    mid.tracks.extend(mido.MidiTrack(t) for t in tracks)
    path = tmp_path / name
    mid.save(path)
    return path


def raw(tmp_path, division, *bodies, fmt=0, chunks=(), name="raw.mid") -> Path:
    """Write an SMF byte by byte: each body is an MTrk payload; chunks go between header and tracks."""
    data = b"MThd" + struct.pack(">IHHH", 6, fmt, len(bodies), division) + b"".join(chunks)
    data += b"".join(b"MTrk" + struct.pack(">I", len(b)) + b for b in bodies)
    path = tmp_path / name
    path.write_bytes(data)
    return path


EOT = b"\x00\xff\x2f\x00"


def read(path, **kw) -> MidiRead:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return read_midi(path, NOTE_MAP, **kw)


def times(r: MidiRead):
    return [round(e.time_s, 9) for e in r.events]


# ---------------------------------------------------------------- timing

@pytest.mark.parametrize("ppq", [32, 480, 19200])
def test_tempo_changes_type0(tmp_path, ppq):
    # 120 bpm (0.5 s/quarter); at quarter 2 (1.0 s) -> 240 bpm; at quarter 4 (1.5 s) -> 60 bpm.
    # Hits on quarters 1, 2, 3, 5: 0.5 s, 1.0 s, 1.0 + 0.25 s, 1.5 + 1.0 s.
    q = ppq
    track = [tempo(120), on(36, q), off(36, 0), tempo(240, q), on(38, 0), off(38, 0),
             on(42, q), off(42, 0), tempo(60, q), on(36, q)]
    r = read(save(tmp_path, track, ppq=ppq, smf_type=0))
    assert times(r) == [0.5, 1.0, 1.25, 2.5]
    assert r.tempo_changes == ((0.0, 120.0), (1.0, 240.0), (1.5, 60.0))
    assert r.duration_s == pytest.approx(2.5)
    assert r.meter_known and r.drum_channel == 10 and r.note_map_name == "gm"
    assert [e.type for e in r.events] == ["BASS", "SNARE", "HIHATCLOSED", "BASS"]


def test_tempo_map_merged_from_all_tracks_type1(tmp_path):
    conductor = [tempo(120), meter(4, 4)]
    drums = [on(36, 0), on(36, 960), on(36, 960)]            # ticks 0, 960, 1920
    late_tempo = [tempo(60, 960)]                             # a tempo event outside track 0
    r = read(save(tmp_path, conductor, drums, late_tempo))
    assert times(r) == [0.0, 1.0, 3.0]
    assert r.track == "track 1"
    assert r.events[0].source == "track 1 ch 10"


def test_smpte_division_converts_ticks_directly(tmp_path):
    # -25 fps x 40 ticks per frame = 1000 ticks per second; tempo events do not change timing.
    body = b"\x00\xff\x51\x03\x0f\x42\x40" + b"\x00\x99\x24\x64" + b"\x83\x74\x99\x26\x64" + EOT  # delta 500
    r = read(raw(tmp_path, 0xE728, body))
    assert times(r) == [0.0, 0.5]
    assert r.tempo_changes == ((0.0, 60.0),)


def test_bad_smpte_frame_rate_is_an_error(tmp_path):
    with pytest.raises(MidiError, match=r"raw\.mid: bad SMPTE time division 0xF060 at byte 12: -16 frames"):
        read(raw(tmp_path, 0xF060, EOT))


def test_velocity_zero_is_a_note_off_and_velocity_scales(tmp_path):
    track = [on(38, 0, vel=127), on(38, 100, vel=0), on(38, 100, vel=64), off(38, 100)]
    r = read(save(tmp_path, track))
    assert [e.velocity01 for e in r.events] == [1.0, 64 / 127]


def test_running_status_also_across_a_meta_event(tmp_path):
    # 99 24 64 | 00 26 64 (running) | 00 FF 01 text | 00 2A 64 (running status after a meta event)
    body = b"\x00\x99\x24\x64\x00\x26\x64\x00\xff\x01\x01x\x60\x2a\x64" + EOT
    r = read(raw(tmp_path, 96, body))
    assert [e.note for e in r.events] == [36, 38, 42]
    assert times(r) == [0.0, 0.0, 0.5]


def test_double_events_removed_and_counted(tmp_path):
    track = [on(36), on(36), on(36, vel=90), on(38, 480),
             mido.Message("note_on", channel=9, note=38, velocity=100)]
    with pytest.warns(RuntimeWarning, match="removed 2 double events"):
        r = read_midi(save(tmp_path, track), NOTE_MAP)
    assert r.doubles_removed == 2
    assert [(e.note, e.velocity01) for e in r.events] == [(36, 100 / 127), (36, 90 / 127), (38, 100 / 127)]


def test_unmapped_notes_counted_and_warned_once(tmp_path):
    track = [on(36), on(29, 10), on(29, 10), on(33, 10)]
    with pytest.warns(RuntimeWarning) as record:
        r = read_midi(save(tmp_path, track), NOTE_MAP)
    assert r.unmapped == {29: 2, 33: 1}
    texts = [str(w.message) for w in record if "note map" in str(w.message)]
    assert len(texts) == 1 and "3 note-ons not in the gm note map" in texts[0] and "29x2, 33x1" in texts[0]
    assert len(r.events) == 1


# ---------------------------------------------------------------- drum channel, tracks, note maps

def gs_drum_part(part_nibble: int, drum: int) -> mido.Message:
    """Roland GS 'use for rhythm part' SysEx: 41 10 42 12 40 1x 15 pp sum."""
    body = [0x40, 0x10 | part_nibble, 0x15, drum]
    return mido.Message("sysex", data=[0x41, 0x10, 0x42, 0x12, *body, (128 - sum(body) % 128) % 128])


def test_gs_sysex_moves_the_drum_part(tmp_path):
    track = [gs_drum_part(0x1, 1), on(38, 0, ch=0), gs_drum_part(0x0, 0), on(36, 10, ch=9),
             gs_drum_part(0xA, 2), on(42, 10, ch=10)]
    r = read(save(tmp_path, track, smf_type=0))
    assert [(e.note, e.source) for e in r.events] == [(38, "track 0 ch 1"), (42, "track 0 ch 11")]
    assert read(save(tmp_path, track, smf_type=0), drum_channel=10).events[0].note == 36


def bank(msb: int, ch: int, t: int = 0) -> mido.Message:
    return mido.Message("control_change", channel=ch, control=0, value=msb, time=t)


def xg(*data: int) -> mido.Message:
    """Yamaha XG parameter change SysEx: 43 10 4C hh mm ll dd."""
    return mido.Message("sysex", data=[0x43, 0x10, 0x4C, *data])


def test_xg_drum_voices_make_drum_parts(tmp_path):
    # bank select MSB 127 (an XG drum voice) makes channel 11 a drum part, merged with channel 10, until
    # another bank is selected there; bank 0 on channel 10 (as GM files send) changes nothing
    track = [bank(0, 9), bank(127, 10), mido.Message("program_change", channel=10, program=0),
             on(38, 0, ch=10), on(36, 10, ch=9), bank(0, 10, t=10), on(42, 10, ch=10), on(44, 10, ch=9)]
    r = read(save(tmp_path, track, smf_type=0))
    assert [(e.note, e.source) for e in r.events] == [(38, "track 0 ch 11"), (36, "track 0 ch 10"),
                                                        (44, "track 0 ch 10")]
    assert r.drum_channels == (10, 11) and r.drum_channel == 10
    assert [e.note for e in read(save(tmp_path, track, smf_type=0), drum_channel=11).events] == [38, 42]


def test_gm2_rhythm_bank_makes_a_drum_part(tmp_path):
    # GM2: bank select MSB 120 makes a channel a rhythm channel (not in GS mode, where it is a variation)
    gm2_on = mido.Message("sysex", data=[0x7E, 0x7F, 0x09, 0x03])
    gs_reset = mido.Message("sysex", data=[0x41, 0x10, 0x42, 0x12, 0x40, 0x00, 0x7F, 0x00, 0x41])
    track = [gm2_on, bank(120, 1), on(38, 0, ch=1), bank(121, 1, t=10), on(40, 10, ch=1),
             gs_reset, bank(120, 2), on(42, 10, ch=2)]
    r = read(save(tmp_path, track, smf_type=0))
    assert [(e.note, e.source) for e in r.events] == [(38, "track 0 ch 2")]
    assert r.drum_channels == (2,)       # the channels whose notes were read


def test_xg_part_mode_and_resets(tmp_path):
    gs_reset = mido.Message("sysex", data=[0x41, 0x10, 0x42, 0x12, 0x40, 0x00, 0x7F, 0x00, 0x41])
    xg_on = xg(0x00, 0x00, 0x7E, 0x00)
    track = [xg(0x08, 0x02, 0x07, 0x01), on(38, 0, ch=2),           # XG part 3 set to a drum mode
             xg_on, on(40, 10, ch=2),                              # XG System On: back to normal
             gs_reset, bank(127, 4), on(42, 10, ch=4),             # GS mode: bank 127 is the MT-32 set
             xg_on, bank(127, 4), on(46, 10, ch=4), on(36, 0, ch=9)]
    r = read(save(tmp_path, track, smf_type=0))
    assert [(e.note, e.source) for e in r.events] == [(38, "track 0 ch 3"), (36, "track 0 ch 10"),
                                                        (46, "track 0 ch 5")]
    assert r.drum_channels == (3, 5, 10)


def test_several_drum_channels_are_merged_into_one_part(tmp_path):
    path = save(tmp_path, [on(36, ch=9), on(38, 480, ch=10), on(42, 480, ch=3), on(60, 480, ch=0)])
    for asked in ("10,11", " 11 , 10 ", (10, 11), [11, 10, 11]):
        r = read(path, drum_channel=asked)
        assert [e.note for e in r.events] == [36, 38] and r.drum_channels == (10, 11), asked
    assert [e.note for e in read(path, drum_channel="4").events] == [42]
    for bad in ("0", "17", "x", "10,", "", "10;11", "1_0", "١٠", True, 2.0, (), (10, None)):
        with pytest.raises(MidiError, match=r"song\.mid: drum_channel: must be in 1\.\.16, got .* \(several: "
                                            r"separated by commas, e\.g\. 10,11\)$"):
            read(path, drum_channel=bad)
    with pytest.raises(MidiError, match=r"no percussion notes on channels 12, 13 \(notes found on channels "
                                        r"1, 4, 10, 11\)"):
        read(path, drum_channel="12,13")


def test_several_drum_channels_through_check(tmp_path, capsys):
    path = save(tmp_path, [on(36, ch=9), on(38, 480, ch=10), on(42, 480, ch=3)])
    assert main(["check", str(path), "--drum-channel", "10,11", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["drum_channel"] == [10, 11] and rep["per_type"] == {"BASS": 1, "SNARE": 1}
    assert main(["check", str(path), "--drum-channel", "4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["drum_channel"] == 4
    assert main(["check", str(path), "--drum-channel", "10,11"]) == 0
    assert "channel [10, 11]" in capsys.readouterr().out
    for bad in ("10,x", "0", "10,,11"):
        assert main(["check", str(path), "--drum-channel", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"mvrender: error: {path}: drum_channel: must be in "
                                                         f"1..16, got '{bad}'"), err


def test_drum_channel_and_track_selection(tmp_path):
    path = save(tmp_path, [mido.MetaMessage("track_name", name="Piano"), on(60, ch=0)],
                [mido.MetaMessage("track_name", name="Perc"), on(56, ch=3)], [on(36, 5)])
    r = read(path, drum_channel=4)
    assert r.drum_channel == 4 and [e.type for e in r.events] == ["COWBELL"] and r.track == "track 1 'Perc'"
    assert read(path, track="perc", drum_channel=4).track == "track 1 'Perc'"
    assert [e.note for e in read(path, track=2).events] == [36]
    with pytest.raises(MidiError,
                       match=r"song\.mid: track: no track 'Drums' \(tracks: 0 'Piano', 1 'Perc', 2\)"):
        read(path, track="Drums")
    with pytest.raises(MidiError, match=r"drum_channel: must be in 1\.\.16, got 0"):
        read(path, drum_channel=0)


def test_no_percussion_is_a_one_line_error(tmp_path):
    path = save(tmp_path, [on(60, ch=0), on(62, ch=2)])
    with pytest.raises(MidiError, match=r"song\.mid: no percussion notes on channel 10 \(notes found on "
                                        r"channels 1, 3\); use --drum-channel / --track"):
        read(path)


def test_td11_overrides_apply_when_edge_notes_appear(tmp_path):
    gm = read(save(tmp_path, [on(40), on(58, 10), on(55, 10)], name="gm.mid"))
    assert gm.note_map_name == "gm" and [e.type for e in gm.events] == ["SNARE", "COWBELL", "SPLASH"]
    with pytest.warns(RuntimeWarning, match="Roland TD-11"):
        td = read_midi(save(tmp_path, [on(40), on(58, 10), on(55, 10), on(22, 10), on(26, 10)]), NOTE_MAP)
    assert td.note_map_name == "td11"
    assert [e.type for e in td.events] == ["RIM", "FLOORTOM", "CRASH", "HIHATCLOSED", "HIHATOPEN"]
    unmapped = r"no percussion notes in the gm note map on channel 10 \(unmapped notes: 22x1\)"
    with pytest.raises(MidiError, match=unmapped):
        read(save(tmp_path, [on(22)], name="plain.mid"), td11_overrides={})          # detection disabled


def test_cc4_gives_hihat_openness(tmp_path):
    def cc(v, ch=9, t=0):
        return mido.Message("control_change", channel=ch, control=4, value=v, time=t)

    r = read(save(tmp_path, [on(36), cc(0), cc(127, t=480), cc(64, t=480), cc(5, ch=0, t=0)]))
    np.testing.assert_allclose(r.hihat_pedal, [[0.0, 1.0], [0.5, 0.0], [1.0, 1 - 64 / 127]])
    assert read(save(tmp_path, [on(36)], name="n.mid")).hihat_pedal.shape == (0, 2)


# ---------------------------------------------------------------- beats

def test_beats_default_meter_is_4_4_at_120(tmp_path):
    r = read(save(tmp_path, [on(36), off(36, 1920 * 2)]))            # ends at 4.0 s
    assert not r.meter_known and r.time_signatures == ((0.0, 4, 4),)
    np.testing.assert_allclose(r.beats, np.arange(9) * 0.5)
    np.testing.assert_allclose(r.downbeats, [0.0, 2.0, 4.0])


def test_beats_6_8_are_dotted_quarters(tmp_path):
    r = read(save(tmp_path, [meter(6, 8), tempo(120), on(36), off(36, 480 * 6)]))   # 3.0 s, two bars
    np.testing.assert_allclose(r.beats, [0.0, 0.75, 1.5, 2.25, 3.0])
    np.testing.assert_allclose(r.downbeats, [0.0, 1.5, 3.0])


def test_beats_follow_meter_and_tempo_changes(tmp_path):
    # one bar 4/4 at 120 (2 s), then 3/4 at 60 bpm from 2 s: beats every 1 s, bars every 3 s
    r = read(save(tmp_path, [meter(4, 4), tempo(120), on(36), meter(3, 4, 1920), tempo(60), off(36, 2880)]))
    assert r.time_signatures == ((0.0, 4, 4), (2.0, 3, 4))
    np.testing.assert_allclose(r.beats, [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    np.testing.assert_allclose(r.downbeats, [0.0, 2.0, 5.0, 8.0])


# ---------------------------------------------------------------- broken files

@pytest.mark.parametrize("data, message", [
    (b"", r"empty file \(0 bytes\); expected a Standard MIDI File starting with 'MThd'"),
    (b"RIFF\x00\x00", r"not a Standard MIDI File: no 'MThd' header at byte 0"),
    (b"MThd\x00\x00\x00\x06\x00", r"MThd header cut off: the file has 9 bytes"),
    (b"MThd\x00\x00\x00\x06\x00\x01\x00\x00\x00\x60",
     r"no MTrk chunk found \(the header promises 0 tracks\)"),
    (b"MThd\x00\x00\x00\x05\x00\x01\x00\x01\x00\x60", r"bad MThd header length 5 at byte 4 \(allowed >= 6\)"),
    (b"MThd\x00\x00\x00\x06\x00\x00\x00\x01\x00\x00", r"time division is 0 ticks per quarter note"),
])
def test_header_errors(tmp_path, data, message):
    path = tmp_path / "bad.mid"
    path.write_bytes(data)
    with pytest.raises(MidiError, match=r"bad\.mid: " + message):
        read(path)


def test_event_errors_name_the_byte(tmp_path):
    with pytest.raises(MidiError, match=r"illegal status byte 0xF4 at byte 27 \(track 0\)"):
        read(raw(tmp_path, 96, b"\x00\x99\x24\x64\x00\xf4" + EOT))
    with pytest.raises(MidiError, match=r"data byte 0x24 at byte 23 with no running status"):
        read(raw(tmp_path, 96, b"\x00\x24\x64" + EOT))
    with pytest.raises(MidiError,
                       match=r"event at byte 22 runs past the end of track 0's chunk \(bad track length\)"):
        read(raw(tmp_path, 96, b"\x00\x99\x24", EOT, fmt=1))


@pytest.mark.parametrize("fmt", [3, 7, 0xFFFF])
def test_unknown_smf_format_is_read_as_type_1_with_one_warning(tmp_path, fmt):
    path = raw(tmp_path, 96, b"\x00\xff\x51\x03\x07\xa1\x20" + EOT, b"\x00\x99\x24\x64\x60\x99\x26\x64" + EOT,
               fmt=fmt)
    with pytest.warns(RuntimeWarning) as record:
        r = read_midi(path, NOTE_MAP)
    assert r.warnings == (f"unknown SMF format {fmt} in the MThd header (byte 8; known: 0, 1, 2): read as "
                          "format 1 (tracks played together)",)
    assert [str(w.message) for w in record] == [f"{path}: {r.warnings[0]}"]
    assert times(r) == [0.0, 0.5] and r.track == "track 1"        # the tempo of track 0 applies: type 1


@pytest.mark.parametrize("rt", range(0xF8, 0xFF))
def test_system_real_time_bytes_are_skipped_with_one_warning(tmp_path, rt):
    # 99 24 64 | 60 <rt> (an event of its own) | 00 26 64 (running status kept across it)
    # | 60 99 <rt> 2A 64 | 60 2E <rt> 64 (real-time bytes among the data bytes, also under running status)
    r_ = bytes([rt])
    body = (b"\x00\x99\x24\x64" + b"\x60" + r_ + b"\x00\x26\x64" + b"\x60\x99" + r_ + b"\x2a\x64"
            + b"\x60\x2e" + r_ + b"\x64" + EOT)
    with pytest.warns(RuntimeWarning) as record:
        r = read_midi(raw(tmp_path, 96, body), NOTE_MAP)
    assert [e.note for e in r.events] == [36, 38, 42, 46]
    assert times(r) == [0.0, 0.5, 1.0, 1.5]
    name = midi.SYSTEM_NAMES[rt]
    assert r.warnings == (f"track 0: skipped 3 system real-time messages, which belong on a MIDI cable, "
                          f"not in a file (running status kept): 0x{rt:02X} ({name}) at byte 27, "
                          f"0x{rt:02X} ({name}) at byte 33, 0x{rt:02X} ({name}) at byte 38",)
    assert len(record) == 1


def test_system_common_messages_are_skipped_and_undefined_ones_refused(tmp_path):
    # F1 qq (MTC quarter frame), F2 ll mm (song position), F3 ss (song select), F6 (tune request)
    body = (b"\x00\x99\x24\x64\x00\xf1\x12\x00\xf2\x01\x02\x00\xf3\x05\x00\xf6\x00\xfc\x60\x26\x64"
            + b"\x00\xfe" * 5 + EOT)
    r = read(raw(tmp_path, 96, body))
    assert [e.note for e in r.events] == [36, 38] and times(r) == [0.0, 0.5]
    assert r.warnings == ("track 0: skipped 10 system real-time and common messages, which belong on a MIDI "
                          "cable, not in a file (running status kept): 0xF1 (MTC quarter frame) at byte 27, "
                          "0xF2 (song position) at byte 30, 0xF3 (song select) at byte 34 and 7 more",)
    for undefined in (0xF4, 0xF5):
        with pytest.raises(MidiError, match=rf"illegal status byte 0x{undefined:02X} at byte 27 \(track 0\): "
                                            r"an undefined system message, of unknown length"):
            read(raw(tmp_path, 96, b"\x00\x99\x24\x64\x00" + bytes([undefined]) + EOT))
    with pytest.raises(MidiError, match=r"status byte inside a system message at byte 27 \(track 0\)"):
        read(raw(tmp_path, 96, b"\x00\x99\x24\x64\x00\xf2\x01\x99\x24\x64" + EOT))
    with pytest.raises(MidiError, match=r"status byte inside a channel message at byte 22 \(track 0\)"):
        read(raw(tmp_path, 96, b"\x00\x99\x24\xf4\x64" + EOT))       # only real-time bytes may come there


def test_real_time_bytes_and_format_through_check(tmp_path, capsys):
    path = raw(tmp_path, 96, b"\x00\x99\x24\x64\x60\xfc\x00\x26\x64" + EOT, fmt=5)
    assert main(["check", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["events_read"] == 2 and rep["per_type"] == {"BASS": 1, "SNARE": 1}
    assert [w.split(":")[0] for w in rep["warnings"]] == [
        "unknown SMF format 5 in the MThd header (byte 8; known", "track 0"]
    assert "0xFC (stop) at byte 27" in rep["warnings"][1]


def test_absurd_length_is_refused(tmp_path):
    with pytest.raises(MidiError, match=r"the song would last \d+ hours \(corrupt delta times\?\)"):
        read(raw(tmp_path, 1, b"\x00\x99\x24\x64\xff\xff\xff\x7f\x99\x24\x64" + EOT))


def test_unknown_chunk_is_skipped(tmp_path):
    junk = b"XFIH" + struct.pack(">I", 3) + b"abc"
    with pytest.warns(RuntimeWarning, match=r"skipped unknown chunk 'XFIH' \(3 bytes\) at byte 14"):
        r = read_midi(raw(tmp_path, 96, b"\x00\x99\x24\x64" + EOT, chunks=[junk]), NOTE_MAP)
    assert len(r.events) == 1


def test_truncated_last_track_is_read_up_to_the_cut(tmp_path):
    path = raw(tmp_path, 96, b"\x00\x99\x24\x64\x60\x99\x26\x64\x60\x99\x2a\x64" + EOT)
    path.write_bytes(path.read_bytes()[:-5])                  # cut inside the third note-on
    with pytest.warns(RuntimeWarning) as record:
        r = read_midi(path, NOTE_MAP)
    assert [e.note for e in r.events] == [36, 38] and r.duration_s == pytest.approx(1.0)
    assert r.warnings == ("track 0 at byte 14 declares 16 bytes but the file ends after 11: file truncated, "
                          "read up to the cut", "track 0: dropped the event cut off at byte 30")
    assert [str(w.message) for w in record] == [f"{path}: {text}" for text in r.warnings]


# ---------------------------------------------------------------- note map file

def test_note_map_covers_every_gm_key_with_known_types():
    assert set(range(35, 82)) <= set(NOTE_MAP.gm)
    assert set(NOTE_MAP.gm.values()) | set(NOTE_MAP.td11.values()) <= set(EVENT_TYPES)
    assert {22, 26, 40, 58} <= set(NOTE_MAP.td11)


@pytest.mark.parametrize("text, message", [
    ('[gm]\n128 = "SNARE"\n', r"gm\.128: note must be an integer 0\.\.127, got '128'"),
    ('[gm]\n38 = "snare"\n', r"gm\.38: event type must be an upper-case name"),
    ('[td11]\n22 = "HIHATCLOSED"\n', r"gm: missing table \[gm\]"),
    ('[gm]\n[extra]\n', r"extra: unknown key"),
    ('[gm\n', r"invalid TOML"),
])
def test_note_map_errors(tmp_path, text, message):
    path = tmp_path / "map.toml"
    path.write_text(text)
    with pytest.raises(KitError, match=r"map\.toml: " + message):
        load_note_map(path)


# ---------------------------------------------------------------- the shared corpus

CORPUS_FILES = sorted(CORPUS.glob("**/*.mid")) if CORPUS.is_dir() else []
MANIFEST = ({row["file"]: row for row in csv.DictReader(open(CORPUS / "MANIFEST.tsv"), delimiter="\t")}
            if CORPUS.is_dir() else {})

# What each tricky file yields: an error (regex on the message) or a number of events.
TRICKY = {
    "js_test-2-tracks-type-1.mid": r"no percussion notes on channel 10 \(notes found on channels 1, 2\)",
    "js_test-2-tracks-type-2.mid": r"no percussion notes on channel 10 in 2 sequence\(s\) of SMF type 2",
    "js_test-all-gm-percussion.mid": 183 - 18,
    "js_test-corrupt-file-missing-byte.mid":
        r"no percussion notes on channel 10 \(notes found on channels 1\)",
    "js_test-empty-file.mid": r"empty file \(0 bytes\).*MThd",
    "js_test-empty.mid": r"no percussion notes on channel 10 \(the file has no notes\)",
    "js_test-illegal-message-all.mid": r"illegal status byte 0xF4 at byte 197 \(track 0\)",   # F1-F3 skipped
    "js_test-non-midi-track.mid": r"no percussion notes on channel 10 \(notes found on channels 1\)",
    "js_test-not-a-midi-file.mid": r"not a Standard MIDI File: no 'MThd' header at byte 0",
    "js_test-note-on-velocity.mid": r"no percussion notes on channel 10 \(notes found on channels 1\)",
    "js_test-running-status-metaevent.mid":
        r"no percussion notes on channel 10 \(notes found on channels 1\)",
    "js_test-sysex-gs-40-1x-15-drum-part-change.mid": 4,
    "nf_MIDIBadHeaderSMTPE.mid": r"bad SMPTE time division 0xF060 at byte 12",
    "nf_MIDIBadTrackLength.mid": r"no percussion notes on channel 10 \(notes found on channels 1, 2, 3\)",
    "nf_MIDIOkFormat2.mid": r"no percussion notes on channel 10 in 9 sequence\(s\) of SMF type 2",
    "noteseq_example_is_drum.mid": 2,
}


@pytest.mark.parametrize("path", CORPUS_FILES, ids=lambda p: p.name)
def test_corpus_file_reads_or_refuses_in_one_line(path):
    try:
        r = read(path)
    except MidiError as e:
        assert "\n" not in str(e) and path.name in str(e)
        expected = TRICKY.get(path.name)
        assert isinstance(expected, str), f"unexpected error: {e}"
        assert re.search(expected, str(e)), str(e)
        return
    assert len(r.events) >= 1
    assert TRICKY.get(path.name, len(r.events)) == len(r.events)
    assert all(a.time_s <= b.time_s for a, b in zip(r.events, r.events[1:]))
    assert all(0.0 <= e.time_s <= r.duration_s for e in r.events)
    assert np.all(np.diff(r.beats) > 0) and r.beats[-1] <= r.duration_s + 1e-9
    row = MANIFEST.get(path.name)
    if row and row["folder"] in ("real_drums", "full_songs"):
        assert len(r.events) + r.doubles_removed + sum(r.unmapped.values()) == int(row["ch10_note_on"])
        assert r.duration_s == pytest.approx(float(row["duration_s"]), abs=2e-3)
        assert r.unmapped == {}
    if row and row["folder"] == "real_drums":
        assert r.note_map_name == ("td11" if {"22", "26"} & set(row["drum_pitches"].split()) else "gm")
        assert r.hihat_pedal.shape[0] > 0 and r.meter_known


def test_corpus_specific_outcomes():
    tricky = CORPUS / "tricky"
    gs = read(tricky / "js_test-sysex-gs-40-1x-15-drum-part-change.mid")
    assert gs.drum_channel == 1 and [e.note for e in gs.events] == [48, 52, 55, 60]
    assert times(gs) == [0.0, 0.5, 1.0, 1.5]

    junk = read(tricky / "js_test-non-midi-track.mid", drum_channel=1)
    assert len(junk.events) == 8 and "skipped unknown chunk 'Junk' (27 bytes) at byte 14" in junk.warnings

    cut = read(tricky / "js_test-corrupt-file-missing-byte.mid", drum_channel=1)
    assert len(cut.events) == 8 and any("file truncated" in w for w in cut.warnings)

    running = read(tricky / "js_test-running-status-metaevent.mid", drum_channel=1)
    assert [e.note for e in running.events] == [60, 62, 64, 65, 67, 69, 71, 72]

    seq = read(tricky / "js_test-2-tracks-type-2.mid", drum_channel=2)
    assert seq.track == "sequence 1" and any("SMF type 2" in w for w in seq.warnings)

    gm = read(tricky / "js_test-all-gm-percussion.mid")
    assert gm.unmapped == {27: 3, 29: 3, 30: 3, 32: 3, 33: 3, 34: 3}

    drums = CORPUS / "real_drums"
    six8 = read(drums / "gmd_drummer6_session1_3_rock_80_beat_6-8.mid")
    assert six8.time_signatures == ((0.0, 6, 8),)
    np.testing.assert_allclose(np.diff(six8.beats), 0.75 * 1.5)        # 80 bpm quarters, dotted-quarter beats
    five4 = read(drums / "gmd_drummer1_session2_111_rock-prog_110_beat_5-4.mid")
    np.testing.assert_allclose(np.diff(five4.downbeats), 5 * 60 / 110, rtol=1e-3)

    tempo_map = read(CORPUS / "full_songs" / "freedoom_d_read_m.mid")
    assert len(tempo_map.tempo_changes) >= 90
    assert [s for s, _ in tempo_map.tempo_changes] == sorted(s for s, _ in tempo_map.tempo_changes)
