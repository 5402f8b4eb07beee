"""One `mvrender studio` server (a real subprocess on a free loopback port) and one headless Chromium
(Debian's, driven by playwright; `make setup` installs both) shared by the studio tests.

The server plays the demo song with its WAV, for a copy of the default drummer profile outside poses/:
its pose library lives in a private cache folder (MVRENDER_CACHE_DIR), so a pose edit saved from the page
never touches the shipped poses/ files. Saves go to a private --save-dir.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SONG = REPO / "demo" / "demo.mid"
AUDIO = REPO / "demo" / "demo.wav"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
BROWSER_ARGS = ["--autoplay-policy=no-user-gesture-required", "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist", "--mute-audio"]     # Chromium's own choices here (bench/studio.py)
TINY = ["--set", "render.width=64", "--set", "render.height=36", "--set", "render.spp=2",
        "--set", "render.motion_blur=0.0", "--set", "render.detail=0.4"]


class Server:
    """The studio subprocess: its URL, port, folders and environment."""

    def __init__(self, root: Path):
        self.root = root
        self.save_dir = root / "project"
        self.cache = root / "cache"
        self.profile = root / "drummer" / "default.toml"
        self.profile.parent.mkdir(parents=True)
        shutil.copy(REPO / "poses" / "default.toml", self.profile)
        self.env = {**os.environ, "MVRENDER_CACHE_DIR": str(self.cache)}
        self._seed_pose_library()
        self.log = root / "server.log"            # its stderr (a traceback of a bug shows up there)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mvrender", "studio", str(SONG), "--audio", str(AUDIO), "--profile",
             str(self.profile), "--port", "0", "--save-dir", str(self.save_dir)],
            stdout=subprocess.PIPE, stderr=self.log.open("w"), text=True, env=self.env, cwd=root)
        line = self.proc.stdout.readline()
        if "http://" not in line:
            self.proc.kill()
            raise RuntimeError(f"the studio did not start: {line}{self.log.read_text()}")
        self.url = line.split()[2]
        self.port = int(self.url.rstrip("/").rsplit(":", 1)[1])

    def _seed_pose_library(self) -> None:
        """The shipped library copied to where the profile's copy is looked for (same key: same body)."""
        from mvrender.animation.pose_files import cached_library_path, library_key
        from mvrender.pipeline import Request, kit_and_profile

        previous = os.environ.get("MVRENDER_CACHE_DIR")
        os.environ["MVRENDER_CACHE_DIR"] = str(self.cache)
        try:
            kit, profile = kit_and_profile(Request(midi=SONG, profile=self.profile))
            key = library_key(kit, profile.proportions, profile.spec.stroke_height, profile.grips)
            self.pose_file = cached_library_path(kit, profile.name, key)
        finally:
            if previous is None:
                os.environ.pop("MVRENDER_CACHE_DIR")
            else:
                os.environ["MVRENDER_CACHE_DIR"] = previous
        self.pose_file.parent.mkdir(parents=True)
        shutil.copy(REPO / "poses" / f"{profile.name}.rock.toml", self.pose_file)

    def mvrender(self, *args, timeout: float = 300) -> subprocess.CompletedProcess:
        """A CLI command with the server's environment (its cache), from the server's folder."""
        return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True,
                              text=True, env=self.env, cwd=self.root, timeout=timeout)

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("studio"))
    try:
        yield s
    finally:
        s.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright import sync_api  # in the test extra of pyproject.toml
    if not Path(CHROMIUM).exists():
        pytest.fail("no chromium: `make setup` installs Debian's (.ci/ensure-chromium)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        yield b
        b.close()


class Page:
    """A studio page in the browser, with the console's errors collected."""

    def __init__(self, browser, url: str, query: str = "", size=(1400, 800)):
        self.page = browser.new_page(viewport={"width": size[0], "height": size[1]})
        self.errors: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(url + query)
        self.page.wait_for_function("window.studio && window.studio.ready", timeout=90_000)

    def js(self, expression: str, arg=None):
        return self.page.evaluate(expression, arg)

    def settle(self, frames: int = 3) -> None:
        """Let the page draw a few frames (and its chunk requests land)."""
        self.js("n => new Promise(ok => { const step = k => k ? requestAnimationFrame(() => step(k - 1)) "
                ": ok(); step(n); })", frames)

    def wait_text(self, selector: str, contains: str, timeout: float = 60) -> str:
        end = time.time() + timeout
        while time.time() < end:
            text = self.page.inner_text(selector)
            if contains in text:
                return text
            time.sleep(0.1)
        raise AssertionError(f"{selector} never showed {contains!r}; it shows {text!r}")

    def close(self) -> None:
        self.page.close()


@pytest.fixture
def page(browser, server):
    p = Page(browser, server.url)
    yield p
    p.close()
