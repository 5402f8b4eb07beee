"""Shared pieces of the export tests: a tiny drum part, the real clients (Blender, the Khronos validator)
found where ``make setup`` installs them (.ci/ensure-blender, .ci/ensure-gltf-validator)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
BLENDER_PYTHON = Path(os.environ.get("MVRENDER_BLENDER_PYTHON", ROOT / ".venv/blender/bin/python"))
VALIDATOR_DIR = Path(os.environ.get("MVRENDER_GLTF_VALIDATOR", ROOT / ".venv/gltf-validator"))
# ours (x, y, z; +Y up) → Blender's world (x, -z, y; +Z up), as its importers convert
BLENDER_FROM_OURS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def tiny_midi(path: Path) -> Path:
    """Two bars at 120 bpm of kick, snare, hi-hats (closed, open, pedal), toms, crash and ride: every
    limb moves and most moving parts do."""
    import mido

    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    tr.append(mido.MetaMessage("set_tempo", tempo=500000, time=0))
    seq = [(36, 0), (42, 0), (38, 240), (42, 0), (36, 240), (46, 0), (38, 240), (49, 0), (48, 240),
           (51, 240), (44, 240), (38, 0), (45, 240), (43, 240), (36, 0), (49, 0), (51, 360), (38, 120)]
    for note, dt in seq:
        tr.append(mido.Message("note_on", channel=9, note=note, velocity=100, time=dt))
        tr.append(mido.Message("note_off", channel=9, note=note, velocity=0, time=0))
    mid.tracks.append(tr)
    mid.save(path)
    return path


def groove_midi(path: Path) -> Path:
    """Twelve bars at 150 bpm: eighth-note hi-hats, kick and snare, a crash every four bars after a
    tom fill; the director cuts it into four shots."""
    import mido

    q = 480
    notes = []
    for bar in range(12):
        for beat in range(4):
            t = (bar * 4 + beat) * q
            if bar % 4 == 3 and beat >= 2:
                notes += [(t + k * q // 4, n) for k, n in enumerate((48, 45, 43, 41))]
                continue
            notes += [(t, 42), (t + q // 2, 42), (t, 36 if beat % 2 == 0 else 38)]
            if beat == 0 and bar % 4 == 0:
                notes.append((t, 49))
    mid = mido.MidiFile(ticks_per_beat=q)
    tr = mido.MidiTrack()
    tr.append(mido.MetaMessage("set_tempo", tempo=400000, time=0))
    now = 0
    for t, n in sorted(notes):
        tr.append(mido.Message("note_on", channel=9, note=n, velocity=100, time=t - now))
        tr.append(mido.Message("note_off", channel=9, note=n, velocity=0, time=0))
        now = t
    mid.tracks.append(tr)
    mid.save(path)
    return path


@pytest.fixture(scope="session")
def midi(tmp_path_factory) -> Path:
    return tiny_midi(tmp_path_factory.mktemp("export") / "tiny.mid")


@pytest.fixture(scope="session")
def exports(tmp_path_factory, midi) -> dict:
    """The tiny part exported once per format, as the tests read them: {suffix: (path, ExportResult)}.
    glTF at the default 60 fps; USD at 24 fps with a user's audio; BVH at 24 fps without audio."""
    from mvrender.pipeline import Request, export

    d = tmp_path_factory.mktemp("exports")
    song_audio = d / "song.wav"
    out = {".glb": export(Request(midi=midi, output=d / "perf.glb"), fps=60.0)}
    (d / "perf.wav").rename(song_audio)
    out[".usda"] = export(Request(midi=midi, output=d / "perf.usda", audio=song_audio), fps=24.0)
    out[".bvh"] = export(Request(midi=midi, output=d / "perf.bvh", no_audio=True), fps=24.0)
    return {k: (r.output, r) for k, r in out.items()}


def validate_gltf(path: Path) -> dict:
    """The Khronos validator's report of ``path`` (its issues: numErrors, numWarnings, messages)."""
    if not (VALIDATOR_DIR / "node_modules" / "gltf-validator").is_dir():
        pytest.fail(f"the glTF validator is not installed in {VALIDATOR_DIR}: run make setup")
    r = subprocess.run(["node", str(HERE / "gltf_validate.js"), str(VALIDATOR_DIR), str(path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def blender_probe(fmt: str, path: Path, fps: float, times, objects=(), bone_tails=(), meshes=None) -> dict:
    """Import ``path`` into Blender (a subprocess of the bpy venv: its numpy and USD are its own) and
    read where ``objects`` and the bones' tails are at ``times``; see blender_probe.py."""
    if not BLENDER_PYTHON.exists():
        pytest.fail(f"Blender (bpy) is not installed at {BLENDER_PYTHON}: run make setup")
    query = path.with_name(path.name + ".query.json")
    out = path.with_name(path.name + ".probe.json")
    query.write_text(json.dumps({"times": [float(t) for t in times], "objects": list(objects),
                                 "bone_tails": [list(b) for b in bone_tails], "meshes": meshes}))
    r = subprocess.run([str(BLENDER_PYTHON), str(HERE / "blender_probe.py"), fmt, str(path), repr(float(fps)),
                        str(query), str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return json.loads(out.read_text())


def ours_from_blender(p) -> np.ndarray:
    """A Blender world point (3,) in our frame (+Y up)."""
    return BLENDER_FROM_OURS.T @ np.asarray(p, dtype=np.float64)
