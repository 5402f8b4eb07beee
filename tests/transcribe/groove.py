"""Test audio nobody here synthesised: Groove MIDI Dataset performances (tests/data/corpus/real_drums, CC BY
4.0) rendered through FluidSynth with Debian's fluid-soundfont-gm, alone or with the bass and chord parts of
a Freedoom song (tests/data/corpus/full_songs, BSD-3-Clause) mixed under them; and the reference onsets, per
class, that the transcription is scored against (mir_eval onset F-measure, ±50 ms).

    clip = groove_clip("gmd_drummer1_session2_142_gospel_120_beat_4-4.mid", 10.0, 15.0)
    wav = render_clip(clip, tmp_dir, accompaniment="freedoom_d_read_m.mid")
    scores = score(clip.reference, transcribed_onsets_by_class)

Used by tests/transcribe and bench/transcribe.py; the audio is made at test time, never committed.
"""

from __future__ import annotations

import shutil
import subprocess
import wave
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mido
import numpy as np

CORPUS = Path(__file__).resolve().parents[1] / "data" / "corpus"
SOUNDFONT = Path("/usr/share/sounds/sf2/FluidR3_GM.sf2")
SAMPLE_RATE = 44100
ACCOMPANIMENT_DB = -6.0     # the accompaniment's RMS against the drums' (fixed before anything was measured)
WINDOW_S = 0.05             # mir_eval's onset window: ±50 ms
CLASSES = ("kick", "snare", "hihat", "other")

# The Groove files use the Roland TD-11 map (tests/data/corpus/README.md); General MIDI has no sound for the
# TD-11's hi-hat edge (22, 26) or tom-rim (58) keys, so they are played as the GM notes they stand for.
TD11_TO_GM = {22: 42, 26: 46, 58: 43}
CLASS_OF_NOTE = {35: "kick", 36: "kick", 37: "snare", 38: "snare", 39: "snare", 40: "snare",
                 42: "hihat", 44: "hihat", 46: "hihat"}   # every other drum note: "other"
SPLITS = {  # the Groove MIDI Dataset's own split of each file (MANIFEST.tsv)
    "gmd_drummer5_session2_4_reggae_141_beat_4-4.mid": "test",
    "gmd_drummer1_session2_142_gospel_120_beat_4-4.mid": "validation",
}
# The files looked at closely while the transcriber was designed (the bench's "tuned" rows); the network
# never trained on them and its pick levels were not chosen on them. Every other file is held out.
TUNED_ON = ("gmd_drummer1_session1_1_funk_80_beat_4-4.mid", "gmd_drummer1_session2_32_punk_140_beat_4-4.mid",
            "gmd_drummer3_session2_26_hiphop_92_beat_4-4.mid",
            "gmd_drummer1_session2_111_rock-prog_110_beat_5-4.mid")
ACCOMPANIMENTS = ("freedoom_d_read_m.mid", "freedoom_d_dm24.mid")


def class_of(note: int) -> str:
    return CLASS_OF_NOTE.get(int(note), "other")


def by_class(part) -> dict[str, np.ndarray]:
    """A transcription's (a DrumPart's) hit times per class of CLASSES."""
    return {c: part.times_s[[class_of(n) == c for n in part.notes]] for c in CLASSES}


def have_fluidsynth() -> bool:
    return shutil.which("fluidsynth") is not None and SOUNDFONT.exists()


@dataclass(frozen=True)
class Clip:
    """A stretch of a Groove performance: its GM drum notes and the reference onsets per class.

    notes : (N, 3) float64 rows (time_s, note, velocity), time from the clip's start
    """

    name: str
    start_s: float
    duration_s: float
    notes: np.ndarray

    @property
    def reference(self) -> dict[str, np.ndarray]:
        """Onset times (s) per class, hits of one class closer than 30 ms merged (one sound)."""
        return {c: merge_close(self.notes[[class_of(n) == c for n in self.notes[:, 1]], 0]) for c in CLASSES}


def merge_close(times: np.ndarray, gap_s: float = 0.03) -> np.ndarray:
    t = np.sort(np.asarray(times, dtype=np.float64))
    if t.size == 0:
        return t
    keep = np.concatenate([[True], np.diff(t) >= gap_s])
    return t[keep]


def _absolute(mid: mido.MidiFile):
    """(time_s, message) of every channel message, through the file's tempo map."""
    t, out = 0.0, []
    for msg in mid:   # mido's playback iterator: delta seconds through the tempo map
        t += msg.time
        if not msg.is_meta:
            out.append((t, msg))
    return out


def groove_clip(name: str, start_s: float = 0.0, duration_s: float | None = None) -> Clip:
    """The drum notes of ``real_drums/<name>`` in [start_s, start_s + duration_s), as GM notes."""
    mid = mido.MidiFile(CORPUS / "real_drums" / name)
    end = np.inf if duration_s is None else start_s + duration_s
    rows = [(t - start_s, TD11_TO_GM.get(m.note, m.note), m.velocity) for t, m in _absolute(mid)
            if m.type == "note_on" and m.velocity > 0 and m.channel == 9 and start_s <= t < end]
    notes = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    dur = float(duration_s) if duration_s is not None else float(notes[:, 0].max() + 2.0)
    return Clip(name, float(start_s), dur, notes)


def reference_beats(name: str, start_s: float, duration_s: float) -> np.ndarray:
    """The quarter notes of ``real_drums/<name>`` (its tempo map: the metronome the drummer played to)
    within [start_s, start_s + duration_s), in seconds from ``start_s``."""
    mid = mido.MidiFile(CORPUS / "real_drums" / name)
    changes = sorted((sum(m.time for m in tr[:i + 1]), m.tempo) for tr in mid.tracks
                     for i, m in enumerate(tr) if m.type == "set_tempo") or [(0, 500000)]
    if changes[0][0] > 0:
        changes.insert(0, (0, 500000))
    beats, tick, t, k = [], 0, 0.0, 0
    while t < start_s + duration_s:
        while k + 1 < len(changes) and changes[k + 1][0] <= tick:
            k += 1
        if t >= start_s:
            beats.append(t - start_s)
        t += changes[k][1] / 1e6
        tick += mid.ticks_per_beat
    return np.asarray(beats)


def score_beats(reference: np.ndarray, estimate: np.ndarray) -> tuple[float, float]:
    """mir_eval's beat F-measure (±70 ms; beats of the first 5 s left out, as mir_eval does) and the
    estimate's tempo over the reference's (2.0: double time, 0.5: half time)."""
    import mir_eval

    ref, est = mir_eval.beat.trim_beats(reference), mir_eval.beat.trim_beats(np.asarray(estimate, float))
    if ref.size < 2:
        return float("nan"), float("nan")      # too short to score (under about 6 s)
    if est.size < 2:
        return 0.0, float("nan")
    return float(mir_eval.beat.f_measure(ref, est)), float(np.median(np.diff(ref)) / np.median(np.diff(est)))


def write_smf(messages: list[tuple[float, mido.Message]], path: Path) -> Path:
    """A type-0 file at 120 bpm, 480 PPQ (960 ticks a second) holding ``messages`` at their seconds."""
    mid = mido.MidiFile(type=0, ticks_per_beat=480)
    tr = mido.MidiTrack([mido.MetaMessage("set_tempo", tempo=500000, time=0)])
    last = 0
    for t, msg in sorted(messages, key=lambda p: p[0]):
        tick = int(round(max(t, 0.0) * 960))
        tr.append(msg.copy(time=tick - last))
        last = tick
    mid.tracks.append(tr)
    mid.save(path)
    return path


def drum_smf(notes: np.ndarray, path: Path, channel: int = 9) -> Path:
    """A file of drum ``notes`` (N, 3) rows (time_s, note, velocity) on ``channel``, each 100 ms long."""
    msgs = []
    for t, note, vel in notes:
        msgs.append((t, mido.Message("note_on", channel=channel, note=int(note), velocity=int(vel))))
        msgs.append((t + 0.1, mido.Message("note_off", channel=channel, note=int(note), velocity=0)))
    return write_smf(msgs, path)


@lru_cache(maxsize=8)
def _song(song: str) -> tuple[tuple[float, mido.Message], ...]:
    """_absolute() of ``full_songs/<song>``, parsed once (the messages are only read)."""
    return tuple(_absolute(mido.MidiFile(CORPUS / "full_songs" / song)))


def accompaniment_smf(song: str, start_s: float, duration_s: float, path: Path) -> Path:
    """Every channel but the drums of ``full_songs/<song>`` from ``start_s`` for ``duration_s``: the
    programs and controllers set before the stretch at its start, notes still sounding at its end stopped."""
    state: dict[tuple, mido.Message] = {}
    msgs, sounding = [], set()
    for t, m in _song(song):
        if getattr(m, "channel", 9) == 9 or t >= start_s + duration_s:
            continue
        if t < start_s:
            if m.type in ("program_change", "control_change", "pitchwheel"):
                state[(m.type, m.channel, getattr(m, "control", 0))] = m
            continue
        msgs.append((t - start_s, m))
        if m.type == "note_on" and m.velocity > 0:
            sounding.add((m.channel, m.note))
        elif m.type in ("note_on", "note_off"):
            sounding.discard((m.channel, m.note))
    head = [(0.0, m) for m in state.values()]
    tail = [(duration_s, mido.Message("note_off", channel=c, note=n)) for c, n in sounding]
    return write_smf(head + msgs + tail, path)


def fluidsynth(mid: Path, wav: Path, soundfont: Path = SOUNDFONT, reverb: bool = True) -> np.ndarray:
    """FluidSynth's render of ``mid`` with ``soundfont`` (fluid-soundfont-gm; its default chorus, and its
    default reverb unless ``reverb`` is False), mono."""
    subprocess.run(["fluidsynth", "-ni", "-q", "-g", "0.6", "-r", str(SAMPLE_RATE), "-R", str(int(reverb)),
                    "-F", str(wav), str(soundfont), str(mid)], check=True, capture_output=True, timeout=600)
    with wave.open(str(wav), "rb") as w:
        pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").reshape(-1, w.getnchannels())
    return pcm.astype(np.float64).mean(axis=1) / 32768.0


def render_clip(clip: Clip, folder: Path, accompaniment: str | None = None) -> Path:
    """``folder/<clip>.wav``: the clip's drums through FluidSynth, with ``accompaniment`` (a full_songs file)
    mixed under them at ACCOMPANIMENT_DB, as 16-bit mono WAV ``clip.duration_s`` long."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"{Path(clip.name).stem}_{clip.start_s:g}_{clip.duration_s:g}"
    stem += f"+{Path(accompaniment).stem}" if accompaniment else ""
    n = int(round(clip.duration_s * SAMPLE_RATE))
    mix = fit(fluidsynth(drum_smf(clip.notes, folder / f"{stem}.drums.mid"), folder / f"{stem}.drums.wav"), n)
    if accompaniment:
        acc_mid = accompaniment_smf(accompaniment, 10.0, clip.duration_s, folder / f"{stem}.acc.mid")
        mix = mix_under(mix, fit(fluidsynth(acc_mid, folder / f"{stem}.acc.wav"), n), ACCOMPANIMENT_DB)
    mix = mix / max(1.0, float(np.abs(mix).max()) / 0.95)
    out = folder / f"{stem}.wav"
    with wave.open(str(out), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(SAMPLE_RATE)
        w.writeframes(np.round(mix * 32767).astype("<i2").tobytes())
    return out


def fit(x: np.ndarray, n: int) -> np.ndarray:
    """``x`` cut or padded with zeros to ``n`` samples."""
    return x[:n] if x.size >= n else np.concatenate([x, np.zeros(n - x.size)])


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def mix_under(drums: np.ndarray, acc: np.ndarray, db: float) -> np.ndarray:
    """``drums`` with ``acc`` mixed under them at ``db`` dB RMS relative to them."""
    return drums + 10 ** (db / 20) * rms(drums) / max(rms(acc), 1e-9) * acc


def score(reference: dict[str, np.ndarray], estimate: dict[str, np.ndarray]) -> dict[str, tuple]:
    """mir_eval onset (F, precision, recall, n_ref) per class and "all" (the classes pooled: each
    class matched on its own, the counts summed)."""
    import mir_eval

    out, hits, n_ref, n_est = {}, 0, 0, 0
    for c in CLASSES:
        ref, est = merge_close(reference[c]), merge_close(estimate.get(c, np.zeros(0)))
        f, p, r = mir_eval.onset.f_measure(ref, est, window=WINDOW_S) if ref.size and est.size else (
            (1.0, 1.0, 1.0) if ref.size == est.size == 0 else (0.0, 0.0, 0.0))
        out[c] = (f, p, r, int(ref.size))
        hits += r * ref.size
        n_ref += ref.size
        n_est += est.size
    p = hits / n_est if n_est else 0.0
    r = hits / n_ref if n_ref else 0.0
    out["all"] = (2 * p * r / (p + r) if p + r else 0.0, p, r, n_ref)
    return out
