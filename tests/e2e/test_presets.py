"""The formats people post: vertical 9:16 and square presets, and 60 fps end to end."""

import subprocess
import sys
from pathlib import Path

import pytest

from mvrender.config import load_config
from mvrender.video.mux import probe_video

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"


@pytest.mark.parametrize("name,size", [("vertical", (1080, 1920)), ("square", (1080, 1080))])
def test_the_posting_presets_are_final_quality_at_their_shape(name, size):
    cfg, final = load_config(name), load_config("final")
    assert (cfg.render.width, cfg.render.height) == size
    shape = {"width", "height"}
    assert cfg.render.model_dump(exclude=shape) == final.render.model_dump(exclude=shape)
    assert "fov" not in cfg.camera.model_fields_set       # every rig frames with its own lens


@pytest.mark.slow
def test_sixty_fps_renders_end_to_end(tmp_path):
    """A fifth of a second of the demo at 60 fps through `mvrender render --frames`, tiny, upright (the
    vertical preset): the MP4 runs at 60 fps with every frame in it, and its audio covers them."""
    out = tmp_path / "sixty.mp4"
    sets = ["render.width=36", "render.height=64", "render.fps=60", "render.spp=1", "render.detail=0.5",
            "render.motion_samples=2", "render.denoise='off'", "camera.rig=front"]
    args = [str(DEMO_MID), "--config", "vertical", "--frames", "0:12", "-o", str(out), "--quiet",
            *(a for s in sets for a in ("--set", s))]
    r = subprocess.run([sys.executable, "-m", "mvrender", "render", *args],
                       capture_output=True, text=True, cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr
    info = probe_video(out)
    assert info.fps == pytest.approx(60.0)
    assert info.n_frames == 12 and (info.width, info.height) == (36, 64)
    assert info.duration_s == pytest.approx(0.2, abs=1 / 60)
    assert info.has_audio and info.audio_duration_s == pytest.approx(0.2, abs=0.05)
    assert len(list((tmp_path / "sixty.frames").glob("*.png"))) == 12
