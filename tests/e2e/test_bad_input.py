"""Bad input as a hostile user tries it: every case gets one line on stderr naming the file and the field,
exit code 2, and leaves nothing behind. Through the CLI's own entry point (in-process, so each case
costs milliseconds; test_cli.py runs the installed command as a subprocess)."""

from pathlib import Path

import pytest

from mvrender.cli import main

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
DEMO_EXR = REPO / "tests" / "golden" / "jazz_kickcam.exr"


def _fails(capsys, *args, needle: str):
    """Run the CLI; it must exit 2 with one line on stderr that contains ``needle``."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("mvrender: error: "), err
    assert "Traceback" not in err
    assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("fps", ["100000", "1e6", "nan", "inf", "0", "-1", "1"])
def test_motion_fps_is_bounded_like_render(capsys, tmp_path, fps):
    out = tmp_path / "m.npz"
    _fails(capsys, "motion", DEMO_MID, f"--fps={fps}", "-o", out, needle="--fps: ")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_motion_times_that_would_not_fit_in_memory_are_refused_before_computing(capsys, tmp_path):
    from mvrender.pipeline import MOTION_BYTES_PER_SAMPLE, _available_memory

    n = int(_available_memory() / MOTION_BYTES_PER_SAMPLE) + 1   # twice the limit: half the memory
    times = tmp_path / "t.txt"
    times.write_text("1.0\n" * n)
    _fails(capsys, "motion", DEMO_MID, "--times", times, "-o", tmp_path / "m.npz",
           needle=f"{times}: {n:,} samples would need about")


def test_motion_output_must_be_npz(capsys, tmp_path):
    out = tmp_path / "m.txt"
    _fails(capsys, "motion", DEMO_MID, "-o", out, needle="-o: a Motion is written as .npz, got .txt")
    assert not out.exists()


@pytest.mark.parametrize("value", ["nan", "-1"])
def test_compare_tolerance_must_be_a_number(capsys, value):
    _fails(capsys, "compare", DEMO_EXR, DEMO_EXR, f"--tolerance={value}", needle="--tolerance: ")


def test_a_nan_in_a_kit_is_refused_with_its_key(capsys, tmp_path):
    kit = tmp_path / "nan.toml"
    text = (REPO / "kits" / "rock.toml").read_text()
    assert "position = [0.0, 0.14]" in text
    kit.write_text(text.replace("position = [0.0, 0.14]", "position = [nan, 0.14]"))
    (tmp_path / "notemap-gm.toml").write_text((REPO / "kits" / "notemap-gm.toml").read_text())
    _fails(capsys, "check", DEMO_MID, "--kit", kit,
           needle=f"{kit}: throne.position.0: nan is not a finite number")


def test_a_nan_in_a_config_is_refused(capsys, tmp_path):
    _fails(capsys, "still", DEMO_MID, "--time", "1", "-o", tmp_path / "s.png", "--set", "camera.fov=inf",
           needle="camera.fov: inf is not a finite number")
    assert not list(tmp_path.iterdir())


def test_a_work_dir_that_is_a_file(capsys, tmp_path):
    blocker = tmp_path / "frames"
    blocker.write_text("mine")
    _fails(capsys, "render", DEMO_MID, "--work-dir", blocker, "-o", tmp_path / "o.mp4", "--frames", "0:2",
           "--quiet", needle=f"{blocker}: --work-dir: is a file")
    assert blocker.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["frames"]


@pytest.mark.parametrize("where", ["/proc/mvrender-test.mp4", "{tmp}/a-file/x.mp4"])
def test_an_unwritable_output_is_found_before_rendering(capsys, tmp_path, where):
    (tmp_path / "a-file").write_text("")
    out = where.format(tmp=tmp_path)
    _fails(capsys, "render", DEMO_MID, "-o", out, "--frames", "0:2", "--quiet",
           needle=f"{out}: -o: cannot write")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]   # no work dir, no frames


def test_set_under_a_value_names_set_and_the_file(capsys, tmp_path):
    _fails(capsys, "still", DEMO_MID, "--time", "1", "-o", tmp_path / "s.png", "--set", "render.width.x=3",
           needle="configs/preview.toml: --set: render.width.x: render.width is 640, not a table")


def test_audio_shorter_than_the_drums_says_what_is_lost(capsys, tmp_path):
    import wave

    import numpy as np

    short = tmp_path / "short.wav"
    with wave.open(str(short), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(44100)
        w.writeframes(np.zeros(44100 * 5, dtype="<i2").tobytes())
    lost = (f"{short}: the audio ends at 5.00 s, 10.00 s before the last drum hit: the video ends with it, "
            "and 83 of the 118 hits are not in it")
    with pytest.warns(RuntimeWarning) as caught:
        rc = main(["render", str(DEMO_MID), "--audio", str(short), "-o", str(tmp_path / "s.mp4"), "--frames",
                   "0:2", "--config", "draft", "--set", "render.width=32", "--set", "render.height=18",
                   "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert lost in [str(w.message) for w in caught]


def test_a_huge_audio_offset_renders_the_frames_asked_for_without_materialising_the_rest(capsys, tmp_path):
    from mvrender.video.mux import probe_video

    out = tmp_path / "late.mp4"
    rc = main(["render", str(DEMO_MID), "--audio", str(REPO / "demo" / "demo.wav"), "--audio-offset", "1e9",
               "-o", str(out), "--frames", "0:3", "--config", "draft", "--set", "render.width=32", "--set",
               "render.height=18", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    info = probe_video(out)
    assert info.n_frames == 3 and info.has_audio   # the audio starts long after these frames: silence


def test_a_whole_video_too_long_to_hold_is_refused(capsys, tmp_path):
    _fails(capsys, "render", DEMO_MID, "--audio", REPO / "demo" / "demo.wav", "--audio-offset", "1e9", "-o",
           tmp_path / "late.mp4", "--config", "draft", "--quiet", needle="frames would need about")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("old,new,field", [
    ('note_map = "notemap-gm.toml"', 'note_map = "../../../../etc/passwd"', "note_map"),
    ('note_map = "notemap-gm.toml"', 'note_map = "/etc/passwd"', "note_map"),
    ('kind = "snare"', 'kind = "snare"\nmesh = "/etc/hostname"', "pieces.snare.mesh"),
    ('front_head = "logo-rock.png"', 'front_head = "../../../../etc/hostname"', "pieces.kick.front_head"),
])
def test_a_kit_cannot_name_files_outside_its_folder(capsys, tmp_path, old, new, field):
    text = (REPO / "kits" / "rock.toml").read_text()
    assert old in text
    kit = tmp_path / "rock.toml"
    kit.write_text(text.replace(old, new, 1))
    cmd = ("still", DEMO_MID, "--time", "1", "-o", tmp_path / "s.png", "--kit", kit, "--config", "draft",
           "--set", "render.width=32", "--set", "render.height=18")
    line = _fails(capsys, *cmd, needle=f"{kit}: {field}: ")
    assert "must be a file in the kit's own folder" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rock.toml"]


def test_a_copy_of_a_shipped_kit_alone_elsewhere_still_loads(capsys, tmp_path):
    kit = tmp_path / "rock.toml"
    kit.write_text((REPO / "kits" / "rock.toml").read_text())   # its note map and logo are not copied
    capsys.readouterr()
    assert main(["check", str(DEMO_MID), "--kit", str(kit)]) == 0, capsys.readouterr().err
