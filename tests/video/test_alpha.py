"""Transparent output (output.alpha): the video really is transparent where nothing is, read back by
decoding it; RGBA frames in the work dir and resume; the shadow catcher; one-line errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from mvrender.config import load_config
from mvrender.errors import ConfigError
from mvrender.video.frames import alpha_frame, display
from mvrender.video.jobs import JobSpec, frame_path, read_frame, run_job, write_frame
from mvrender.video.mux import VideoWriter, probe_video

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
DEMO_WAV = REPO / "demo" / "demo.wav"
W, H = 64, 36
SMALL = ["--set", f"render.width={W}", "--set", f"render.height={H}", "--set", "render.spp=2",
         "--set", "render.detail=0.5", "--set", "render.motion_blur=0"]
TINY = [*SMALL, "--quiet"]
ALPHA = ["--set", "output.alpha=true"]


def mvrender(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, timeout=timeout)


def decode_rgba(path: Path) -> np.ndarray:
    """(F, H, W, 4) uint8 of a video, decoded by the bundled ffmpeg (libvpx for VP9: ffmpeg's own VP9
    decoder drops the alpha)."""
    info = probe_video(path)
    dec = ["-c:v", "libvpx-vp9"] if info.video_codec == "vp9" else []
    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", *dec, "-i", str(path),
                          "-f", "rawvideo", "-pix_fmt", "rgba", "-"], capture_output=True, check=True)
    return np.frombuffer(out.stdout, np.uint8).reshape(-1, info.height, info.width, 4)


def card(i: int) -> np.ndarray:
    """A test frame: transparent, an opaque square that moves, a half-transparent strip."""
    img = np.zeros((H, W, 4), np.uint8)
    img[8:28, 10 + i:30 + i] = (200, 60, 30, 255)
    img[30:34, :, :] = (20, 200, 90, 128)
    return img


# -- the writer ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix,codec,audio", [(".mov", "prores", "pcm_s16le"), (".webm", "vp9", "opus")])
def test_an_alpha_video_is_transparent_where_the_frames_are(tmp_path, suffix, codec, audio):
    path = tmp_path / f"v{suffix}"
    with VideoWriter(path, W, H, 24, audio_path=DEMO_WAV) as vw:
        for i in range(6):
            vw.write(card(i))
    info = probe_video(path)
    assert (info.video_codec, info.audio_codec, info.n_frames, info.has_alpha) == (codec, audio, 6, True)
    assert abs(info.audio_duration_s - 6 / 24) < 0.03
    got = decode_rgba(path)
    assert got.shape == (6, H, W, 4)
    for i in range(6):
        a = got[i, ..., 3].astype(int)
        assert a[:6].max() <= 2 and a[:28, :8].max() <= 2          # nothing there: transparent
        assert a[12:24, 14 + i:26 + i].min() >= 253                 # the square: opaque
        assert abs(np.median(a[31:33]) - 128) <= 3                  # the strip: half
        assert np.abs(got[i, 12:24, 14 + i:26 + i, :3].astype(int) - (200, 60, 30)).max() <= 6


def test_an_mp4_has_no_alpha_and_alpha_containers_take_rgba(tmp_path):
    with VideoWriter(tmp_path / "v.mp4", W, H, 24) as vw:
        vw.write(card(0)[..., :3])
    assert not probe_video(tmp_path / "v.mp4").has_alpha
    with pytest.raises(ValueError, match=r"\(36, 64, 4\)"):
        with VideoWriter(tmp_path / "v.mov", W, H, 24) as vw:
            vw.write(card(0)[..., :3])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


# -- the frame ----------------------------------------------------------------------------------------------
def test_alpha_frame_unpremultiplies_and_lays_the_shadow_under_the_colour():
    img = np.zeros((1, 4, 7), np.float32)
    img[0, 1, :4] = (0.2, 0.1, 0.05, 1.0)       # the drummer, whole pixel
    img[0, 2, :4] = (0.1, 0.05, 0.025, 0.5)     # half of it (premultiplied)
    img[0, 3, 4:] = (1.0, 2.0, 0.5)             # floor only: a quarter of the light is blocked
    img[0, 2, 4:] = (0.5, 2.0, 2.0)             # the other half is floor in full shadow
    linear, rgba = alpha_frame(img, None, "filmic", 0.0)
    full = np.round(display(np.array([0.2, 0.1, 0.05]), "filmic", 0.0) * 255)
    assert list(rgba[0, 0]) == [0, 0, 0, 0]
    assert list(rgba[0, 1, :3]) == list(full) and rgba[0, 1, 3] == 255
    assert list(rgba[0, 3]) == [0, 0, 0, 64]                     # black, alpha 1 - lit'/lit
    # half drummer + half shadowed floor: opaque, the drummer's colour at half strength over black
    assert rgba[0, 2, 3] == 255 and np.abs(rgba[0, 2, :3].astype(int) - full / 2).max() <= 1
    np.testing.assert_allclose(linear[0, :, 3], [0, 1, 1, 0.25])
    np.testing.assert_allclose(linear[0, 2, :3], img[0, 2, :3])  # premultiplied, the shadow adds no colour


def test_floor_false_needs_alpha():
    with pytest.raises(ConfigError, match="floor = false applies to transparent output"):
        load_config("preview", ["output.floor=false"])
    with pytest.raises(ConfigError, match="output.alpha: 'yes' is not true or false"):
        load_config("preview", ["output.alpha=yes"])
    assert load_config("preview", ["output.alpha=true", "output.floor=false"]).output.floor is False


# -- the job ------------------------------------------------------------------------------------------------
class _Cards:
    """An executor that 'renders' card(i) at once (the job runner's side of alpha, without Mitsuba)."""

    name, per_worker, worker_count, requeued = "cards", 2, 1, []

    def __init__(self, forbid=False):
        self.forbid, self.todo, self.rendered = forbid, [], []

    def start(self, job, max_workers=None):
        assert not self.forbid, "nothing should render"

    def submit(self, frames):
        self.todo += list(frames)

    def set_horizon(self, stop):
        pass

    def next_result(self):
        i = self.todo.pop(0)
        self.rendered.append(i)
        return i, card(i % 8)

    def close(self, kill=False):
        pass


def test_an_alpha_job_keeps_rgba_frames_resumes_and_renders_an_rgb_leftover_again(tmp_path):
    from types import SimpleNamespace

    job = SimpleNamespace(cfg=load_config("preview", [f"render.width={W}", f"render.height={H}",
                                                      "render.fps=24", "output.alpha=true"]))
    spec = JobSpec(name="a", output=tmp_path / "a.webm", work_dir=tmp_path / "a.frames", frames=range(0, 8),
                   inputs={"x": "1"}, quiet=True)
    run_job(spec, job, _Cards(), preset="ultrafast")
    for i in range(8):
        assert Image.open(frame_path(spec.work_dir, i)).mode == "RGBA"
        assert np.array_equal(read_frame(frame_path(spec.work_dir, i), (H, W), 4), card(i))
    (spec.output).unlink()
    run_job(spec, job, _Cards(forbid=True), preset="ultrafast")      # every frame is there
    assert decode_rgba(spec.output)[5, 15, 20, 3] == 255
    write_frame(frame_path(spec.work_dir, 3), card(3)[..., :3])         # an RGB frame: not this job's
    spec.output.unlink()
    ex = _Cards()
    run_job(spec, job, ex, preset="ultrafast")
    assert ex.rendered == [3]
    assert decode_rgba(spec.output)[3, 2, 2, 3] <= 2


# -- the command line ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("out,sets,needle", [
    ("x.mp4", ALPHA, "x.mp4: -o: an .mp4 (H.264) has no alpha channel; with output.alpha = true write .mov"),
    ("x.webm", [], "x.webm: -o: a .webm is written with an alpha channel: add --set output.alpha=true"),
    ("x.mov", ["--set", "output.floor=false"], "floor = false applies to transparent output"),
])
def test_a_container_that_does_not_fit_alpha_is_one_line(tmp_path, out, sets, needle):
    r = mvrender("render", DEMO_MID, "-o", tmp_path / out, *TINY, *sets)
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and list(tmp_path.iterdir()) == []


# -- real renders -------------------------------------------------------------------------------------------
def _opaque_box(a: np.ndarray) -> np.ndarray:
    """Alpha (H, W) of the middle of the frame, where the kit and the drummer are in every rig used."""
    return a[H // 3: 2 * H // 3, W // 3: 2 * W // 3]


@pytest.mark.slow
def test_a_rendered_alpha_video_is_clear_around_the_drummer_and_resumes(tmp_path):
    """No floor: the corners are clear, the kit opaque, in the frames and in both videos; the .webm reuses
    the frames the .mov rendered; a longer run renders only the new frames."""
    mov, webm, work = tmp_path / "a.mov", tmp_path / "a.webm", tmp_path / "w"
    sets = [*TINY, *ALPHA, "--set", "output.floor=false", "--work-dir", work]
    r = mvrender("render", DEMO_MID, "-o", mov, "--frames", "0:2", *sets)
    assert r.returncode == 0, r.stderr
    first = {p.name: p.stat().st_mtime_ns for p in work.glob("*.png")}
    r = mvrender("render", DEMO_MID, "-o", webm, "--frames", "0:3", *sets)
    assert r.returncode == 0, r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in work.glob("*.png") if p.name in first} == first
    frames = [read_frame(frame_path(work, i), (H, W), 4) for i in range(3)]
    assert all(f is not None for f in frames)
    for path, n in ((mov, 2), (webm, 3)):
        video = decode_rgba(path)
        assert len(video) == n and probe_video(path).has_alpha
        for i in range(n):
            for a in (frames[i][..., 3], video[i, ..., 3]):
                corners = [a[:3, :3], a[:3, -3:]]
                assert max(c.max() for c in corners) <= 3, path
                assert (_opaque_box(a) >= 250).mean() > 0.3, path
                assert 0.05 < (a >= 250).mean() < 0.8, path
            assert np.abs(video[i, ..., 3].astype(int) - frames[i][..., 3]).mean() < 2


@pytest.mark.slow
def test_the_shadow_catcher_adds_only_black_shadow_and_a_still_is_rgba(tmp_path):
    """With the floor the drummer is the same and the floor adds alpha, black, where the kit shades it;
    the top corners stay clear. The still PNG is RGBA; its EXR is premultiplied RGBA."""
    stills = {}
    for name, sets in (("floor", []), ("none", ["--set", "output.floor=false"])):
        out = tmp_path / f"{name}.png"
        r = mvrender("still", DEMO_MID, "--time", "2", "-o", out, *SMALL, *ALPHA, *sets,
                     "--set", "render.spp=8")
        assert r.returncode == 0, r.stderr
        with Image.open(out) as im:
            assert im.mode == "RGBA"
            stills[name] = np.asarray(im).astype(int)
    floor, none = stills["floor"], stills["none"]
    opaque = none[..., 3] == 255
    assert opaque.mean() > 0.05 and np.all(floor[opaque, 3] >= 250)
    assert np.abs(floor[opaque, :3] - none[opaque, :3]).mean() < 12     # the floor's bounce only
    shadow = (none[..., 3] == 0) & (floor[..., 3] > 8)
    assert shadow.sum() >= 10 and floor[shadow, :3].max() <= 2          # the shadow: black, see-through
    assert floor[:3, :3, 3].max() <= 8 and floor[:3, -3:, 3].max() <= 8

    import OpenEXR

    exr = tmp_path / "floor.exr"
    r = mvrender("still", DEMO_MID, "--time", "2", "-o", exr, *SMALL, *ALPHA, "--set", "render.spp=8")
    assert r.returncode == 0, r.stderr
    with OpenEXR.File(str(exr)) as f:
        px = np.asarray(f.channels()["RGBA"].pixels, dtype=np.float32)
    assert px.shape == (H, W, 4)
    assert np.all(px[px[..., 3] == 0, :3] == 0)                       # premultiplied: nothing, no colour
    assert np.abs(px[..., 3] * 255 - floor[..., 3]).max() <= 1.5         # the PNG's alpha, unchanged


def test_the_floor_shadow_is_smoothed_without_spreading_from_the_drummer():
    from mvrender.video.frames import floor_shadow

    rng = np.random.default_rng(1)
    floor = np.ones((60, 80))
    floor[:, 40:] = 0.0                                      # the right half is the drummer
    lit = np.ones_like(floor)
    shadowed = np.where(rng.random(floor.shape) < 0.3, 1.0, 0.0)   # a 30% shadow, sampled
    raw = floor_shadow(floor, lit, shadowed, smooth=False)
    smooth = floor_shadow(floor, lit, shadowed, smooth=True)
    assert np.all(smooth[:, 40:] == 0) and np.all(raw[:, 40:] == 0)
    assert smooth[:, :40].std() < raw[:, :40].std() / 3
    assert abs(smooth[:, 34:40].mean() - 0.3) < 0.05        # at the drummer's edge too: not diluted
