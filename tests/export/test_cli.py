"""`mvrender export` as a user runs it: the default frame rate, the audio beside the file, the BVH's and
the USD's timing; bad input gets one line naming the file or the field, exit 2, and nothing is written."""

from __future__ import annotations

import subprocess
import sys
import wave

import numpy as np
import pytest

from mvrender.errors import MvrenderError
from mvrender.pipeline import RING_OUT_S, Request, export, read_song


def mvrender(*args):
    return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def test_default_fps_is_60_and_the_synthesised_drums_go_beside_it(tmp_path, midi):
    out = tmp_path / "perf.bvh"
    r = mvrender("export", midi, "-o", out)
    assert r.returncode == 0, r.stderr
    song = read_song(Request(midi=midi))
    length = song.duration_s + RING_OUT_S
    frames = int(np.ceil(length * 60 - 1e-9))
    assert f"{frames} frames at 60 fps" in r.stdout
    with wave.open(str(tmp_path / "perf.wav")) as w:
        assert w.getnframes() / w.getframerate() == pytest.approx(length, abs=1 / 60)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["perf.bvh", "perf.wav"]
    assert f"Frames: {frames}\nFrame Time: {1 / 60:.8f}" in out.read_text()


def test_the_users_audio_is_copied_beside_the_usd_and_named_in_it(exports, midi):
    from pxr import Usd, UsdMedia, UsdSkel

    from mvrender.scene.human import load_asset

    out, res = exports[".usda"]
    assert res.audio == out.with_name("perf.wav")
    assert res.audio.read_bytes() == out.with_name("song.wav").read_bytes()
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == 24.0 and stage.GetEndTimeCode() == res.frames - 1
    sound = UsdMedia.SpatialAudio(stage.GetPrimAtPath("/performance/audio"))
    assert sound.GetFilePathAttr().Get().path == "perf.wav"
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/performance/human/skeleton"))
    partial = int(np.sum(load_asset()["bone_twist"] < 1.0))      # the skin bones with a share of a twist
    joints = read_song(Request(midi=midi)).library.skeleton.names
    assert len(skel.GetJointsAttr().Get()) == len(joints) + partial
    times = stage.GetPrimAtPath("/performance/stick_R").GetAttribute("xformOp:transform").GetTimeSamples()
    assert len(times) == res.keys and times[0] == 0.0


def test_the_usd_keeps_the_base_colour_textures_beside_it(exports):
    """A finish's or a front head's image is a UsdUVTexture of a PNG in ``<stem>.textures/``, read at the
    meshes' ``st`` (flipped to USD's bottom-left origin), as the glTF embeds it."""
    from PIL import Image
    from pxr import Usd, UsdGeom, UsdShade

    out, _ = exports[".usda"]
    stage = Usd.Stage.Open(str(out))
    textured = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdShade.Shader) and UsdShade.Shader(prim).GetIdAttr().Get() == "UsdUVTexture":
            file = UsdShade.Shader(prim).GetInput("file").Get().path
            textured[str(prim.GetParent().GetPath())] = file
    assert textured, "no textured material"
    for material, file in textured.items():
        assert file.startswith("perf.textures/") and file.endswith(".png")
        image = np.asarray(Image.open(out.parent / file))
        assert image.ndim == 3 and image.shape[2] == 3 and image.std() > 1.0, file   # not a flat colour
        surface = UsdShade.Shader(stage.GetPrimAtPath(f"{material}/surface"))
        source = surface.GetInput("diffuseColor").GetConnectedSources()[0][0]
        assert source.source.GetPrim().GetAttribute("info:id").Get() == "UsdUVTexture"
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
              and str(UsdShade.MaterialBindingAPI(p).ComputeBoundMaterial()[0].GetPath()) in textured]
    assert meshes
    for mesh in meshes:
        st = np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get())
        assert st.shape == (len(mesh.GetPointsAttr().Get()), 2) and np.isfinite(st).all()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]        # no temp folder left
    assert (out.parent / "perf.textures").stat().st_mode & 0o055       # readable by others, as any file


def test_the_bvh_has_a_frame_per_frame_time_and_every_joint(exports, midi):
    out, res = exports[".bvh"]
    text = out.read_text()
    song = read_song(Request(midi=midi))
    assert f"Frames: {res.frames}\nFrame Time: {1 / 24:.8f}" in text
    joints = [line.split()[1] for line in text.splitlines() if line.strip().startswith(("ROOT", "JOINT"))]
    assert joints == list(song.library.skeleton.names)
    rows = text.split("Frame Time:")[1].splitlines()[1:]
    assert len(rows) == res.frames and all(len(r.split()) == 6 + 3 * (len(joints) - 1) for r in rows)


@pytest.mark.parametrize("args,needle", [
    (["-o", "{d}/perf.obj"], "-o: exports are written as .glb"),
    (["-o", "{d}/perf.glb", "--fps", "0"], "--fps: 0 is out of range"),
    (["-o", "{d}/perf.glb", "--fps", "nan"], "--fps: nan is out of range"),
    (["-o", "{d}/perf.glb", "--kit", "nosuch"], "no such kit"),
    (["-o", "{d}/perf.glb", "--audio", "{d}/missing.wav"], "missing.wav"),
    (["-o", "{d}/perf.usda", "--config", "nosuch"], "nosuch"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_is_written(tmp_path, midi, args, needle, capsys):
    from mvrender.cli import main

    d = tmp_path / "out"
    d.mkdir()
    assert main(["export", str(midi), *[a.format(d=d) for a in args]]) == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and line.startswith("mvrender: error: ") and needle in line, line
    assert list(d.iterdir()) == []


def test_a_folder_or_a_missing_midi_is_refused(tmp_path, midi):
    (tmp_path / "perf.glb").mkdir()
    with pytest.raises(MvrenderError, match="perf.glb: -o: is a folder"):
        export(Request(midi=midi, output=tmp_path / "perf.glb"))
    r = mvrender("export", tmp_path / "none.mid", "-o", tmp_path / "x.glb")      # the command itself
    assert r.returncode == 2 and "none.mid" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.glb").exists()


def test_a_failed_write_leaves_no_partial_files(tmp_path, midi, monkeypatch):
    import mvrender.export.gltf as gltf

    def broken(self, path):
        with open(path, "wb") as f:
            f.write(b"glTF half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(gltf.g.GLTF2, "save_binary", broken)
    with pytest.raises(OSError, match="No space"):
        export(Request(midi=midi, output=tmp_path / "perf.glb"), fps=10.0)
    assert list(tmp_path.iterdir()) == []          # neither the file, nor its audio, nor a temp


def test_usd_without_usd_core_is_one_line_naming_the_extra(tmp_path, midi, monkeypatch):
    monkeypatch.setitem(sys.modules, "pxr", None)          # as if usd-core were not installed
    with pytest.raises(MvrenderError, match=r"-o: USD export needs usd-core: pip install 'mvrender\[export"):
        export(Request(midi=midi, output=tmp_path / "perf.usda"))
    assert list(tmp_path.iterdir()) == []
