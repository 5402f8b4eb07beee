"""Frames: presets and rigs render; motion blur, seeds, denoise, tonemap, EXR frames, compare, still."""

from pathlib import Path

import numpy as np
import pytest

from mvrender.config import RIG_NAMES, load_config
from mvrender.errors import ConfigError
from mvrender.video.compare import compare_images, relative_mse, ssim, temporal_flicker
from mvrender.video.exr import read_exr, write_exr_frame
from mvrender.video.frames import make_denoiser, subframe_offsets, tonemap

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
TINY = ["render.width=32", "render.height=18", "render.detail=0.3"]


@pytest.fixture(scope="module")
def song():
    from mvrender.pipeline import Request, read_song

    return read_song(Request(midi=DEMO_MID))


def _renderer(song, config="draft", sets=(), times=(2.0,), reading=True):
    from mvrender.pipeline import frame_renderer

    cfg = load_config(config, [*TINY, *sets])
    motion = song.motion(np.asarray(times, dtype=np.float64))
    return frame_renderer(song, cfg, motion, exact_subframes=reading)


# -- config -------------------------------------------------------------------------------------------------
def test_presets_validate_and_differ_as_documented():
    draft, preview, final, stage = (load_config(n) for n in ("draft", "preview", "final", "stage"))
    assert (preview.render.width, preview.render.height, preview.render.spp) == (640, 360, 4)
    assert (final.render.width, final.render.height) == (1920, 1080) and final.render.spp >= 64
    assert draft.render.width * draft.render.height < preview.render.width * preview.render.height
    assert draft.render.subframes == 1 and preview.render.subframes == 1 and final.render.subframes == 8
    assert preview.render.motion_blur > 0 and preview.render.motion_streaks      # blur as streaks
    assert not final.render.motion_streaks
    assert not preview.cues.enabled and stage.cues.enabled and stage.camera.rig == "auto"
    assert stage.render.spp == preview.render.spp      # stage extends preview


@pytest.mark.parametrize("override,needle", [
    ("render.spp=0", "render.spp: 0 is out of range 1..65536"),
    ("render.motion_blur=1.5", "render.motion_blur: 1.5 is out of range 0..1"),
    ("render.denoise=fast",
     "render.denoise: 'fast' is not allowed (allowed: 'off', 'pyoidn', 'optix' or 'auto')"),
    ("render.tonemap=aces", "render.tonemap: 'aces' is not allowed (allowed: 'srgb' or 'filmic')"),
    ("output.exr=yes", "output.exr: 'yes' is not true or false"),
    ("output.crf=60", "output.crf: 60 is out of range 0..51"),
    ("render.width=641", "width and height must be even"),
    ("cues.accent.colour=[1,-1,1]", "cues.accent.colour: colour components must be >= 0"),
    ("cues.wash.section_bars=0", "cues.wash.section_bars: 0 is out of range 1..4096"),
    ("cues.strobe=true", "cues.strobe: unknown key (allowed: accent, enabled, wash)"),
])
def test_render_output_and_cue_errors(override, needle):
    with pytest.raises(ConfigError) as err:
        load_config("preview", [override])
    assert needle in str(err.value) and str(err.value).startswith("configs/preview.toml"), str(err.value)


def test_extends_layers_and_refuses_cycles(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('extends = "b.toml"\n[render]\nspp = 9\n')
    b.write_text('extends = "preview"\n[render]\nspp = 3\nwidth = 100\n')
    cfg = load_config(a)
    assert (cfg.render.spp, cfg.render.width, cfg.render.height) == (9, 100, 360)
    b.write_text('extends = "a.toml"\n')
    cycle = r"b\.toml: extends: is in a cycle of presets \(a\.toml → b\.toml → a\.toml\)$"
    with pytest.raises(ConfigError, match=cycle):
        load_config(a)
    a.write_text('extends = "a.toml"\n')
    with pytest.raises(ConfigError, match=r"a\.toml: extends: extends itself$"):
        load_config(a)


# -- pieces -------------------------------------------------------------------------------------------------
def test_subframes_are_centred_inside_the_shutter():
    cfg = load_config("preview", ["render.motion_blur=0.5", "render.motion_samples=4", "render.fps=25"])
    off = subframe_offsets(cfg)
    np.testing.assert_allclose(off, 0.5 / 25 * np.array([-0.375, -0.125, 0.125, 0.375]))
    assert load_config("preview", ["render.spp=1"]).render.subframes == 1      # never below 1 spp each
    assert len(subframe_offsets(load_config("draft"))) == 1 and subframe_offsets(load_config("draft"))[0] == 0


def test_tonemap():
    x = np.array([[[0.0, 0.5, 1.0], [4.0, 1e-4, -1.0]]], dtype=np.float32)
    s = tonemap(x, "srgb")
    assert s.dtype == np.uint8 and list(s[0, 0]) == [0, 188, 255] and list(s[0, 1]) == [255, 0, 0]
    f = tonemap(np.linspace(0, 20, 50, dtype=np.float32).reshape(1, 50, 1).repeat(3, -1), "filmic")
    assert f[0, 0, 0] == 0 and np.all(np.diff(f[0, :, 0].astype(int)) >= 0) and f[0, -1, 0] >= 250
    assert tonemap(np.full((1, 1, 3), 0.1, np.float32), "srgb", exposure=1.0)[0, 0, 0] == \
        tonemap(np.full((1, 1, 3), 0.2, np.float32), "srgb")[0, 0, 0]


def test_the_oidn_filter_is_reused_and_deterministic():
    den = make_denoiser("pyoidn", "llvm_ad_rgb", "fast")
    rng = np.random.default_rng(0)
    img = (0.3 + 0.2 * rng.random((18, 32, 3))).astype(np.float32)
    a, b = den(img), den(img)
    np.testing.assert_array_equal(a, b)
    assert a.std() < img.std()                          # it denoises
    assert den(img[:10, :12].copy()).shape == (10, 12, 3)
    assert make_denoiser("off", "llvm_ad_rgb") is None


def test_oidn_takes_albedo_and_normal_guides():
    """With guides the filter keeps an edge the guides show that the noise hides; the filter is rebuilt
    when guides come or go."""
    den = make_denoiser("pyoidn", "llvm_ad_rgb", "fast")
    rng = np.random.default_rng(2)
    albedo = np.where(np.arange(32)[None, :, None] < 16, 0.9, 0.1) * np.ones((18, 32, 3))
    clean = (0.5 * albedo).astype(np.float32)
    noisy = (clean * rng.gamma(1.0, 1.0, clean.shape)).astype(np.float32)     # 1-spp-like noise
    normal = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (18, 32, 3))
    aux = np.concatenate([albedo, normal], axis=-1).astype(np.float32)
    plain, guided = den(noisy), den(noisy, aux)
    assert np.abs(guided - clean).mean() < 0.9 * np.abs(plain - clean).mean()    # measured: 0.82x
    np.testing.assert_array_equal(den(noisy), plain)


def test_exr_frames_are_named_by_frame_number(tmp_path):
    lin = np.random.default_rng(1).random((6, 8, 3)).astype(np.float32) * 3
    path = write_exr_frame(tmp_path, 123, lin)
    assert path.name == "000123.exr" and [p.name for p in tmp_path.iterdir()] == ["000123.exr"]
    np.testing.assert_allclose(read_exr(path), lin, rtol=1e-3)
    full = write_exr_frame(tmp_path, 7, lin, half=False)
    np.testing.assert_array_equal(read_exr(full), lin)


def test_compare_metrics_and_temporal_flicker(tmp_path):
    rng = np.random.default_rng(2)
    a = rng.random((20, 30, 3)).astype(np.float32)
    same = compare_images(a, a.copy(), tmp_path / "d.png")
    assert same.relmse == 0 and same.ssim == pytest.approx(1.0) and (tmp_path / "d.png").exists()
    b = a * 1.1
    assert relative_mse(b, a) > 0 and ssim(b, a) < 1.0
    frames = [np.full((4, 4, 3), 100.0)] * 3
    assert temporal_flicker(frames) == 0.0
    frames = [np.full((4, 4, 3), 100.0), np.full((4, 4, 3), 103.0), np.full((4, 4, 3), 100.0)]
    assert temporal_flicker(frames) == pytest.approx(3.0)
    mask = np.zeros((4, 4), bool)
    mask[0, 0] = True
    assert temporal_flicker(frames, mask) == pytest.approx(3.0)


# -- renders ------------------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("preset", ["draft", "preview", "final", "stage"])
def test_every_preset_renders(song, preset):
    sets = ["render.spp=8"] if preset == "final" else []
    fr = _renderer(song, preset, sets, times=(13.1,))
    lin, rgb = fr.render(0)
    assert lin.shape == (18, 32, 3) and lin.dtype == np.float32 and np.all(np.isfinite(lin))
    assert rgb.shape == (18, 32, 3) and rgb.dtype == np.uint8 and 10 < rgb.mean() < 245


@pytest.mark.slow
def test_every_rig_renders_its_own_view(song):
    images = {}
    for rig in RIG_NAMES:
        images[rig] = _renderer(song, "draft",
                                ["render.denoise='off'", f"camera.rig='{rig}'"]).render_linear(0)
        assert np.all(np.isfinite(images[rig])) and images[rig].mean() > 0.01, rig
    for a in RIG_NAMES:
        for b in RIG_NAMES:
            if a < b:
                assert relative_mse(images[a], images[b]) > 1e-3, (a, b)
    auto = _renderer(song, "draft", ["camera.rig='auto'"], times=(11.6,))
    assert auto.staging.shots is not None and auto.render(0)[1].mean() > 5


@pytest.mark.slow
def test_thin_lens_focus_is_written_per_frame(song):
    fr = _renderer(song, "draft", ["camera.rig='handheld'", "camera.aperture=0.02", "camera.focus='hands'"],
                   times=(2.0, 2.5))
    assert "camera.focus_distance" in fr.scene.updater.params
    fr.render(0)
    first = float(fr.scene.updater.params["camera.focus_distance"][0])
    fr.render(1)
    second = float(fr.scene.updater.params["camera.focus_distance"][0])
    assert first == pytest.approx(fr.camera(0).focus_distance[0], rel=1e-6)
    assert second == pytest.approx(fr.camera(1).focus_distance[0], rel=1e-6) and abs(first - second) > 1e-3


@pytest.mark.slow
def test_motion_blur_samples_sub_frames_at_the_same_total_spp(song):
    t = 11.6                     # inside the tom fill: the sticks move at metres per second
    blur = _renderer(song, "preview", ["render.motion_blur=0.5", "render.motion_samples=4"], times=(t,))
    assert blur.K == 4 and sum(blur.spp_k) == blur.cfg.render.spp
    exact = song.motion(blur.sub_times)
    np.testing.assert_allclose(blur.subframe_motion(0).site("stick_tip.R"), exact.site("stick_tip.R"),
                               atol=1e-6)
    travel = np.linalg.norm(np.diff(exact.site("stick_tip.R"), axis=0), axis=1).sum()
    assert travel > 0.01         # centimetres within the shutter: the stick streaks
    # same light, only smeared (64 spp: at 4 spp on 32x18 pixels the means differ by noise alone)
    lit = ["render.spp=64", "render.denoise='off'"]
    sharp = _renderer(song, "preview", ["render.motion_blur=0", *lit], times=(t,))
    smeared = _renderer(song, "preview", ["render.motion_blur=0.5", "render.motion_samples=4", *lit],
                        times=(t,))
    a, b = smeared.render_linear(0), sharp.render_linear(0)
    assert abs(a.mean() - b.mean()) < 0.05 * b.mean()
    # without the Performance, sub-frames interpolate the Motion's own frames (slerp)
    grid = np.array([t - 1 / 24, t, t + 1 / 24])
    interp = _renderer(song, "preview", ["render.motion_blur=0.5", "render.motion_samples=4"], times=grid,
                       reading=False)
    err = np.linalg.norm(interp.subframe_motion(1).site("stick_tip.R") - exact.site("stick_tip.R"), axis=1)
    assert err.max() < 0.03


@pytest.mark.slow
def test_denoise_aux_renders_guides_per_sub_frame_and_feeds_them_to_the_denoiser(song):
    sets = ["render.motion_blur=0.5", "render.motion_samples=2"]
    guided = _renderer(song, "preview", [*sets, "render.denoise_aux=true"])
    plain = _renderer(song, "preview", sets)
    assert plain.aov is None and guided.aov is not None
    linear, aux = guided.render_passes(0)
    assert aux.shape == (18, 32, 6) and linear.shape == (18, 32, 3)
    assert aux[..., :3].min() >= 0.0 and 0.05 < np.median(aux[..., :3]) <= 1.0   # (lights' can be > 1)
    length = np.linalg.norm(aux[..., 3:6], axis=-1)
    assert np.median(length) > 0.9                   # unit normals where a surface was hit
    assert plain.render_passes(0)[1] is None
    # the same samples, denoised with and without the guides
    np.testing.assert_array_equal(linear, plain.render_linear(0))
    assert not np.array_equal(guided.render(0)[0], plain.render(0)[0])
    alpha = _renderer(song, "preview", [*sets, "render.denoise_aux=true", "output.alpha=true"])
    assert alpha.aov is None                          # transparent frames denoise without guides


@pytest.mark.slow
def test_a_fixed_seed_keeps_static_pixels_still_and_per_frame_seeds_do_not(song):
    from mvrender.animation.motion import Motion
    from mvrender.pipeline import frame_renderer

    fr = _renderer(song, "draft", ["render.denoise='off'"])
    m = fr.motion
    frozen = Motion(np.array([2.0, 3.0]), m.joint_names, m.joint_world[[0, 0]], m.part_names,
                    m.part_world[[0, 0]], m.site_names, m.site_world[[0, 0]], m.events)
    diff = {}
    for per_frame in (False, True):
        cfg = load_config("draft", [*TINY, "render.denoise='off'",
                                    f"render.seed_per_frame={str(per_frame).lower()}", "camera.rig='front'"])
        f = frame_renderer(song, cfg, frozen)
        diff[per_frame] = relative_mse(f.render_linear(1), f.render_linear(0))
    assert diff[False] < 1e-9 < 1e-3 < diff[True]   # (1e-9: the order of parallel film accumulation)


@pytest.mark.slow
def test_light_cues_brighten_the_crash(song):
    before = _renderer(song, "draft", ["cues.enabled=true", "cues.wash.enabled=false", "camera.rig='front'",
                                       "render.denoise='off'", "render.spp=16"], times=(13.0, 13.13))
    names = [s.name for s in before.cues.spots]
    assert names == ["cue_accent_crash"]
    dark, lit = before.render_linear(0), before.render_linear(1)
    assert lit.mean() > 1.05 * dark.mean()


@pytest.mark.slow
def test_still_then_compare_is_the_config_loop(tmp_path):
    from mvrender.cli import main

    common = [str(DEMO_MID), "--time", "2.0", "--config", "draft", *sum((["--set", s] for s in TINY), [])]
    assert main(["still", *common, "-o", str(tmp_path / "a.exr")]) == 0
    assert main(["still", *common, "-o", str(tmp_path / "b.exr")]) == 0
    assert main(["still", *common, "--set", "camera.fov=30", "-o", str(tmp_path / "c.png")]) == 0
    assert main(["compare", str(tmp_path / "b.exr"), str(tmp_path / "a.exr"), "--tolerance", "1e-4"]) == 0
    assert main(["still", *common, "--set", "camera.fov=30", "-o", str(tmp_path / "c.exr")]) == 0
    assert main(["compare", str(tmp_path / "c.exr"), str(tmp_path / "a.exr"), "--tolerance", "1e-4",
                 "--diff", str(tmp_path / "diff.png")]) == 1
    assert (tmp_path / "diff.png").exists()
    assert main(["compare", str(tmp_path / "c.exr"), str(tmp_path / "a.exr"), "--metric", "dssim",
                 "--tolerance", "1.0"]) == 0
    assert main(["still", *common, "-o", str(tmp_path / "x.jpg")]) == 2
    assert not list(tmp_path.glob(".*part*"))


@pytest.mark.slow
def test_sub_frames_are_computed_per_block_of_frames(song):
    from mvrender.video.frames import BLOCK

    times = np.arange(BLOCK + 6) / 24
    fr = _renderer(song, "draft", ["render.motion_blur=0.5", "render.motion_samples=2", "camera.rig='orbit'"],
                   times=times)
    for i in (0, BLOCK - 1, BLOCK, BLOCK + 5):
        sub = fr.sub_times[2 * i:2 * i + 2]
        np.testing.assert_allclose(sub, times[i] + np.array([-0.125, 0.125]) / 24)
        np.testing.assert_allclose(fr.subframe_motion(i).frame_times, sub)
        np.testing.assert_allclose(fr.camera(i).to_world,
                                   fr.staging.framing.track(sub).to_world)
    assert fr.render(BLOCK + 5)[1].shape == (18, 32, 3)
