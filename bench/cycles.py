"""Benchmark: our renderer against Blender's Cycles on the same frame, at equal image error.

One frame of the demo song (``--time``) is exported with ``mvrender export`` (glTF) and imported into
Blender (bench/cycles_blender.py, in the bpy venv); Cycles renders it on the CPU, and ours renders the
same frame (pipeline.frame_renderer) in this process, both at ``--size`` with the same threads, at a few
sample counts, without and with their OIDN denoisers (OIDN on the colour alone on both sides). Each is
compared with a ``--ref-spp`` reference of its own renderer (relMSE, video/compare.py); the time each
needs to reach the same relMSE (Cycles' at 16 spp) is read off its (time, relMSE) curve (log-log
interpolation), and the ratio Cycles / ours is printed, in wall seconds and in CPU seconds of the
rendering process (the steadier of the two on a shared machine); each point is the best of
``--repeats`` renders. Scene loading and Blender's import are not timed; a render is (Cycles' includes
its scene sync, ours the scene update).

Where the two scenes differ: Cycles gets the export's metallic-roughness materials (no clear coat,
layered blends mixed, base colour textures kept, roughness and normal maps as their mean), the human
skinned linearly (ours: dual quaternions), its 1.5-pixel Blackman-Harris filter (ours: the pipeline's
own, a Gaussian without the denoiser and a 1-pixel box with it, so the noise stays independent per pixel
as OIDN expects; each mode against a reference with its filter) and the formats' lights rebuilt from
their extras (the same panels, powers from our radiance); max bounces = our max_depth - 1.

    .venv/bin/python bench/cycles.py                     # 320x180, a few minutes on 2 idle cores
    .venv/bin/python bench/cycles.py --size 640x360 --spp 4,8,16,32,64 --ref-spp 1024
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mvrender.pipeline import config_of, demo_request, export, frame_renderer, read_song  # noqa: E402
from mvrender.video.compare import relative_mse  # noqa: E402

BLENDER_PYTHON = Path(__file__).resolve().parents[1] / ".venv" / "blender" / "bin" / "python"


def _renderer(req, time_s: float, denoise: bool):
    """A FrameRenderer of the one frame: its film's pixel filter is our pipeline's for that mode (a
    Gaussian without the denoiser; with it, a 1-pixel box, so the noise stays per pixel as OIDN expects)."""
    req = replace(req, overrides=req.overrides + (f"render.denoise={'pyoidn' if denoise else 'off'}",))
    song = read_song(req)
    return frame_renderer(song, config_of(req), song.motion(np.array([time_s])), variant=req.variant)


def ours(req, time_s: float, spps: list[int], ref_spp: int, repeats: int) -> tuple[dict, dict]:
    """{(spp, denoised): (wall s, CPU s, image)} of our renderer, best of ``repeats``, and {denoised:
    the reference at ``ref_spp`` with that mode's pixel filter}."""
    from mvrender.video.frames import make_denoiser

    out, refs = {}, {}
    for den in (False, True):
        renderer = _renderer(req, time_s, den)
        denoiser = make_denoiser("pyoidn", renderer.variant, "high") if den else None

        def render(spp: int, seed: int) -> np.ndarray:
            renderer.spp_k = [spp]
            img = renderer.render_linear(0, seed=seed)
            return denoiser(img) if denoiser is not None else img

        render(1, 99)                              # kernels compiled before anything is timed
        for spp in spps:
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                img = render(spp, 7)
                timed = (time.perf_counter() - t0, time.process_time() - c0, img)
                if (spp, den) not in out or timed[1] < out[(spp, den)][1]:
                    out[(spp, den)] = timed
        t0 = time.perf_counter()
        renderer.spp_k = [ref_spp]
        refs[den] = renderer.render_linear(0, seed=12345)
        print(f"ours: reference {ref_spp} spp in {time.perf_counter() - t0:.1f} s", flush=True)
    return out, refs


def cycles(glb: Path, work: Path, renderer, time_s: float, fps: float, spps: list[int], ref_spp: int,
           threads: int, repeats: int) -> tuple[dict, np.ndarray]:
    """The same through Blender: {(spp, denoised): (wall s, CPU s, image)}, best of ``repeats``, and
    the reference."""
    from mvrender.video.exr import read_exr

    cfg = renderer.cfg
    rig, _, _ = renderer.staging.shot(time_s)
    track = renderer.camera(0)
    jobs = [{"spp": s, "denoise": d, "out": str(work / f"cycles_{s}_{int(d)}_{k}.exr")}
            for s in spps for d in (False, True) for k in range(repeats)]
    jobs.append({"spp": ref_spp, "denoise": False, "out": str(work / "cycles_ref.exr")})
    job = {"file": str(glb), "time_s": time_s, "fps": fps, "xfov_deg": float(track.fov[0]),
           "camera": f"camera.{rig}", "width": cfg.render.width, "height": cfg.render.height,
           "max_bounces": cfg.render.max_depth - 1, "threads": threads, "seed": 7, "renders": jobs,
           "report": str(work / "cycles.json")}
    (work / "job.json").write_text(json.dumps(job))
    r = subprocess.run([str(BLENDER_PYTHON), str(Path(__file__).with_name("cycles_blender.py")),
                        str(work / "job.json")], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"Blender failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    report = json.loads((work / "cycles.json").read_text())
    times, cpu = report["times"], report["cpu"]
    out: dict = {}
    for j, t, c in zip(jobs[:-1], times, cpu):
        key = (j["spp"], j["denoise"])
        if key not in out or c < out[key][1]:
            out[key] = (t, c, read_exr(Path(j["out"])))
    print(f"cycles: reference {ref_spp} spp in {times[-1]:.1f} s", flush=True)
    return out, read_exr(Path(jobs[-1]["out"]))


def time_at(curve: list[tuple[float, float]], target: float) -> float:
    """Seconds to reach relMSE ``target`` on a curve of (seconds, relMSE) by log-log interpolation
    (extrapolated from the last two points outside it)."""
    t, e = (np.log(np.array(x)) for x in zip(*sorted(curve)))
    k = int(np.clip(np.searchsorted(-e, -np.log(target)), 1, len(e) - 1))
    u = (np.log(target) - e[k - 1]) / (e[k] - e[k - 1])
    return float(np.exp(t[k - 1] + u * (t[k] - t[k - 1])))


def report(mine: dict, mine_refs: dict, theirs: dict, theirs_ref, spps: list[int], args, w: int,
           h: int) -> None:
    """The table of both curves, and the times to the same relMSE (wall and CPU seconds)."""
    print(f"\n{w}x{h}, frame at {args.time} s of the demo, {args.threads} threads each; relMSE against "
          f"each renderer's own {args.ref_spp}-spp reference; wall s (CPU s)\n")
    print(f"{'spp':>5} {'denoise':>8} {'ours':>15} {'ours relMSE':>12} {'Cycles':>15} {'Cycles relMSE':>14}")
    curves: dict = {}
    for (spp, den), (t_m, c_m, img_m) in mine.items():
        t_c, c_c, img_c = theirs[(spp, den)]
        e_m, e_c = relative_mse(img_m, mine_refs[den]), relative_mse(img_c, theirs_ref)
        for who, t, c, e in (("ours", t_m, c_m, e_m), ("cycles", t_c, c_c, e_c)):
            curves.setdefault((who, den, "wall"), []).append((t, e))
            curves.setdefault((who, den, "cpu"), []).append((c, e))
        print(f"{spp:5d} {'OIDN' if den else '-':>8} {t_m:7.2f} ({c_m:6.2f}) {e_m:12.5f} "
              f"{t_c:7.2f} ({c_c:6.2f}) {e_c:14.5f}")
    print()
    for den in (False, True):
        errors = [e for _, e in curves[("cycles", den, "wall")]]
        target = errors[spps.index(16)] if 16 in spps else float(np.median(errors))
        label = "with OIDN" if den else "without denoiser"
        line = [f"{label:>17}: to relMSE {target:.5f}"]
        for clock in ("wall", "cpu"):
            t_m = time_at(curves[("ours", den, clock)], target)
            t_c = time_at(curves[("cycles", den, clock)], target)
            line.append(f"{clock} {t_m:.2f} s ours, {t_c:.2f} s Cycles: Cycles / ours = {t_c / t_m:.2f}x")
        print("; ".join(line))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--time", type=float, default=6.25,
                    help="seconds into the demo song (a frame of the 24 fps export)")
    ap.add_argument("--size", default="320x180")
    ap.add_argument("--spp", default="4,8,16,32", help="sample counts of the curves")
    ap.add_argument("--ref-spp", type=int, default=256)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2, help="each point: the best of this many renders")
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.size.split("x"))
    spps = [int(s) for s in args.spp.split(",")]
    fps = 24.0
    req = demo_request(config="preview", overrides=(
        f"render.width={w}", f"render.height={h}", "render.motion_blur=0", "render.sampler=multijitter"))
    work = Path(tempfile.mkdtemp(prefix="mvrender-cycles-"))
    glb = work / "frame.glb"
    export(replace(req, output=glb, no_audio=True), fps=fps)
    theirs, theirs_ref = cycles(glb, work, _renderer(req, args.time, False), args.time, fps, spps,
                                args.ref_spp, args.threads, args.repeats)
    mine, mine_refs = ours(req, args.time, spps, args.ref_spp, args.repeats)
    report(mine, mine_refs, theirs, theirs_ref, spps, args, w, h)
    print(f"\nfiles in {work}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
