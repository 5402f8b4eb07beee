"""Golden frames: tiny (96×54), 16 spp, fixed seed, compared with stored references by relative MSE.

Each case is one frame of the demo song with a kit, a rig and a feature (motion blur, light cues, depth
of field, denoising, the auto-director). ``pytest tests/golden --regen-golden`` (``make golden``)
renders and stores them again after an intended change. A failing case writes the frame, its
reference and the false-colour diff to ``tests/golden/_failed/`` (git-ignored).

Tolerance: relMSE 1e-4 for every case. Calibrated here (three processes, relMSE against the first):

    case                        another process   seed 1 vs 0   camera +5 mm   +1 cm     +2 cm
    rock_front_groove           0                 1.7e-2        2.6e-3         4.6e-3    5.8e-3
    rock_threequarter_blur      0                 1.2e-2        1.9e-3         3.4e-3    4.7e-3
    jazz_kickcam                0                 1.6e-2        4.6e-3         7.7e-3    1.8e-2
    metal_overhead              1.5e-11           2.6e-2        1.7e-3         3.9e-3    8.3e-3
    rock_crash_cues             9.3e-14           2.0e-1        3.2e-1         6.4e-1    4.8
    lefty_orbit_dof_denoised    0                 1.2e-2        (orbit: position only sets the radius)
    rock_director_fill          0                 2.3e-2        (the director's rigs ignore position)

At 16 spp the noise of another seed (1e-2) is larger than a 1 cm move (4e-3): a golden compare can only
catch a sub-pixel change (1 cm is half a pixel here) because the seed is fixed and a frame renders the
same in every process (differences ≤ 1.5e-11, from the order of parallel film accumulation). 1e-4 is
10^6 above that and 17× below the smallest 5 mm move. A change of sampler, spp, Mitsuba version or
scene content changes the noise pattern and fails the goldens by design: look at the diff, then
regenerate. test_a_one_centimetre_camera_move_fails proves the failing half.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
GOLDEN_DIR = Path(__file__).resolve().parent
FAILED_DIR = GOLDEN_DIR / "_failed"
BASE = GOLDEN_DIR / "golden.toml"
DEMO_MID = REPO / "demo" / "demo.mid"


TOL = 1e-4


@dataclass(frozen=True)
class Case:
    name: str
    kit: str
    time: float
    sets: tuple[str, ...]
    tolerance: float   # relMSE (linear, eps 1e-2) against the stored reference


CASES = [
    Case("rock_front_groove", "rock", 2.0, ("camera.rig='front'",), TOL),
    Case("rock_threequarter_blur", "rock", 11.6,
         ("camera.rig='three-quarter'", "render.motion_blur=0.5", "render.motion_samples=4"), TOL),
    Case("rock_threequarter_streaks", "rock", 11.25,
         ("camera.rig='three-quarter'", "render.motion_blur=0.5", "render.motion_samples=1",
          "render.motion_streaks=true"), TOL),
    Case("jazz_kickcam", "jazz", 4.1, ("camera.rig='kick-cam'",), TOL),
    Case("metal_overhead", "metal", 12.3, ("camera.rig='overhead'",), TOL),
    Case("rock_crash_cues", "rock", 13.15, ("camera.rig='front'", "cues.enabled=true"), TOL),
    Case("lefty_orbit_dof_denoised", "rock-lefty", 2.0,
         ("camera.rig='orbit'", "camera.aperture=0.02", "camera.focus='hands'",
          "render.denoise='pyoidn'"), TOL),
    Case("rock_director_fill", "rock", 11.6, ("camera.rig='auto'",), TOL),
]


@functools.cache
def _song(kit_name: str):
    from mvrender.pipeline import Request, read_song

    return read_song(Request(midi=DEMO_MID, kit=kit_name))


def render_case(case: Case, extra: tuple[str, ...] = ()) -> np.ndarray:
    """(54, 96, 3) float32 linear radiance of one golden case, rounded to half floats as stored."""
    from mvrender.config import load_config
    from mvrender.pipeline import frame_renderer

    song = _song(case.kit)
    cfg = load_config(BASE, list(case.sets) + list(extra))
    linear, _ = frame_renderer(song, cfg, song.motion(np.array([case.time]))).render(0)
    return linear.astype(np.float16).astype(np.float32)


def _reference(case: Case) -> Path:
    return GOLDEN_DIR / f"{case.name}.exr"


def _write_failure(case: Case, linear: np.ndarray, ref: np.ndarray) -> None:
    from PIL import Image

    from mvrender.video.compare import diff_image
    from mvrender.video.frames import tonemap

    FAILED_DIR.mkdir(exist_ok=True)
    Image.fromarray(tonemap(linear)).save(FAILED_DIR / f"{case.name}.png")
    Image.fromarray(tonemap(ref)).save(FAILED_DIR / f"{case.name}.reference.png")
    Image.fromarray(diff_image(linear, ref)).save(FAILED_DIR / f"{case.name}.diff.png")


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_golden(case: Case, request):
    from mvrender.video.compare import compare_images
    from mvrender.video.exr import read_exr, write_exr

    linear = render_case(case)
    path = _reference(case)
    if request.config.getoption("--regen-golden"):
        write_exr(path, linear, half=True)
        return
    if not path.exists():
        pytest.fail(f"{path.name} is missing: run `make golden` to render the references")
    ref = read_exr(path)
    result = compare_images(linear, ref)
    if result.relmse > case.tolerance:
        _write_failure(case, linear, ref)
        pytest.fail(f"{case.name}: {result} > tolerance {case.tolerance:g}; "
                    f"frame and diff in {FAILED_DIR.relative_to(REPO)}/")


def _moved(case: Case, dx: float) -> tuple[str, ...]:
    from mvrender.config import load_config
    from mvrender.scene.camera import Framing

    cfg = load_config(BASE, list(case.sets))
    song = _song(case.kit)
    rig = cfg.camera.rig
    framing = Framing(cfg.camera, song.subject, cfg.render.width / cfg.render.height, song.grid)
    o = framing.placed(rig, own=True).origin + np.array([dx, 0.0, 0.0])
    return (f"camera.position=[{o[0]:.6f}, {o[1]:.6f}, {o[2]:.6f}]",)


@pytest.mark.slow
@pytest.mark.parametrize("dx", [0.01, 0.02])
def test_a_one_centimetre_camera_move_fails(dx):
    """The compare catches a visible change: the front golden with the camera 1–2 cm to the side."""
    from mvrender.video.compare import compare_images

    case = CASES[0]
    same = compare_images(render_case(case, _moved(case, 0.0)), render_case(case))
    moved = compare_images(render_case(case, _moved(case, dx)), render_case(case))
    assert same.relmse <= case.tolerance           # the override itself changes nothing
    assert moved.relmse > case.tolerance, moved


@pytest.mark.slow
def test_goldens_are_small():
    for case in CASES:
        path = _reference(case)
        if path.exists():
            assert path.stat().st_size < 50_000, path
