"""Drum transcription measured on audio nobody here synthesised: a held-out Groove MIDI performance played
by FluidSynth (tests/transcribe/groove.py), scored with mir_eval's onset F-measure (±50 ms) per class;
the MIDI file it writes (GM notes on channel 10, velocities, a tempo map on the real beats); bad input."""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from mvrender.animation.kit import load_kit
from mvrender.animation.midi import read_midi as _read_midi
from mvrender.cli import main
from mvrender.transcribe import network as nw
from mvrender.transcribe import transcribe_file
from tests.transcribe.groove import by_class, class_of, score

GM_DRUMS = {36, 38, 42, 44, 46, 50, 47, 43, 49, 51}


def read_midi(path: Path):
    kit = load_kit("rock")
    return _read_midi(path, kit.note_map, td11_overrides=kit.td11)


@pytest.fixture(scope="module")
def transcribed(gospel, tmp_path_factory):
    clip, wav = gospel
    out = tmp_path_factory.mktemp("tx") / "gospel.mid"
    return clip, transcribe_file(wav, out, quiet=True), out


GOSPEL_FLOORS = (("kick", 0.9), ("snare", 0.85), ("hihat", 0.7))


def test_held_out_groove_alone_f_measure(transcribed):
    """Measured 1.0 / 0.89 / 0.76 (kick / snare / hi-hat; the hi-hat's precision 1.0, its recall 0.61)
    with the networks `make setup` trains."""
    clip, part, _ = transcribed
    s = score(clip.reference, by_class(part))
    for c, floor in GOSPEL_FLOORS:
        assert s[c][0] >= floor, f"{c}: F {s[c][0]:.3f} (P {s[c][1]:.3f}, R {s[c][2]:.3f}) < {floor}"


def test_audio_at_48_khz_is_transcribed_as_at_44_1(transcribed, gospel):
    """transcribe() resamples another rate to the network's 44.1 kHz: the same floors, the same length."""
    from mvrender.transcribe import transcribe
    from mvrender.video.ffmpeg import decode_audio

    clip, part, _ = transcribed
    other = transcribe(decode_audio(gospel[1], 48000, 1), 48000)
    assert other.duration_s == pytest.approx(part.duration_s, abs=0.01)
    s = score(clip.reference, by_class(other))
    for c, floor in GOSPEL_FLOORS:
        assert s[c][0] >= floor, f"{c}: F {s[c][0]:.3f} (P {s[c][1]:.3f}, R {s[c][2]:.3f}) < {floor}"


def test_held_out_groove_with_accompaniment_f_measure(gospel_mixed, tmp_path):
    """With a Freedoom song's bass and chords under the drums; measured 1.0 / 0.88 / 0.83. No tom is
    played in this stretch, and the accompaniment's notes do not become toms."""
    clip, wav = gospel_mixed
    part = transcribe_file(wav, tmp_path / "m.mid", quiet=True)
    s = score(clip.reference, by_class(part))
    for c in ("kick", "snare", "hihat"):
        assert s[c][0] >= 0.75, f"{c}: F {s[c][0]:.3f} (P {s[c][1]:.3f}, R {s[c][2]:.3f})"
    assert np.isin(part.notes, [50, 47, 43]).sum() <= 3, part.counts()


def test_a_ride_pattern_is_played_on_the_ride(tmp_path):
    """15 s of the held-out bembe, whose time is kept on the ride (53 hits): measured F 0.76 for "other"
    (precision 0.84), 44 ride notes written."""
    from tests.transcribe.conftest import _need_fluidsynth
    from tests.transcribe.groove import groove_clip, render_clip

    _need_fluidsynth()
    clip = groove_clip("gmd_drummer1_session2_112_afrocuban-bembe_122_beat_4-4.mid", 20.0, 15.0)
    part = transcribe_file(render_clip(clip, tmp_path), tmp_path / "b.mid", quiet=True)
    s = score(clip.reference, by_class(part))
    assert s["other"][0] >= 0.6 and s["other"][1] >= 0.8, s["other"]
    assert part.counts().get(51, 0) >= 20, part.counts()


def test_the_beats_are_the_performance_s_beats(transcribed):
    """The tempo map's beats, as the animation reads them: the groove's 120 bpm (its file's tempo), each
    beat on one of the performance's kicks or snares (within 50 ms, nine in ten; measured: all)."""
    clip, part, out = transcribed
    midi = read_midi(out)
    beats = np.asarray(midi.beats)
    np.testing.assert_allclose(beats[np.searchsorted(beats, part.beats[0] - 1e-3):][: len(part.beats)],
                               part.beats, atol=0.002)
    beats = beats[(beats > 0.5) & (beats < clip.duration_s - 0.5)]
    assert 60 / np.median(np.diff(beats)) == pytest.approx(120.0, abs=1.5)
    hits = np.concatenate([clip.reference["kick"], clip.reference["snare"]])
    near = np.array([np.min(np.abs(hits - t)) for t in beats])
    assert np.mean(near < 0.05) >= 0.9, np.round(near, 3)


def test_the_midi_file_holds_the_hits_with_their_loudness(transcribed):
    """GM notes on channel 10 at the hits' times (to the millisecond), and velocities that follow the
    performance's: rank correlation with the played velocities of the kicks and snares matched."""
    clip, part, out = transcribed
    midi = read_midi(out)
    assert midi.drum_channel == 10 and set(e.note for e in midi.events) <= GM_DRUMS
    got = np.array(sorted(e.time_s for e in midi.events))
    np.testing.assert_allclose(got, np.sort(part.times_s), atol=0.0015)
    pairs = []
    for t, n, v in zip(part.times_s, part.notes, part.velocities):
        if n in (36, 38):
            ref = clip.notes[[class_of(m) == class_of(n) for m in clip.notes[:, 1]]]
            j = np.argmin(np.abs(ref[:, 0] - t))
            if abs(ref[j, 0] - t) < 0.03:
                pairs.append((v, ref[j, 2]))
    pairs = np.array(pairs)
    assert len(pairs) >= 60 and stats.spearmanr(pairs[:, 0], pairs[:, 1])[0] >= 0.5


def _wav(path: Path, samples: np.ndarray, sr: int = 44100) -> Path:
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(np.round(np.clip(samples, -1, 1) * 32767).astype("<i2").tobytes())
    return path


@pytest.mark.parametrize("case, message", [
    ("missing", "audio file not found"),
    ("not_audio", "cannot decode audio"),
    ("silent", "is silent"),
    ("empty", "empty"),
])
def test_bad_audio_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, case, message):
    src = tmp_path / f"{case}.wav"
    if case == "not_audio":
        src.write_text("this is not a sound\n" * 50)
    elif case == "silent":
        _wav(src, np.zeros(44100))
    elif case == "empty":
        src.write_bytes(b"")
    out = tmp_path / "out" / "drums.mid"
    assert main(["transcribe", str(src), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(src) in err and message in err, err
    assert not out.exists() and not any((tmp_path / "out").glob("*")) if (tmp_path / "out").exists() else True


def test_an_output_that_is_not_a_midi_file_is_refused(gospel, tmp_path, capsys):
    _, wav = gospel
    assert main(["transcribe", str(wav), "-o", str(tmp_path / "drums.txt"), "--quiet"]) == 2
    assert "must be a .mid file" in capsys.readouterr().err
    assert not (tmp_path / "drums.txt").exists()


def test_check_audio_reports_the_transcribed_part_and_writes_nothing(gospel, tmp_path, capsys, monkeypatch):
    _, wav = gospel
    monkeypatch.chdir(tmp_path)
    assert main(["check", "--audio", str(wav)]) == 0
    text = capsys.readouterr().out
    assert "no MIDI file given; checking the drums transcribed now" in text
    assert "BASS" in text and "SNARE" in text and "HIHATCLOSED" in text
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("case", ["missing", "broken"])
def test_missing_or_broken_weights_are_one_line_exit_2_and_write_nothing(gospel, tmp_path, capsys,
                                                                        monkeypatch, case):
    """A checkout whose `make setup` never trained the network (or a weights file cut short) is told how
    to make them, naming the file; nothing is written, not even into the work dir of a render."""
    _, wav = gospel
    weights = tmp_path / "network.npz"
    if case == "broken":
        weights.write_bytes(nw.WEIGHTS.read_bytes()[:5000])
    monkeypatch.setenv(nw.WEIGHTS_ENV, str(weights))
    out = tmp_path / "out" / "drums.mid"
    assert main(["transcribe", str(wav), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(weights) in err and "make setup" in err, err
    assert not out.exists()
    video = tmp_path / "song.mp4"
    assert main(["render", "--audio", str(wav), "-o", str(video), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(weights) in err, err
    assert not video.exists() and not any(p.suffix == ".mid" for p in tmp_path.rglob("*"))
