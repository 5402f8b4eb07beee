"""`mvrender studio`'s bad input: one line naming the file or the field, exit code 2, nothing served."""

from __future__ import annotations

import socket

import pytest

from mvrender.cli import main
from tests.studio.conftest import SONG


def _refused(capsys, *args) -> str:
    assert main(["studio", *map(str, args)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("mvrender: error: ")
    return err


def test_a_missing_song_or_an_unknown_kit_is_one_line(capsys, tmp_path):
    assert "missing.mid" in _refused(capsys, tmp_path / "missing.mid", "--port", "0")
    err = _refused(capsys, SONG, "--kit", "nope", "--port", "0")
    assert "no such kit" in err and "rock" in err


def test_a_bad_config_value_is_refused_before_serving(capsys):
    err = _refused(capsys, SONG, "--set", "camera.fov=500", "--port", "0")
    assert err.endswith("camera.fov: 500 is out of range 1..179")


@pytest.mark.parametrize("port", ["taken", "-1"])
def test_a_port_it_cannot_listen_on_is_refused(capsys, port):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        number = s.getsockname()[1] if port == "taken" else int(port)
        err = _refused(capsys, SONG, "--port", number)
    assert "--port" in err and str(number) in err


def test_a_save_dir_that_is_a_file_is_refused(capsys, tmp_path):
    f = tmp_path / "f"
    f.write_text("")
    err = _refused(capsys, SONG, "--port", "0", "--save-dir", f)
    assert err == f"mvrender: error: {f}: --save-dir: is a file; the save dir must be a folder"
