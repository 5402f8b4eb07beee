"""A mistake in any user file reads the same way: one line naming the file, the key path, the value found
and what is allowed (mvrender.validation), whether it is a render config, a kit, a stage or a profile.

Kits and profiles through the CLI's entry point in-process (``mvrender check``: its argument parsing,
error printing and exit code); configs and stages, which only the render commands read, through their
loaders (the error the CLI prints, with its exit code); and one real ``python -m mvrender`` per kind.
"""

import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from mvrender.cli import main
from mvrender.config import load_config
from mvrender.errors import ConfigError, MvrenderError, SceneError
from mvrender.resources import data_dir
from mvrender.scene.stage import load_stage, stage_path

REPO = Path(__file__).resolve().parents[1]
DEMO_MID = REPO / "demo" / "demo.mid"


def _edited(source: Path, old: str, new: str) -> str:
    text = source.read_text()
    assert old in text, f"{old!r} is not in {source}"
    return text.replace(old, new, 1)


def _kit(tmp_path: Path, old: str, new: str) -> tuple[Path, list[str]]:
    """kits/rock.toml with one edit, and the arguments that load it."""
    path = tmp_path / "bad-kit.toml"
    path.write_text(_edited(data_dir("kits") / "rock.toml", old, new))
    (tmp_path / "notemap-gm.toml").write_text((data_dir("kits") / "notemap-gm.toml").read_text())
    return path, ["check", DEMO_MID, "--kit", path]


def _profile(tmp_path: Path, text: str) -> tuple[Path, list[str]]:
    path = tmp_path / "bad-profile.toml"
    path.write_text(text)
    return path, ["check", DEMO_MID, "--profile", path]


def _stage(tmp_path: Path, old: str, new: str) -> Path:
    """scenes/studio.toml with one edit."""
    path = tmp_path / "bad-stage.toml"
    path.write_text(_edited(data_dir("scenes") / "studio.toml", old, new))
    return path


def _config(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad-config.toml"
    path.write_text(text)
    return path


def _error_line(capsys, monkeypatch, args) -> str:
    """The CLI's one stderr line for ``args`` (it must exit 2)."""
    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)  # main() sets its own
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("mvrender: error: "), err
    return lines[0].removeprefix("mvrender: error: ")


def _raised_line(load, *args) -> str:
    """The one line ``load(*args)`` fails with (the CLI prints it and exits with its exit code, 2)."""
    with pytest.raises(MvrenderError) as err:
        load(*args)
    assert err.value.exit_code == 2 and "\n" not in str(err.value)
    return str(err.value)


def _pinned(line: str, path: Path, message: str) -> None:
    """``line`` is exactly ``<path>: <message>`` (``message`` a regex)."""
    assert re.fullmatch(re.escape(str(path)) + ": " + message, line), line


KIT_MISTAKES = [  # (old, new, the message after the file name)
    ("diameter = 0.3556", "diameter = 5.0",
     r"pieces\.snare\.diameter: 5\.0 is out of range > 0\.05 and < 1\.2"),
    ("diameter = 0.3556", 'diameter = "big"', r"pieces\.snare\.diameter: 'big' is not a number"),
    ('kind = "snare"', 'kind = "snare"\ncolor = "#ffffff"',
     r"pieces\.snare\.color: unknown key \(allowed: alpha_max, bell, beta, colour, depth, diameter, eta, "
     r"finish, front_head, head, kind, material, mesh, open_gap, position, reso_head, stand, tilt\)"),
    ('kind = "snare"', 'kind = "drum"',
     r"pieces\.snare\.kind: 'drum' is not allowed \(allowed: 'kick', 'snare', 'tom', 'floortom', 'hihat', "
     r"'cymbal' or 'cowbell'\)"),
    ("position = [-0.16, 0.725, -0.32]", "position = [-0.16, 0.725]",
     r"pieces\.snare\.position: \[-0\.16, 0\.725\] has too few elements \(must have 3\)"),
    ("height = 0.56", "height = 2", r"throne\.height: 2 is out of range > 0\.3 and < 0\.9"),
    ("stand = false", "stand = 'maybe'", r"pieces\.tom1\.stand: 'maybe' is not true or false"),
    ('name = "rock"', 'nome = "rock"', r"name: required key is missing"),
]


@pytest.mark.parametrize("old,new,message", KIT_MISTAKES)
def test_kit_mistakes(tmp_path, capsys, monkeypatch, old, new, message):
    path, args = _kit(tmp_path, old, new)
    _pinned(_error_line(capsys, monkeypatch, args), path, message)


# A stage has no field with a fixed set of choices: a table where a number goes and a missing key instead.
STAGE_MISTAKES = [
    ("distance = 2.6", "distance = 0.1", r"backdrop\.distance: 0\.1 is out of range > 0\.5"),
    ("environment = 0.035", "environment = -1", r"environment: -1 is out of range >= 0"),
    ("radiance = 7.0", "radiance = 'x'", r"lights\.0\.radiance: 'x' is not a number"),
    ('name = "key"', 'name = "key"\nfoo = 1',
     r"lights\.0\.foo: unknown key \(allowed: colour, name, position, radiance, size, target\)"),
    ("[backdrop]", "[backdrop]\nfoo = 1",
     r"backdrop\.foo: unknown key \(allowed: distance, fold_depth, folds, height, material, width\)"),
    ("size = [14.0, 14.0]", "size = [14.0]", r"floor\.size: \[14\.0\] has too few elements \(must have 2\)"),
    ("size = [1.6, 1.6]", "size = [1.6, 1.6, 1]", r"lights\.0\.size: \[1\.6, 1\.6, 1\] must have 2 elements"),
    ("environment = 0.035", "environment = { a = 1 }", r"environment: a table is not a number"),
    ('name = "key"\n', "", r"lights\.0\.name: required key is missing"),
]


@pytest.mark.parametrize("old,new,message", STAGE_MISTAKES)
def test_stage_mistakes(tmp_path, old, new, message):
    path = _stage(tmp_path, old, new)
    _pinned(_raised_line(load_stage, path), path, message)


# A profile has no arrays: its dict keys and values (grip, elasticity) are checked instead.
PROFILE_MISTAKES = [
    ("[profile]\nstroke_height = 0.9\n", r"profile\.stroke_height: 0\.9 is out of range 0\.05\.\.0\.6"),
    ("[profile.params]\ndelta = 1\n", r"profile\.params\.delta: 1 is out of range > 0 and < 1"),
    ("[profile.elasticity]\nRIDE = 1.5\n", r"profile\.elasticity\.RIDE: 1\.5 is out of range 0\.\.1"),
    ('[profile.body]\nheight = "tall"\n', r"profile\.body\.height: 'tall' is not a number"),
    ("[profile]\nbody = 5\n", r"profile\.body: 5 is not a table"),
    ("[profile]\nfoo = 1\n",
     r"profile\.foo: unknown key \(allowed: body, description, elasticity, grip, hands, kit, looks, params, "
     r"stroke_height\)"),
    ('[profile]\nhands = "best"\n',
     r"profile\.hands: 'best' is not allowed \(allowed: 'simple', 'pairwise' or 'optimal'\)"),
    ('[profile]\ngrip = { X = "matched" }\n',
     r"profile\.grip\.X: 'X' is not allowed \(allowed: 'L' or 'R'\)"),
    ('description = "no table"\n', r"profile: required key is missing"),
]


@pytest.mark.parametrize("text,message", PROFILE_MISTAKES)
def test_profile_mistakes(tmp_path, capsys, monkeypatch, text, message):
    path, args = _profile(tmp_path, text)
    _pinned(_error_line(capsys, monkeypatch, args), path, message)


# The same mistake in a config (strict: TOML arrays become tuples) and in a kit (lax) reads the same.
SAME = [  # (config text, kit edit, the message after the key path)
    ("[camera]\ntarget = [1, 2]\n", ("position = [-0.16, 0.725, -0.32]", "position = [1, 2]"),
     "[1, 2] has too few elements (must have 3)"),
    ("[camera]\ntarget = [1, 2, 3, 4]\n", ("position = [-0.16, 0.725, -0.32]", "position = [1, 2, 3, 4]"),
     "[1, 2, 3, 4] must have 3 elements"),
    ('[render]\nexposure = "x"\n', ("delta = 0.10", 'delta = "x"'), "'x' is not a number"),
    ('[output]\nexr = "maybe"\n', ("stand = false", 'stand = "maybe"'), "'maybe' is not true or false"),
    ("[render]\nmotion_blur = 2\n", ("el = 0.6", "el = 2"), "2 is out of range 0..1"),
    ("camera = 5\n", ('name = "rock"', 'notes = 5\nname = "rock"'), "5 is not a table"),
    ("name = 5\n", ('name = "rock"', "name = 5"), "5 is not a string"),
    ("[render]\nmotion_blur = { a = 1 }\n", ("delta = 0.10", "delta = { a = 1 }"),
     "a table is not a number"),
]


@pytest.mark.parametrize("config_text,kit_edit,message", SAME)
def test_a_mistake_reads_the_same_in_a_config_and_a_kit(tmp_path, capsys, monkeypatch, config_text, kit_edit,
                                                        message):
    config = _config(tmp_path, config_text)
    in_config = _raised_line(load_config, config)
    kit, args = _kit(tmp_path, *kit_edit)
    in_kit = _error_line(capsys, monkeypatch, args)
    for line, path in ((in_config, config), (in_kit, kit)):
        _pinned(line, path, r"[A-Za-z0-9_.]+: " + re.escape(message))


@pytest.mark.parametrize("config_text,kit_edit,message", [
    ('[render]\ntonemap = "aces"\n', ('zone = "rim"', 'zone = "aces"'),
     r"'aces' is not allowed \(allowed: '[a-z]+'(, '[a-z]+')* or '[a-z]+'\)"),
    ("[render]\nwidht = 640\n", ("[params]", "[params]\nwidht = 640"),
     r"unknown key \(allowed: [a-z_]+(, [a-z_]+)+\)"),
])
def test_choices_and_unknown_keys_read_alike_in_a_config_and_a_kit(tmp_path, capsys, monkeypatch, config_text,
                                                                   kit_edit, message):
    config = _config(tmp_path, config_text)
    _pinned(_raised_line(load_config, config), config, r"[a-z_.]+: " + message)
    kit, args = _kit(tmp_path, *kit_edit)
    _pinned(_error_line(capsys, monkeypatch, args), kit, r"[A-Za-z_.]+: " + message)


def test_set_overrides_keep_their_messages():
    with pytest.raises(ConfigError) as err:
        load_config("preview", ["camera.target=[1,2]"])
    assert str(err.value) == ("configs/preview.toml (with --set): "
                              "camera.target: [1, 2] has too few elements (must have 3)")
    with pytest.raises(ConfigError, match=r"^--set: expected KEY=VALUE, got 'camera\.fov'$"):
        load_config("preview", ["camera.fov"])
    under_a_value = r"^configs/preview\.toml: --set: camera\.fov\.x: camera\.fov is 30, not a table$"
    with pytest.raises(ConfigError, match=under_a_value):
        load_config("preview", ["camera.fov=30", "camera.fov.x=1"])


def _still(tmp_path: Path, config: Path) -> list:
    return ["still", DEMO_MID, "--time", "1", "-o", tmp_path / "x.png", "--config", config]


@pytest.mark.parametrize("kind", ["kit", "profile", "stage", "config"])
def test_the_real_command_prints_one_line_and_exits_2(tmp_path, kind):
    if kind == "stage":
        path = _stage(tmp_path, "size = [14.0, 14.0]", "size = [14.0]")
        args = _still(tmp_path, _config(tmp_path, f'stage = "{path.as_posix()}"\n'))
    elif kind == "config":
        path = _config(tmp_path, "[render]\nspp = 0\n")
        args = _still(tmp_path, path)
    else:
        path, args = {"kit": lambda: _kit(tmp_path, "diameter = 0.3556", "diameter = 5.0"),
                      "profile": lambda: _profile(tmp_path, '[profile]\nhands = "best"\n')}[kind]()
    r = subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                       cwd=REPO, timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.splitlines()) == 1, r.stderr
    assert r.stderr.startswith(f"mvrender: error: {path}: "), r.stderr
    assert not (tmp_path / "x.png").exists()


def test_stage_path_is_the_file_a_stage_name_stands_for(tmp_path):
    assert stage_path("studio") == data_dir("scenes") / "studio.toml"
    assert stage_path(tmp_path / "mine.toml") == tmp_path / "mine.toml"
    with pytest.raises(SceneError, match=r"nope\.toml: no such stage \(known: .*studio"):
        stage_path("nope")
