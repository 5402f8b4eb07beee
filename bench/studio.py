"""Benchmark: the studio page in headless Chromium (Debian's, through playwright), as tests/studio runs it.

    fps     frames the page draws per second of playback, over ``--seconds`` of the demo song played with
            its audio (the animation on the audio clock), at a ``--size`` view (1280x720 by default), for
            the page's qualities: "fast" (lit at the vertices, decimated meshes, a drawing buffer of half
            the view's pixels across: the page's choice on a software WebGL such as SwiftShader here),
            "fast@1" (the same at every pixel, ``?scale=1``) and "full" (physically based materials with
            an environment, every pixel); in Chromium as it runs here by itself (software compositing)
            and, for comparison, with the page composited through SwiftShader too; ``--trials``
            playbacks of each, in turn
    render  "Render this frame": from the click to the path-traced draft shown beside the live view
            (seconds; the first render loads Mitsuba's scene), ``--renders`` times

    .venv/bin/python bench/studio.py                  # rock kit, 1280x720, 6 s of playback, 2 renders
    .venv/bin/python bench/studio.py --kit jazz --size 1920x1080
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Chromium as it runs here by itself: with no GPU it composites the page in software and runs WebGL on
# SwiftShader (--enable-unsafe-swiftshader lets it). BROWSERS["gl-compositing"] forces ANGLE's SwiftShader
# backend, which also composites the page through SwiftShader: ~30 ms more a frame on this machine.
ARGS = ["--autoplay-policy=no-user-gesture-required", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
        "--mute-audio"]
BROWSERS = {"default": ARGS, "gl-compositing": ARGS + ["--use-angle=swiftshader"]}


def _server(kit: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "mvrender", "studio", str(REPO / "demo" / "demo.mid"),
                             "--audio", str(REPO / "demo" / "demo.wav"), "--kit", kit, "--port", "0"],
                            stdout=subprocess.PIPE, text=True, cwd=REPO)
    line = proc.stdout.readline()
    if "http://" not in line:
        proc.kill()
        raise SystemExit(f"the studio did not start: {line}")
    return proc, line.split()[2]


def _fps(browser, url: str, size: str, quality: str, seconds: float) -> tuple[float, str]:
    page = browser.new_page(viewport={"width": 1800, "height": 1000})
    quality, _, scale = quality.partition("@")        # "fast@1": the fast quality at every pixel
    page.goto(f"{url}?t=1&play=1&size={size}&quality={quality}" + (f"&scale={scale}" if scale else ""))
    page.wait_for_function("window.studio && window.studio.ready", timeout=120_000)
    page.wait_for_timeout(1000)                          # past the first frames (shader compiles)
    f0, t0 = page.evaluate("[window.studio.frames, performance.now()]")
    page.wait_for_timeout(seconds * 1000)
    f1, t1 = page.evaluate("[window.studio.frames, performance.now()]")
    gl = page.evaluate("""() => { const gl = window.studio.three.renderer.getContext();
        const e = gl.getExtension('WEBGL_debug_renderer_info');
        return e ? gl.getParameter(e.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER); }""")
    buffer = page.evaluate("[document.getElementById('live').width, document.getElementById('live').height]")
    page.close()
    return (f1 - f0) / ((t1 - t0) / 1000), f"{gl}; drawing buffer {buffer[0]}x{buffer[1]}"


def _renders(browser, url: str, n: int) -> list[tuple[float, float]]:
    page = browser.new_page(viewport={"width": 1800, "height": 1000})
    page.goto(f"{url}?t=6")
    page.wait_for_function("window.studio && window.studio.ready", timeout=120_000)
    out = []
    for k in range(n):
        page.click("#render")
        page.wait_for_function(f"window.studio.renders.length > {k}", timeout=600_000)
        r = page.evaluate(f"window.studio.renders[{k}]")
        out.append((r["ms"] / 1000, r["server_s"]))
    page.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kit", default="rock")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--trials", type=int, default=3, help="playbacks per row, taken in turn (median shown)")
    ap.add_argument("--renders", type=int, default=2)
    a = ap.parse_args()
    from playwright.sync_api import sync_playwright

    rows = [("default", "fast"), ("default", "fast@1"), ("default", "full"), ("gl-compositing", "fast")]
    proc, url = _server(a.kit)
    try:
        with sync_playwright() as p:
            browsers = {b: p.chromium.launch(executable_path="/usr/bin/chromium", args=BROWSERS[b])
                        for b in dict(rows)}
            got: dict = {row: [] for row in rows}
            for _ in range(a.trials):          # in turn, so a load on the machine falls on every row
                for row in rows:
                    got[row].append(_fps(browsers[row[0]], url, a.size, row[1], a.seconds))
            for (browser, quality), runs in got.items():
                fps = sorted(f for f, _ in runs)
                print(f"playback, {a.kit} kit, {a.size}, quality {quality}, Chromium {browser}: "
                      f"{statistics.median(fps):.1f} fps (trials {', '.join(f'{f:.1f}' for f in fps)}; "
                      f"{runs[0][1]})")
            for k, (page_s, server_s) in enumerate(_renders(browsers["default"], url, a.renders)):
                print(f"render this frame #{k + 1}: {page_s:.2f} s from the click to the image "
                      f"({server_s:.2f} s rendering on the server)")
            for b in browsers.values():
                b.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    with open("/proc/loadavg") as f:
        print(f"load average after the run: {f.read().split()[0]} on {__import__('os').cpu_count()} cores")


if __name__ == "__main__":
    main()
