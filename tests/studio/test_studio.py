"""`mvrender studio` in a real headless Chromium against a real server: the page, playback on the audio
clock, the camera keys, the pose editor, "Render this frame", and what the server refuses."""

from __future__ import annotations

import http.client
import io
import json
import tomllib

import numpy as np
import pytest
from PIL import Image

from tests.studio.conftest import SONG, TINY, Page


def _png(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.float64)


def _request(server, method: str, path: str, body: dict | None = None, host: str | None = None):
    """(status, JSON or bytes) of one raw request (no client-side path normalisation)."""
    c = http.client.HTTPConnection("127.0.0.1", server.port, timeout=120)
    headers = {"Content-Type": "application/json"}
    if host is not None:
        headers["Host"] = host
    c.request(method, path, body=None if body is None else json.dumps(body), headers=headers)
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, (json.loads(data) if r.getheader("Content-Type") == "application/json" else data)


def _seek(page: Page, t: float) -> None:
    page.js("t => { window.studio.audio.pause(); window.studio.audio.currentTime = t; }", t)
    page.page.wait_for_function("t => Math.abs(window.studio.time() - t) < 1e-3 && window.studio.loaded(t)",
                                arg=t, timeout=60_000)
    page.settle(3)


# -- the server ----------------------------------------------------------------------------------------------
def test_the_server_listens_on_127_0_0_1_only(server):
    assert server.url.startswith("http://127.0.0.1:")
    listening = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                if state == "0A" and int(local.rsplit(":", 1)[1], 16) == server.port:
                    listening.append(local.rsplit(":", 1)[0])
    assert listening == ["0100007F"]          # 127.0.0.1, and no IPv6 or wildcard socket
    status, body = _request(server, "GET", "/api/info", host="studio.example.com")
    assert status == 403 and "loopback" in body["error"]


def test_paths_outside_the_save_folders_are_refused(server):
    for path in ("/static/../../pyproject.toml", "/static/%2e%2e/%2e%2e/pyproject.toml",
                 "/static/vendor/../../session.py", "/../mvrender/cli.py"):
        status, body = _request(server, "GET", path)
        assert status == 404, path
    status, body = _request(server, "POST", "/api/save", {"name": "../evil", "config": {}})
    assert status == 400
    assert body["error"] == ("name: '../evil' is not a plain file name (letters, digits, - _ . ; no / or ..)")
    status, body = _request(server, "POST", "/api/save", {"name": "ok", "stage_name": "../../x",
                                                          "config": {}, "stage": {"environment": 0.1}})
    assert status == 400 and "not a plain file name" in body["error"]
    status, body = _request(server, "POST", "/api/save", {"name": "x", "config": "__import__('os')"})
    assert status == 400 and body["error"] == "config: expected a JSON object of {key: value} edits"
    assert not list(server.root.rglob("evil*")) and not list(server.root.parent.glob("x.toml"))


# -- the page ------------------------------------------------------------------------------------------------
def test_the_page_loads_without_console_errors_and_two_times_show_the_kit_differently(page):
    _seek(page, 3.0)
    a = _png(page.page.locator("#live").screenshot())
    drawn = page.js("window.studio.three.renderer.info.render.triangles")
    _seek(page, 9.0)
    b = _png(page.page.locator("#live").screenshot())
    assert page.errors == []
    assert drawn > 15_000                     # the kit and the drummer (decimated), not an empty stage
    assert a.std() > 20 and b.std() > 20                  # a picture, not a cleared canvas
    changed = np.abs(a - b).max(axis=2) > 40
    assert changed.mean() > 0.003                         # the drummer's arms and sticks moved
    assert changed.mean() < 0.2                           # the same shot (the preview's rig): the kit stayed
    # the kit is there: the cymbals' bronze and the shells' red fill a good part of the picture
    red = (a[..., 0] > a[..., 1] + 40) & (a[..., 0] > 90)
    assert red.mean() > 0.05


def test_playback_follows_the_audio_clock(page):
    _seek(page, 2.0)
    page.js("window.studio.audio.play()")
    page.page.wait_for_function("!window.studio.audio.paused && window.studio.audio.currentTime > 2.3")
    samples = page.js("""() => new Promise(ok => { const out = []; const s = window.studio;
        const step = () => { out.push([s.time(), s.audio.currentTime]); out.length < 40 ? setTimeout(step, 40)
        : ok(out); }; step(); })""")
    t = np.array(samples)
    assert t[-1, 1] - t[0, 1] > 0.8                      # the audio played on
    assert np.abs(t[:, 0] - t[:, 1]).max() < 0.11        # and the animation clock is the audio's
    page.js("window.studio.audio.pause()")
    frozen = page.js("window.studio.time()")
    page.settle(5)
    assert page.js("window.studio.time()") == frozen     # paused audio: the animation stops too
    page.js("window.studio.audio.playbackRate = 0.5; window.studio.audio.play()")
    start = page.js("[window.studio.time(), performance.now()]")
    page.page.wait_for_timeout(1200)
    end = page.js("[window.studio.time(), performance.now()]")
    rate = (end[0] - start[0]) / ((end[1] - start[1]) / 1000)
    assert 0.3 < rate < 0.7                               # half speed
    page.js("window.studio.audio.pause(); window.studio.audio.playbackRate = 1")


def test_the_timeline_scrubs_and_a_bar_range_loops(page):
    box = page.page.locator("#timeline").bounding_box()
    page.page.mouse.click(box["x"] + box["width"] * 0.5, box["y"] + box["height"] / 2)
    duration = page.js("window.studio.info.duration_s")
    assert page.js("window.studio.audio.currentTime") == pytest.approx(duration / 2, abs=duration / 100)
    bars = page.js("window.studio.info.bars")
    page.page.check("#loop")
    page.page.fill("#loop-from", "2")
    page.page.fill("#loop-to", "2")
    page.js("t => { window.studio.audio.currentTime = t; window.studio.audio.play(); }", bars[2] - 0.3)
    page.page.wait_for_function("b => { const t = window.studio.time(); return t > b[1] && t < b[1] + 0.5 "
                                "&& !window.studio.audio.paused; }", arg=bars, timeout=10_000)
    page.js("window.studio.audio.pause()")               # bar 2 came round again: the loop jumped back


def test_apply_draws_the_director_s_new_shots_on_the_timeline(page):
    """A director edit applied (a cut on every bar's downbeat) changes the shots, and the timeline shows
    them at once (it is redrawn only when what it shows changes)."""
    timeline = page.page.locator("#timeline")
    shots, before = page.js("window.studio.info.shots.length"), _png(timeline.screenshot())
    try:
        page.js("() => { window.studio.configEdits['camera.director.phrase_bars'] = 1; }")
        page.js("() => { document.getElementById('message').textContent = ''; }")
        page.page.click("#apply")
        page.wait_text("#message", "applied")
        assert page.js("window.studio.info.shots.length") > shots
        page.settle(2)
        assert np.abs(_png(timeline.screenshot()) - before).max() > 50     # new cut marks drawn
    finally:
        page.js("() => { delete window.studio.configEdits['camera.director.phrase_bars']; "
                "document.getElementById('message').textContent = ''; }")
        page.page.click("#apply")
        page.wait_text("#message", "applied")


def test_the_url_opens_the_page_at_a_moment_and_playing(browser, server):
    p = Page(browser, server.url, "?t=12.5&play=1")
    try:
        t = p.js("window.studio.time()")
        assert 12.5 <= t < 14.0 and p.js("!window.studio.audio.paused")
        assert p.errors == []
    finally:
        p.close()


# -- the camera: a key saved from the page -------------------------------------------------------------------
def test_a_bad_value_shows_its_message_in_the_page_and_writes_nothing(page, server):
    page.page.fill("#fov", "500")
    page.page.dispatch_event("#fov", "change")
    page.page.click("nav button[data-tab=save]")
    page.page.fill("#save-name", "wide")
    page.page.click("#save")
    text = page.wait_text("#message", "out of range")
    assert text == "project/configs/wide.toml: camera.fov: 500 is out of range 1..179"
    assert not (server.save_dir / "configs" / "wide.toml").exists()


def test_a_camera_key_saved_from_the_page_validates_and_renders(page, server):
    _seek(page, 4.0)
    page.page.select_option("#view-mode", "free")
    rig_view = page.js("window.studio.camera()")
    box = page.page.locator("#live").bounding_box()          # orbit: drag across the live view
    page.page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.5)
    page.page.mouse.down()
    page.page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.45, steps=8)
    page.page.mouse.up()
    page.settle(3)
    orbited = page.js("window.studio.camera()")
    assert np.linalg.norm(np.subtract(orbited["position"], rig_view["position"])) > 0.3
    np.testing.assert_allclose(orbited["target"], rig_view["target"], atol=1e-6)   # about the same point
    page.page.click("#add-key")
    key = page.js("window.studio.camera()")
    page.page.click("nav button[data-tab=save]")
    page.page.fill("#save-name", "keyed")
    page.page.click("#save")
    page.wait_text("#message", "saved")
    path = server.save_dir / "configs" / "keyed.toml"
    doc = tomllib.loads(path.read_text())
    assert doc["camera"]["rig"] == "path" and len(doc["camera"]["path"]) == 1
    assert doc["camera"]["path"][0]["time"] == 4.0
    np.testing.assert_allclose(doc["camera"]["path"][0]["position"], key["position"], atol=1e-3)
    out = server.root / "keyed.png"
    r = server.mvrender("still", SONG, "--time", "4", "--config", path, *TINY, "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    shown = json.loads(r.stdout)
    assert shown["rig"] == "path"
    np.testing.assert_allclose(shown["camera"]["position"], key["position"], atol=1e-3)
    assert np.asarray(Image.open(out)).std() > 5


# -- the pose editor -----------------------------------------------------------------------------------------
def _first_hit(server, limb: str, kind: str) -> float:
    status, info = _request(server, "GET", "/api/info")
    return next(e["t"] for e in info["events"] if e["limb"] == limb and e["type"] == kind)


def test_a_pose_edit_saved_from_the_page_changes_the_pose_file_and_the_still_and_reverts(page, server):
    t = _first_hit(server, "R", "SNARE")
    before_still = server.root / "before.png"
    r = server.mvrender("still", SONG, "--time", t, "--profile", server.profile, *TINY, "-o", before_still)
    assert r.returncode == 0, r.stderr
    before = server.pose_file.read_text()
    page.page.click("nav button[data-tab=pose]")
    page.page.select_option("#pose-limb", "R")
    page.page.select_option("#pose-type", "SNARE")
    page.page.select_option("#pose-table", "down")
    page.wait_text("#pose-info", "tip → hit point: 0.")   # the solved pose: on the hit point
    slider = page.page.locator('#sliders input[data-joint="shoulder.R"][data-axis="rx"]')
    value = slider.evaluate("el => +el.value")
    slider.evaluate("(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", value - 25)
    page.page.wait_for_function("window.studio.lastPose.distance_mm > 50")   # the tip left the snare
    shown = page.js("window.studio.lastPose.distance_mm")
    assert page.page.inner_text("#pose-info").startswith(f"tip → hit point: {shown:.1f} mm")
    page.page.click("#pose-save")
    page.wait_text("#message", "saved the hand edit")
    after = server.pose_file.read_text()
    assert after != before
    entry = tomllib.loads(after)["down"]["R.SNARE"]
    assert entry["solved"] == "edited"
    assert entry["shoulder.R"][0] == pytest.approx(value - 25, abs=0.05)
    after_still = server.root / "after.png"
    r = server.mvrender("still", SONG, "--time", t, "--profile", server.profile, *TINY, "-o", after_still)
    assert r.returncode == 0, r.stderr
    diff = np.abs(np.asarray(Image.open(before_still), float) - np.asarray(Image.open(after_still), float))
    assert diff.mean() > 0.5                                      # the arm is elsewhere in the render
    page.page.click("#pose-revert")                               # and back to the solved pose
    page.wait_text("#message", "reverted in")
    reverted = tomllib.loads(server.pose_file.read_text())["down"]["R.SNARE"]
    solved = tomllib.loads(before)["down"]["R.SNARE"]
    assert reverted["solved"] == solved["solved"] != "edited"
    for joint in ("clavicle.R", "shoulder.R", "elbow.R", "wrist.R"):
        np.testing.assert_allclose(reverted[joint], solved[joint], atol=1e-3)
    page.page.wait_for_function("window.studio.lastPose.distance_mm < 1")


def test_dragging_the_tip_with_the_mouse_moves_it_and_the_ik_follows(page):
    """A real drag in the live view: press on the gizmo at the stick tip, move the mouse 60 px up, let go;
    the tip leaves the hit point and the arm's angles follow it."""
    page.page.click("nav button[data-tab=pose]")
    page.page.select_option("#pose-limb", "R")
    page.page.select_option("#pose-type", "HIGHTOM")
    page.page.select_option("#pose-table", "down")
    page.page.click("#pose-drag")
    page.page.wait_for_function("window.studio.lastPose && window.studio.lastPose.distance_mm < 3")
    page.settle(3)
    sliders = "() => [...document.querySelectorAll('#sliders input')].map((e) => +e.value)"
    before, angles = page.js("window.studio.lastPose"), page.js(sliders)
    box = page.page.locator("#live").bounding_box()
    ndc = page.js("""() => { const s = window.studio.three;
        const p = s.scene.getObjectByName('tip-marker').position.clone().project(s.camera);
        return [p.x, p.y]; }""")
    x, y = box["x"] + (ndc[0] + 1) / 2 * box["width"], box["y"] + (1 - ndc[1]) / 2 * box["height"]
    page.page.mouse.move(x, y)
    page.page.mouse.down()
    for k in range(1, 13):
        page.page.mouse.move(x, y - 5 * k)
    page.page.mouse.up()
    page.page.wait_for_function("d => window.studio.lastPose.distance_mm > d + 20", arg=before["distance_mm"])
    after = page.js("window.studio.lastPose")
    assert after["tip"][1] > before["tip"][1] + 0.02                    # up, in metres
    moved = np.abs(np.subtract(page.js(sliders), angles)).max()
    assert moved > 1.0                                                  # degrees: the arm followed
    page.page.click("#pose-leave")


def test_the_pose_editor_reports_collisions_and_follows_a_dragged_tip(server):
    status, info = _request(server, "GET", "/api/info")
    entry = next(p for p in info["poses"]
                 if (p["table"], p["limb"], p["type"]) == ("down", "L", "HIHATCLOSED"))
    body = {"table": "down", "limb": "L", "type": "HIHATCLOSED", "angles": entry["angles"]}
    status, solved = _request(server, "POST", "/api/pose/eval", body)
    assert status == 200 and solved["distance_mm"] < 2.5
    snare = next(p for p in info["poses"] if (p["table"], p["limb"], p["type"]) == ("down", "L", "SNARE"))
    status, on_snare = _request(server, "POST", "/api/pose/eval", {**body, "type": "SNARE",
                                                                  "angles": snare["angles"]})
    target = [on_snare["hit"][0], on_snare["hit"][1] - 0.06, on_snare["hit"][2]]   # 6 cm into the snare
    status, moved = _request(server, "POST", "/api/pose/follow", {**body, "target": target})
    assert status == 200
    status, sunk = _request(server, "POST", "/api/pose/eval", {**body, "angles": moved["angles"]})
    assert np.linalg.norm(np.subtract(sunk["tip"], target)) < 0.005       # the IK followed the tip
    assert "stick.L / snare" in sunk["collisions"]                        # and the stick went through
    up = next(p for p in info["poses"] if (p["table"], p["limb"], p["type"]) == ("up", "L", "HIHATCLOSED"))
    status, loop = _request(server, "POST", "/api/pose/loop", {"limb": "L", "type": "HIHATCLOSED",
                                                               "down": entry["angles"], "up": up["angles"]})
    frames = np.frombuffer(loop, "<f4").reshape(36, info["nodes"], 16)     # a stroke: UP → DOWN → UP
    moved = np.abs(frames - frames[0]).max(axis=(1, 2))
    assert status == 200 and moved[0] == 0 and moved[18] == moved.max() > 0.01
    out_of_limits = [row[:] for row in entry["angles"]]
    out_of_limits[2][0] = 400.0
    status, refused = _request(server, "POST", "/api/pose/eval", {**body, "angles": out_of_limits})
    assert status == 400 and refused["error"].startswith("elbow.L.rx: 400 is out of range")


# -- "Render this frame" -------------------------------------------------------------------------------------
def test_render_this_frame_shows_a_path_traced_still_of_the_same_view(page):
    _seek(page, 6.0)
    page.page.click("#render")
    page.page.wait_for_function("window.studio.renders.length > 0", timeout=120_000)
    done = page.js("window.studio.renders[0]")
    still = page.page.locator("#still")
    size = still.evaluate("img => [img.naturalWidth, img.naturalHeight]")
    assert size == [480, 270] and done["time"] == pytest.approx(6.0, abs=1e-6)
    assert page.errors == []
    # the two views line up: the draft and the live view agree where things are (coarse luminance)
    live = _png(page.page.locator("#live").screenshot())
    drawn = _png(still.screenshot())

    def coarse(img):
        g = Image.fromarray(img.astype(np.uint8)).convert("L").resize((32, 18), Image.BILINEAR)
        a = np.asarray(g, dtype=np.float64)
        return (a - a.mean()) / a.std()

    assert float(np.mean(coarse(live) * coarse(drawn))) > 0.5


# -- lights --------------------------------------------------------------------------------------------------
def test_lights_edited_in_the_page_save_as_a_stage_that_the_saved_config_names(page, server):
    from mvrender.config import load_config
    from mvrender.scene.stage import load_stage

    page.page.click("nav button[data-tab=lights]")
    radiance = page.page.locator('input[data-key="lights.0.radiance"]')
    radiance.fill("-1")
    radiance.dispatch_event("change")
    page.page.click("nav button[data-tab=save]")
    page.page.fill("#save-name", "lit")
    page.page.fill("#save-stage", "lit-stage")
    page.page.click("#save")
    assert page.wait_text("#message", "out of range") == \
        "project/scenes/lit-stage.toml: lights.0.radiance: -1 is out of range >= 0"
    assert not (server.save_dir / "scenes").exists() or not list((server.save_dir / "scenes").iterdir())
    page.page.click("nav button[data-tab=lights]")
    radiance.fill("3.5")
    radiance.dispatch_event("change")
    page.page.click("nav button[data-tab=save]")
    page.page.click("#save")
    page.wait_text("#message", "saved")
    cfg = load_config(server.save_dir / "configs" / "lit.toml")
    assert cfg.stage == "project/scenes/lit-stage.toml"          # as a render from the project names it
    stage = load_stage(server.root / cfg.stage)
    assert stage.lights[0].radiance == 3.5 and stage.name == "lit-stage"


def _apply_lights(page) -> None:
    """Click the lights' Apply and wait until the page has applied them."""
    page.js("() => { document.getElementById('message').textContent = ''; }")
    page.page.click("#apply-lights")
    page.wait_text("#message", "applied")


def test_a_light_applied_in_the_page_lights_the_live_view(page):
    """The live view draws the stage's lights as edited (in the software quality, summed at the vertices):
    the key panel four times as bright lights the kit and the drummer brighter."""
    _seek(page, 3.0)
    before = _png(page.page.locator("#live").screenshot())
    page.page.click("nav button[data-tab=lights]")
    radiance = page.page.locator('input[data-key="lights.0.radiance"]')
    old = radiance.input_value()
    for value, name in ((str(4 * float(old)), "brighter"), (old, "as before")):
        radiance.fill(value)
        radiance.dispatch_event("change")
        _apply_lights(page)
        page.settle(3)
        if name == "brighter":
            after = _png(page.page.locator("#live").screenshot())
    lit = before.mean(axis=2) > 30                               # the kit and the drummer, not the dark
    assert lit.mean() > 0.2
    assert after.mean(axis=2)[lit].mean() > before.mean(axis=2)[lit].mean() + 15


def test_music_driven_cue_lights_show_in_the_live_view(page, server):
    """Cues switched on in the page: the server sends each cue spot's intensity over every chunk (as the
    render writes them) and the live view shows the colour wash; switched off, it is gone again."""
    _seek(page, 6.0)
    page.page.click("nav button[data-tab=lights]")
    shots = []
    for on in (False, True, False):       # (the first Apply also applies the edits of the tests above)
        page.page.set_checked("#cues-enabled", not on)              # (a change event either way)
        page.page.set_checked("#cues-enabled", on)
        _apply_lights(page)
        page.settle(4)
        shots.append(_png(page.page.locator("#live").screenshot()))
        if on:
            cues = page.js("window.studio.info.cues.map((c) => c.name)")
            status, data = _request(server, "GET", "/api/cues/1")
    assert status == 200 and {"cue_wash_0", "cue_wash_1", "cue_wash_2"} <= set(cues)
    level = np.frombuffer(data, "<f4").reshape(-1, len(cues), 3)
    assert len(level) == 4 * 60 + 1 and level[:, cues.index("cue_wash_2")].max() > 1.0
    assert page.js("window.studio.info.cues.length") == 0
    before, lit, after = shots
    assert np.abs(lit - before).max(axis=2).mean() > 3                  # the wash lit the stage
    assert np.abs(after - before).max(axis=2).mean() < 0.5              # and off again


def test_the_server_logged_no_error(server):
    """Last in this file: nothing the tests above asked for raised inside the server (a bug answers 500
    and prints its traceback there)."""
    assert "Traceback" not in server.log.read_text()
