"""Motion blur that streaks (video.streaks): the projection, the pixels' motion from the posed meshes, the
reconstruction filter, and a real preview frame with it."""

from __future__ import annotations

import numpy as np
import pytest

from mvrender.video.streaks import _pixels, barycentric, pixel_motion, streak


def _camera(origin=(0.0, 1.0, -3.0), target=(0.0, 1.0, 0.0)) -> np.ndarray:
    """A Mitsuba look_at to_world: columns left, up, view direction, origin."""
    o, t = np.asarray(origin, float), np.asarray(target, float)
    d = (t - o) / np.linalg.norm(t - o)
    left = np.cross([0.0, 1.0, 0.0], d)
    left /= np.linalg.norm(left)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = left, np.cross(d, left), d, o
    return M


def test_the_projection_puts_the_target_in_the_middle_and_left_on_the_left():
    M = _camera()
    (cx, cy), (lx, _), (_, uy) = _pixels(np.array([[0.0, 1.0, 0.0], [0.3, 1.0, 0.0], [0.0, 1.3, 0.0]]),
                                         M, 40.0, 640, 360)
    assert (cx, cy) == pytest.approx((320.0, 180.0))
    assert lx < 320.0 and uy < 180.0             # the camera's left (+X, its first column) is on the left
    # 1 m across at 3 m fills tan(20°)·3·2 = 2.18 m over 640 pixels
    assert 320.0 - lx == pytest.approx(0.3 / (3 * np.tan(np.radians(20))) * 320, rel=1e-6)


def test_barycentric_coordinates_rebuild_the_point_and_stay_in_the_triangle():
    a, b, c = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    w = barycentric(np.array([[0.25, 0.5, 0.0]]), a, b, c)
    assert w[0] == pytest.approx([0.25, 0.25, 0.5])
    w = barycentric(np.array([[2.0, 0.0, 0.0]]), a, b, c)       # off the triangle: onto its edge
    assert w.min() >= 0 and w.sum() == pytest.approx(1.0)


def test_a_moving_triangle_moves_its_pixels_and_nothing_else():
    M = _camera()
    now = np.array([[-0.2, 0.8, 0.0], [0.2, 0.8, 0.0], [0.0, 1.2, 0.0]])
    start, end = now - [0.05, 0.0, 0.0], now + [0.05, 0.0, 0.0]      # 10 cm to the right, world +X...
    H, W = 36, 64
    aov = np.zeros((H, W, 6), np.float32)
    aov[18, 32, :3] = (0.0, 1.0, 0.0)
    aov[18, 32, 3:] = (3.0, 7, 0)                                       # shape 7, triangle 0
    aov[5, 5, :3], aov[5, 5, 3:] = (0.0, 1.0, 1.0), (4.0, 3, 0)         # another shape: static
    flow = pixel_motion(aov, {7: (np.array([[0, 1, 2]]), now, start, end)}, M, 40.0)
    expected = _pixels(end[:1], M, 40.0, W, H) - _pixels(start[:1], M, 40.0, W, H)
    assert flow[18, 32] == pytest.approx(expected[0], rel=1e-5)
    assert flow[18, 32, 0] < -1.0                 # ... which is the picture's left, seen from -Z
    assert np.count_nonzero(flow) == 1            # (one component: the motion is level)


def test_the_filter_smears_a_moving_bar_and_keeps_what_is_in_front_sharp():
    H, W = 40, 120
    img = np.zeros((H, W, 3), np.float32)
    img[:, 58:62] = 1.0                                   # a bar 4 px wide, moving 24 px to the right
    depth = np.full((H, W), 5.0, np.float32)
    depth[:, 58:62] = 2.0
    motion = np.zeros((H, W, 2), np.float32)
    motion[:, 58:62, 0] = 24.0
    img[:, 90:94] = 0.5                                   # a still post, nearer than the bar's path
    depth[:, 90:94] = 1.0
    out = streak(img, motion, depth, seed=1)
    row = out[20, :, 0]
    lit = np.flatnonzero(row[:86] > 0.02)
    assert lit.min() <= 50 and lit.max() >= 69            # smeared to about 4 + 24 px, centred
    assert row[:86].sum() == pytest.approx(4.0, rel=0.25)  # the bar's light spread, not made
    assert out[20, 90:94, 0] == pytest.approx(0.5)         # the post stays sharp
    assert np.all(out[:, :30] == 0) and np.all(out[:, 100:] == 0)   # far from it, untouched
    still = streak(img, np.zeros_like(motion), depth)
    assert np.array_equal(still, img)


@pytest.mark.slow
def test_a_real_frame_streaks_only_where_the_drummer_moves():
    """The demo's fastest stroke at 160x90: the pass's positions project back onto their own pixels through
    our camera model (so the motion lands where Mitsuba drew the surface), the moving meshes have motion
    and the static ones none, and the smear changes the picture only near that motion."""
    import warnings

    from mvrender import pipeline
    from mvrender.video.streaks import MAX_RADIUS_PX

    warnings.simplefilter("ignore")
    req = pipeline.demo_request()
    song = pipeline.read_song(req)
    sets = ("render.width=160", "render.height=90", "render.spp=4", "render.motion_blur=0.5",
            "render.motion_samples=1", "render.detail=0.4", "render.denoise='off'")
    frames = {}
    for on in (False, True):
        streaks = f"render.motion_streaks={str(on).lower()}"
        cfg = pipeline.config_of(pipeline.Request(midi=req.midi, config="preview",
                                                  overrides=(*sets, streaks)))
        r = pipeline.frame_renderer(song, cfg, song.motion(np.array([11.25])))
        frames[on] = r.render_linear(0)
    st = r.streaks
    sub, track = r._block(0)
    r.scene.apply(sub, 0, track, 0, None)
    aov = np.asarray(r.mi.render(r.scene.scene, integrator=st.pass_, seed=0, spp=1), dtype=np.float32)
    hit = aov[..., 3] > 0
    yy, xx = np.nonzero(hit)
    px = _pixels(aov[hit][:, :3].astype(np.float64), track.to_world[0], float(track.fov[0]), 160, 90)
    assert np.abs(px - np.stack([xx + 0.5, yy + 0.5], axis=1)).max() < 0.75     # within its own pixel
    ends = st._ends(0)
    now, a, b = r.scene.poser.pose(sub, 0), r.scene.poser.pose(ends, 0), r.scene.poser.pose(ends, 1)
    meshes = {i: (f, now[n][0].astype(float), a[n][0].astype(float), b[n][0].astype(float))
              for n, (i, f) in st.faces.items()}
    flow = pixel_motion(aov, meshes, track.to_world[0], float(track.fov[0]))
    speed = np.hypot(flow[..., 0], flow[..., 1])
    moving = np.isin(np.rint(aov[..., 4]).astype(int), [i for i, _ in st.faces.values()])
    assert speed.max() > 4.0 and np.all(speed[~moving] == 0)             # pixels of the stroke, only
    changed = np.abs(frames[True] - frames[False]).max(axis=2) > 1e-4
    assert 0.002 < changed.mean() < 0.2
    near, R = np.zeros_like(changed), MAX_RADIUS_PX
    for y, x in zip(*np.nonzero(speed > 0.5)):
        near[max(0, y - R):y + R + 1, max(0, x - R):x + R + 1] = True
    assert not np.any(changed & ~near)                                   # the rest of the picture as it was


def test_streaks_on_the_scalar_fallback_are_refused_out_loud():
    """scalar_rgb (no libLLVM, no CUDA) cannot run the streaks' pass: the render says so and renders the
    sub-frames as they are, rather than dropping the streaks silently. In a subprocess: the variant is
    process-wide."""
    import subprocess
    import sys

    code = (
        "import warnings, numpy as np\n"
        "from mvrender import pipeline\n"
        "req = pipeline.demo_request(); song = pipeline.read_song(req)\n"
        "cfg = pipeline.config_of(pipeline.Request(midi=req.midi, config='preview', overrides=("
        "'render.width=32', 'render.height=18', 'render.spp=1', 'render.detail=0.2')))\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    r = pipeline.frame_renderer(song, cfg, song.motion(np.array([1.0])), variant='scalar_rgb')\n"
        "print(r.variant, r.streaks, [str(x.message) for x in w if 'motion_streaks' in str(x.message)])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    said = "mvrender: render.motion_streaks needs"
    assert out.stdout.startswith("scalar_rgb None ") and said in out.stdout, out.stdout
