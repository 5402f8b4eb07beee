"""The bundled demo song: a 15-second rock drum part (MIDI) and its synthesised audio.

    python -m mvrender.demo_song OUT_DIR     # writes OUT_DIR/demo.mid and OUT_DIR/demo.wav

Layout (128 bpm, 4/4, GM drums on channel 10, 8 bars = 15 s, then a final hit):
  bars 1-6  groove: closed hi-hat 8ths (accents on the beats), kick on 1 and 3 (plus the
            "and of 3" in bars 2, 4, 6), snare backbeat on 2 and 4, a few ghost notes;
            bar 4 ends with an open hi-hat (choked by the hat on bar 5's downbeat)
  bar 7     16th-note tom fill, high -> mid -> floor tom, crescendo
  bar 8     crash + kick on the downbeat, then a ride groove (ride bell accent on 3,
            pedal hi-hat on 2 and 4)
  bar 9     beat 1: the final crash + kick, left to ring out
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import mido

from mvrender.animation.events import DrumEvent
from mvrender.fsio import atomic_path

__all__ = [
    "BPM", "PPQ", "DEMO_RING_OUT_S", "demo_events", "write_demo_midi", "read_demo_events",
    "make_demo_assets",
]

BPM = 128
PPQ = 480
BEATS_PER_BAR = 4
DEMO_RING_OUT_S = 1.5
CHANNEL = 9  # MIDI channel 10 (mido counts from 0)
NOTE_LEN = PPQ // 8  # a 32nd note

KICK, SNARE, HH_CLOSED, HH_OPEN, HH_PEDAL = 36, 38, 42, 46, 44
TOM_HIGH, TOM_MID, TOM_FLOOR = 48, 47, 43
CRASH, RIDE, RIDE_BELL = 49, 51, 53

# GM note -> animation event type (just what the demo uses, plus the usual neighbours).
_GM_TYPES = {
    35: "BASS", 36: "BASS", 37: "SIDESTICK", 38: "SNARE", 40: "SNARE",
    42: "HIHATCLOSED", 44: "HIHATPEDAL", 46: "HIHATOPEN",
    41: "FLOORTOM2", 43: "FLOORTOM", 45: "MIDTOM", 47: "MIDTOM", 48: "HIGHTOM", 50: "HIGHTOM",
    49: "CRASH", 57: "CRASH2", 51: "RIDE", 59: "RIDE", 53: "RIDEBELL",
    52: "CHINA", 55: "SPLASH", 56: "COWBELL",
}


def _tick(bar: int, sixteenth: int) -> int:
    """Tick of a 16th-note position; bar counts from 1."""
    return ((bar - 1) * BEATS_PER_BAR * 4 + sixteenth) * (PPQ // 4)


def demo_events() -> list[tuple[int, int, int]]:
    """The demo part as (tick, note, velocity), sorted. Deterministic."""
    hits: list[tuple[int, int, int]] = []

    def hit(bar, six, note, vel):
        hits.append((_tick(bar, six), note, int(vel)))

    # A fixed "human" velocity wobble for the hi-hat, 8 values per bar.
    wobble = [4, -3, 1, -5, 3, 0, -2, 5, -1, 2, -4, 3, 0, -2, 5, -3]
    for bar in range(1, 7):
        for eighth in range(8):
            six = 2 * eighth
            w = wobble[(bar * 8 + eighth) % len(wobble)]
            on_beat = eighth % 2 == 0
            vel = (102 if eighth == 0 else 96) + w if on_beat else 64 + w
            note = HH_CLOSED
            if bar == 4 and eighth == 7:
                note, vel = HH_OPEN, 92  # "and of 4": open hat, choked on bar 5's downbeat
            hit(bar, six, note, vel)
        hit(bar, 0, KICK, 112)
        hit(bar, 8, KICK, 104)
        if bar % 2 == 0:
            hit(bar, 10, KICK, 88)  # the "and of 3"
        hit(bar, 4, SNARE, 116)
        hit(bar, 12, SNARE, 120)
        if bar in (3, 6):
            hit(bar, 7, SNARE, 40)  # ghost notes: the "a of 2" and the "a of 4"
            hit(bar, 15, SNARE, 36)
        elif bar == 5:
            hit(bar, 3, SNARE, 40)  # the "a of 1"

    # Bar 7: 16th-note fill, high tom -> mid tom -> floor tom, crescendo; feathered kick.
    for six in range(16):
        note = TOM_HIGH if six < 6 else TOM_MID if six < 11 else TOM_FLOOR
        hit(7, six, note, 64 + round(six * 56 / 15))
    for beat in range(4):
        hit(7, 4 * beat, KICK, 84)

    # Bar 8: crash + kick on the downbeat, then a ride groove.
    hit(8, 0, CRASH, 120)
    hit(8, 0, KICK, 118)
    for eighth in range(1, 8):
        six = 2 * eighth
        if six == 8:
            hit(8, six, RIDE_BELL, 110)  # bell accent on 3
        else:
            hit(8, six, RIDE, 96 if eighth % 2 == 0 else 80)
    hit(8, 4, SNARE, 116)
    hit(8, 12, SNARE, 122)
    hit(8, 4, HH_PEDAL, 80)
    hit(8, 12, HH_PEDAL, 80)
    hit(8, 8, KICK, 106)
    hit(8, 10, KICK, 90)
    hit(8, 14, SNARE, 44)  # ghost pickup into the last hit

    # The final hit: crash + kick on the downbeat of bar 9, left to ring out.
    hit(9, 0, CRASH, 127)
    hit(9, 0, KICK, 124)

    hits.sort()
    return hits


def write_demo_midi(path: str | os.PathLike) -> Path:
    """Write the demo drum part: a type-1 MIDI file, tempo track + drum track (channel 10)."""
    path = Path(path)
    mid = mido.MidiFile(type=1, ticks_per_beat=PPQ)

    tempo = mido.MidiTrack()
    tempo.append(mido.MetaMessage("track_name", name="Tempo", time=0))
    tempo.append(mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(BPM), time=0))
    tempo.append(mido.MetaMessage("time_signature", numerator=4, denominator=4,
                                  clocks_per_click=24, notated_32nd_notes_per_beat=8, time=0))
    tempo.append(mido.MetaMessage("end_of_track", time=0))
    mid.tracks.append(tempo)

    drums = mido.MidiTrack()
    drums.append(mido.MetaMessage("track_name", name="Drums", time=0))
    msgs: list[tuple[int, int, mido.Message]] = []  # (tick, order, message): offs before ons
    for tick, note, vel in demo_events():
        msgs.append((tick, 1, mido.Message("note_on", channel=CHANNEL, note=note, velocity=vel)))
        msgs.append((tick + NOTE_LEN, 0, mido.Message("note_off", channel=CHANNEL, note=note, velocity=0)))
    msgs.sort(key=lambda m: (m[0], m[1], m[2].note))
    now = 0
    for tick, _, msg in msgs:
        drums.append(msg.copy(time=tick - now))
        now = tick
    drums.append(mido.MetaMessage("end_of_track", time=0))
    mid.tracks.append(drums)

    with atomic_path(path) as tmp:
        mid.save(str(tmp))
    return path


def read_demo_events(path: str | os.PathLike) -> list[DrumEvent]:
    """DrumEvents of the demo MIDI (a deliberately simple reader: fixed tempo, GM drums on
    channel 10; the real reader is mvrender.animation.midi)."""
    mid = mido.MidiFile(str(path))
    sec_per_tick = mido.bpm2tempo(BPM) / 1e6 / mid.ticks_per_beat
    for track in mid.tracks:  # honour the file's own (single) tempo if it has one
        for msg in track:
            if msg.type == "set_tempo":
                sec_per_tick = msg.tempo / 1e6 / mid.ticks_per_beat
                break
    events = []
    for ti, track in enumerate(mid.tracks):
        tick = 0
        for msg in track:
            tick += msg.time
            if msg.type == "note_on" and msg.velocity > 0 and msg.channel == CHANNEL:
                events.append(DrumEvent(
                    time_s=tick * sec_per_tick,
                    type=_GM_TYPES.get(msg.note, "SNARE"),
                    velocity01=msg.velocity / 127.0,
                    note=msg.note,
                    source=f"track {ti} ch {msg.channel + 1}",
                ))
    events.sort()
    return events


def make_demo_assets(directory: str | os.PathLike, sample_rate: int = 44100) -> tuple[Path, Path]:
    """Write ``demo.mid`` and ``demo.wav`` (synthesised from the MIDI, 1.5 s of ring-out
    after the last hit) into `directory`. Returns (midi_path, wav_path)."""
    from mvrender.video.audio import write_wav
    from mvrender.video.synth import synthesize

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    midi_path = write_demo_midi(directory / "demo.mid")
    events = read_demo_events(midi_path)
    duration = max(e.time_s for e in events) + DEMO_RING_OUT_S
    audio = synthesize([e.time_s for e in events], [e.type for e in events], [e.velocity01 for e in events],
                       duration, sample_rate)
    wav_path = write_wav(directory / "demo.wav", audio, sample_rate)
    return midi_path, wav_path


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0] in ("-h", "--help"):
        print("usage: python -m mvrender.demo_song OUT_DIR", file=sys.stderr)
        return 2
    midi_path, wav_path = make_demo_assets(argv[0])
    print(midi_path)
    print(wav_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
