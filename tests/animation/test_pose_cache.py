"""Solved pose libraries of a user's kit: kept in the cache under the kit's content, never written over the
shipped poses/; a piece out of reach is refused. Through the real CLI, with the cache in a temporary
folder."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
SNARE = "position = [-0.16, 0.725, -0.32]"


def _mvrender(*args, cache: Path):
    env = {**os.environ, "MVRENDER_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=600)


def _user_kit(tmp_path: Path, snare: str) -> Path:
    """A copy of the shipped kits folder elsewhere, its rock.toml with the snare at ``snare``."""
    kits = tmp_path / "my-kits"
    shutil.copytree(REPO / "kits", kits)
    text = (kits / "rock.toml").read_text()
    assert SNARE in text
    (kits / "rock.toml").write_text(text.replace(SNARE, snare))
    return kits / "rock.toml"


@pytest.mark.slow
def test_a_users_copy_of_a_shipped_kit_gets_its_own_cached_library(tmp_path):
    shipped = REPO / "poses" / "default.rock.toml"
    before = shipped.read_bytes()
    kit = _user_kit(tmp_path, "position = [-0.16, 0.745, -0.30]")   # the snare 2 cm higher, 2 cm nearer
    cache = tmp_path / "cache"
    r = _mvrender("motion", DEMO_MID, "--kit", kit, "--fps", "10", "-o", tmp_path / "a.npz", cache=cache)
    assert r.returncode == 0, r.stderr
    solved = list((cache / "poses").glob("default.rock.*.toml"))
    assert len(solved) == 1
    stamp = solved[0].stat().st_mtime_ns
    assert shipped.read_bytes() == before                       # the shipped library is not touched
    # the shipped kit still loads the shipped library, and the copy loads its own again: nothing is solved
    r = _mvrender("motion", DEMO_MID, "--fps", "10", "-o", tmp_path / "shipped.npz", cache=cache)
    assert r.returncode == 0, r.stderr
    r = _mvrender("motion", DEMO_MID, "--kit", kit, "--fps", "10", "-o", tmp_path / "b.npz", cache=cache)
    assert r.returncode == 0, r.stderr
    assert list((cache / "poses").glob("*.toml")) == solved and solved[0].stat().st_mtime_ns == stamp
    assert shipped.read_bytes() == before
    with np.load(tmp_path / "a.npz") as a, np.load(tmp_path / "b.npz") as b, \
            np.load(tmp_path / "shipped.npz") as s:
        assert np.array_equal(a["joint_world"], b["joint_world"])
        assert not np.array_equal(a["joint_world"], s["joint_world"])   # the moved snare is played there


def test_a_piece_out_of_reach_is_refused_in_one_line(tmp_path):
    kit = _user_kit(tmp_path, "position = [-0.16, 0.725, -5.3]")   # the snare 5 m away
    r = _mvrender("motion", DEMO_MID, "--kit", kit, "--fps", "10", "-o", tmp_path / "m.npz",
                  cache=tmp_path / "cache")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    prefix = f"mvrender: error: {kit}: pieces.snare.position: snare is out of reach: "
    assert lines[0].startswith(prefix), lines
    assert "m from the" in lines[0] and "reaches" in lines[0]
    assert not (tmp_path / "m.npz").exists() and not (tmp_path / "cache").exists()
