"""The package as a user installs it: a wheel built from this checkout, installed (not editable) into a
fresh virtual environment, run from an empty folder — no checkout on the path, no network.

The wheel is built with the project venv's setuptools (no build isolation, so nothing is downloaded) and
installed with ``--no-deps --no-index``; its dependencies come from the project venv, made visible to
the fresh one by a ``.pth`` line (``pip check`` then verifies the wheel's declared requirements against
them). The installed package is made read-only (immutable where the suite runs as root), as it is for a
user of a system-wide install.
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SONG = REPO / "demo" / "demo.mid"
SMALL = ["--config", "draft", "--set", "render.width=64", "--set", "render.height=36",
         "--set", "render.spp=2"]


def _run(cmd, **kw):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=900, **kw)
    assert r.returncode == 0, f"{cmd}: {r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def installed():
    """(the fresh venv's bin dir, the environment its commands run in, the user's home, the fresh venv's
    site-packages, where the installed package cannot be written to)."""
    root = Path(tempfile.mkdtemp(prefix="mvrender-wheel-"))   # not under pytest's 0700 tmp folders
    root.chmod(0o755)
    try:
        yield _install(root)
    finally:
        _unfreeze(root)
        shutil.rmtree(root, ignore_errors=True)


def _install(root: Path):
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
          "-w", root / "dist", REPO], cwd=root)
    shutil.rmtree(REPO / "build", ignore_errors=True)   # setuptools' in-tree build folder
    wheel = next((root / "dist").glob("mvrender-*.whl"))
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", venv])
    py = venv / "bin" / "python"
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    (site / "_mvrender_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel])
    _run([py, "-m", "pip", "check"])
    home = root / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MVRENDER_", "XDG_", "PYTHON"))}
    env.update(HOME=str(home), PATH=f"{venv / 'bin'}:{env.get('PATH', '/usr/bin:/bin')}")
    package = site / "mvrender"
    if os.geteuid() == 0:   # root writes anywhere a mode allows nothing: make the package immutable
        r = subprocess.run(["chattr", "-R", "+i", str(package)], capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot make the installed package read-only for root here: {r.stderr.strip()}")
    else:
        for p in package.rglob("*"):
            p.chmod(p.stat().st_mode & ~0o222)
    return venv / "bin", env, home, site


def _unfreeze(root: Path) -> None:
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-R", "-i", str(root)], capture_output=True)


def _mvrender(installed, *args, cwd):
    bin_dir, env, _, _ = installed
    return subprocess.run([str(bin_dir / "mvrender"), *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=900)


def _python(installed, code: str):
    """``code`` run by the installed venv's Python, outside the checkout."""
    bin_dir, env, home, _ = installed
    return subprocess.run([str(bin_dir / "python"), "-c", code], capture_output=True, text=True, cwd=home,
                          env=env, timeout=120)


def _empty_dir(installed, name: str) -> Path:
    d = installed[2] / name
    d.mkdir()
    shutil.copy(SONG, d / "song.mid")
    return d


@pytest.mark.slow
def test_the_installed_wheel_imports_from_its_own_files(installed):
    r = _python(installed, "import mvrender, mvrender.resources as r; "
                "print(mvrender.__file__); print(r.data_dir('kits'))")
    assert r.returncode == 0, r.stderr
    package, kits = r.stdout.split()
    assert str(REPO) not in package and str(REPO) not in kits
    assert Path(kits).name == "kits" and Path(kits).parent.name == "data"


@pytest.mark.slow
def test_check_and_still_work_from_an_empty_folder(installed):
    work = _empty_dir(installed, "check")
    r = _mvrender(installed, "check", "song.mid", cwd=work)
    assert r.returncode == 0, r.stderr
    assert "118 read, 118 played" in r.stdout
    r = _mvrender(installed, "still", "song.mid", "--time", "3", "-o", "s.png", *SMALL, cwd=work)
    assert r.returncode == 0, r.stderr
    from PIL import Image

    img = np.asarray(Image.open(work / "s.png"))
    assert img.shape == (36, 64, 3) and img.mean() > 5
    assert sorted(p.name for p in work.iterdir()) == ["s.png", "song.mid"]


@pytest.mark.slow
def test_a_pose_library_solved_by_an_installed_tool_goes_to_the_user_cache(installed):
    _, _, home, site = installed
    work = _empty_dir(installed, "solve")
    profile = work / "tall.toml"   # a new body: its pose library is not shipped, so it is solved
    text = (REPO / "poses" / "default.toml").read_text()
    assert "height = 1.75" in text
    profile.write_text(text.replace("height = 1.75", "height = 1.85"))
    shipped = sorted(p.name for p in (site / "mvrender" / "data" / "poses").iterdir())
    r = _mvrender(installed, "motion", "song.mid", "--profile", "tall.toml", "--fps", "10", "-o", "m.npz",
                  cwd=work)
    assert r.returncode == 0, r.stderr
    cached = list((home / ".cache" / "mvrender" / "poses").glob("*.toml"))
    assert len(cached) == 1 and cached[0].name.startswith("tall.rock.")   # named by the kit's content
    assert sorted(p.name for p in (site / "mvrender" / "data" / "poses").iterdir()) == shipped
    # the second run loads it from the cache instead of solving again
    r = _mvrender(installed, "motion", "song.mid", "--profile", "tall.toml", "--fps", "10", "-o", "m2.npz",
                  cwd=work)
    assert r.returncode == 0, r.stderr
    with np.load(work / "m.npz") as a, np.load(work / "m2.npz") as b:
        assert np.array_equal(a["joint_world"], b["joint_world"])


@pytest.mark.slow
def test_the_installed_wheel_carries_the_studio_page(installed):
    r = _python(installed, "from mvrender.studio.server import static_files; "
                "print(' '.join(f'{k}:{len(v)}' for k, v in sorted(static_files().items())))")
    assert r.returncode == 0, r.stderr
    sizes = dict(item.split(":") for item in r.stdout.split())
    for name in ("index.html", "studio.js", "studio.css", "vendor/three.min.js", "vendor/THREE-LICENSE.txt"):
        assert int(sizes.get(name, 0)) > 0, f"{name} is missing from the wheel: {sorted(sizes)}"
    assert int(sizes["vendor/three.min.js"]) > 500_000


@pytest.mark.slow
def test_the_installed_wheel_transcribes_drums_from_audio(installed):
    """mvrender.transcribe is in the wheel: the demo's audio (its synthesised drums) becomes a drum part
    that check reads, from an empty folder."""
    work = _empty_dir(installed, "transcribe")
    shutil.copy(REPO / "demo" / "demo.wav", work / "song.wav")
    r = _mvrender(installed, "transcribe", "song.wav", "-o", "drums.mid", "--quiet", cwd=work)
    assert r.returncode == 0, r.stderr
    assert "wrote drums.mid" in r.stdout and "kick" in r.stdout
    r = _mvrender(installed, "check", "drums.mid", cwd=work)
    assert r.returncode == 0, r.stderr
    assert "BASS" in r.stdout and "SNARE" in r.stdout
