"""Audio → drum part: the steps of the transcription, in order.

    part = transcribe(samples, sample_rate)      # a DrumPart: hits (seconds, GM notes, velocities), beats
    part = transcribe_file(Path("song.wav"), Path("drums.mid"))   # decoded, transcribed, written

1. the band spectrogram, whole and its percussive part (spectrum.py), 2. the onset network's activation of
each drum class at every frame (network.py), 3. hits from the activations with their notes and velocities
(hits.py), 4. the beats and the bar (beats.py), 5. the MIDI file (smf.py).
"""

from __future__ import annotations

import hashlib
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import signal
from tqdm import tqdm

from mvrender.errors import AudioError
from mvrender.transcribe import beats as beat_tracking
from mvrender.transcribe import hits as hit_picking
from mvrender.transcribe import smf
from mvrender.transcribe.network import CLASSES, Ensemble, features, weights_digest
from mvrender.transcribe.spectrum import HOP, SAMPLE_RATE, BandSpectrogram
from mvrender.video.onsets import detect_onsets

METHOD = "net-2"          # named in every transcription's MIDI file: a new method makes old caches stale
SILENCE_DBFS = -60.0      # audio whose peak is below this has nothing to transcribe
# how much each class's onsets count when the beats are tracked (kick and snare carry the beat)
BEAT_WEIGHTS = np.array([1.0 if name in ("kick", "snare") else 0.2 for name, _ in CLASSES])
SNAP_BEFORE_S, SNAP_AFTER_S = 0.03, 0.015  # a hit moves onto a sound's start this far before/after it


@dataclass(frozen=True)
class DrumPart:
    """A transcription. times_s (N,) float64 ascending; notes (N,) int GM drum notes; velocities (N,) int
    1..127; beats (B,) float64 seconds; phase: beats[phase::4] start the bars; duration_s of the audio."""

    times_s: np.ndarray
    notes: np.ndarray
    velocities: np.ndarray
    beats: np.ndarray
    phase: int
    duration_s: float

    @property
    def bpm(self) -> float:
        return 60.0 / float(np.median(np.diff(self.beats))) if self.beats.size >= 2 else 0.0

    def counts(self) -> dict[int, int]:
        return dict(sorted(Counter(int(n) for n in self.notes).items()))


def transcribe(samples: np.ndarray, sample_rate: int = SAMPLE_RATE, progress: tqdm | None = None) -> DrumPart:
    """The drum part of ``samples`` (N,) float mono at ``sample_rate`` Hz (another rate than 44.1 kHz is
    resampled to it first).
    ``progress`` is advanced by the frames of the spectrogram, then by the frames the network has read."""
    x = np.nan_to_num(np.asarray(samples, dtype=np.float32))
    if int(sample_rate) != SAMPLE_RATE:     # the bands and the network are made for 44.1 kHz
        g = math.gcd(SAMPLE_RATE, int(sample_rate))
        x = signal.resample_poly(x, SAMPLE_RATE // g, int(sample_rate) // g).astype(np.float32)
    step = progress.update if progress is not None else None
    bands = BandSpectrogram.of(x, SAMPLE_RATE, progress=step)
    frame_s = bands.hop / bands.sample_rate
    net = Ensemble.load()
    act = net.activations(features(bands.v, bands.raw), progress=step)
    hits = hit_picking.pick_hits(act, net.thresholds)
    rise = hit_picking.flux(bands.raw, hits[:, 0])
    notes, vel = hit_picking.notes(hits, rise), hit_picking.velocities(hits, rise)
    times = snap(hits[:, 0] * frame_s, detect_onsets(x, SAMPLE_RATE))
    order = np.argsort(times, kind="stable")          # snapping may swap two hits a few ms apart
    times, notes, vel = times[order], notes[order], vel[order]
    beats = beat_tracking.track_beats(beat_tracking.envelope(act.T, BEAT_WEIGHTS), frame_s)
    beats = beats[beats > 0.0]
    phase = beat_tracking.bar_phase(beats, times[notes == CLASSES[0][1][0]])
    return DrumPart(times_s=times, notes=notes, velocities=vel, beats=beats, phase=phase,
                    duration_s=x.size / float(SAMPLE_RATE))


def snap(times: np.ndarray, onsets: np.ndarray, before_s: float = SNAP_BEFORE_S,
         after_s: float = SNAP_AFTER_S) -> np.ndarray:
    """``times`` (N,) s moved onto the nearest of ``onsets`` (sample-accurate sound starts, ascending)
    within [t - before_s, t + after_s]; a time with none there stays. The activations' frames are 10 ms
    apart and a hi-hat's activation peaks late: the broadband onset is where its sound starts."""
    t = np.asarray(times, dtype=np.float64)
    if not onsets.size or not t.size:
        return t
    i = np.clip(np.searchsorted(onsets, t), 1, onsets.size - 1) if onsets.size > 1 else np.zeros(t.size, int)
    cands = np.stack([onsets[np.maximum(i - 1, 0)], onsets[i]])
    d = cands - t[None, :]
    ok = (d >= -before_s) & (d <= after_s)
    best = np.where(ok, np.abs(d), np.inf).argmin(axis=0)
    pick = cands[best, np.arange(t.size)]
    return np.where(ok.any(axis=0), pick, t)


def audio_digest(path: Path) -> str:
    """sha256 of the audio file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def source_text(path: Path) -> str:
    """What a transcription of ``path`` records as its source: the method, the first 12 hex digits of
    its weights' sha256 (retrained weights make old transcriptions stale too) and the audio's sha256."""
    return f"{METHOD} {weights_digest()[:12]} of {Path(path).name} sha256 {audio_digest(path)}"


def transcribe_file(audio: Path, output: Path, quiet: bool = False) -> DrumPart:
    """Decode ``audio`` (any format the bundled ffmpeg reads), transcribe it and write ``output`` (a MIDI
    file, atomically). AudioError (nothing written) for audio that will not decode, is silent or holds no
    drum hit."""
    from mvrender.video.ffmpeg import decode_audio

    x = decode_audio(audio, SAMPLE_RATE, 1)
    peak = float(np.max(np.abs(x))) if x.size else 0.0
    if peak <= 10 ** (SILENCE_DBFS / 20):
        db = 20 * np.log10(max(peak, 1e-12))
        raise AudioError(f"is silent (peak {db:.0f} dBFS): no drums to transcribe", path=audio)
    n_frames = 1 + x.size // HOP
    with tqdm(total=2 * n_frames, desc=f"transcribing {Path(audio).name}", unit="step",
              disable=quiet, leave=False) as bar:
        part = transcribe(x, SAMPLE_RATE, progress=bar)
    if part.times_s.size == 0:
        raise AudioError("no drum hits found in it", path=audio)
    smf.write_drums(output, part.times_s, part.notes, part.velocities, part.beats, part.phase,
                    part.duration_s, source_text(audio))
    return part



