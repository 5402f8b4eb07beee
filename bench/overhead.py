"""Benchmark: what the job runner costs on top of path tracing.

    ratio = wall time of `mvrender render … --frames A:B` (a fresh process: start-up, scene load in the
            workers, scene updates, denoise, PNG writes, encode, mux — everything)
          ÷ the sum of the bare `mi.render` times of the same frames of the same scene in one process
            (steady state: the kernel is compiled by a warm-up frame that is not counted)

Target ≤ 1.05. Measured side by side in one run, interleaved, best of ``--rounds`` each (these machines
are noisy; interference only adds time). Each scenario renders n and 2n frames through the CLI (with the
worker count a long job gets here), so the ratio is given for the run and per added frame (the fixed
start-up — imports, worker spawn, scene load, kernel — left out: what a long job tends to). It also prints
the breakdown of a whole frame in one process (its sub-frames' scene updates, mi.render, denoise +
tonemap) and the ratios against whole frames (what the job runner itself adds: start-up, hand-off, PNG
writes, encode, mux), and the CPU-seconds ratio (all processes), which load on the machine disturbs less.

    .venv/bin/python bench/overhead.py                 # scenarios 1-4 below (preview-sized, a few minutes)
    .venv/bin/python bench/overhead.py --scenario 5 --rounds 1   # the final config (a long job), ~10 min
    .venv/bin/python bench/overhead.py --frames 12 --set render.spp=64 --name mine
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEMO_MID = REPO / "demo" / "demo.mid"
DEMO_WAV = REPO / "demo" / "demo.wav"

SCENARIOS = [
    # name, n (the runs render n and 2n frames), config, overrides, workers (None: what a long job gets)
    ("preview (640x360, 4 spp, 1 sub-frame + streaks, OIDN fast)", 24, "preview", [], None),
    ("the old preview (2 sub-frames, no streaks)", 24, "preview",
     ["render.motion_samples=2", "render.motion_streaks=false"], None),
    ("preview, no denoise", 24, "preview", ["render.denoise=off"], None),
    ("640x360, 32 spp, OIDN fast", 6, "preview", ["render.spp=32"], None),
    # the long job: ~100 s a frame here, so 1 and 2 frames, one worker with both cores (two workers
    # would leave one idle on a 1-frame run); about 10 minutes a round
    ("final (1920x1080, 128 spp, 8 sub-frames, OIDN high)", 1, "final", [], 1),
]
DEFAULT_SCENARIOS = (1, 2, 3, 4)


class _TimedMi:
    """Stands in for the mitsuba module inside a FrameRenderer: times every path-tracing mi.render call
    (the AOV passes of the denoiser's guides and of the streaks are overhead, not counted)."""

    def __init__(self, mi):
        self._mi = mi
        self.times: list[float] = []

    def render(self, *a, **k):
        import drjit as dr

        t0, c0 = time.perf_counter(), time.process_time()
        img = self._mi.render(*a, **k)
        dr.eval(img)
        dr.sync_thread()
        if k.get("integrator") is None:
            self.times.append((time.perf_counter() - t0, time.process_time() - c0))
        return img

    def __getattr__(self, name):
        return getattr(self._mi, name)


def bare_pass(job, frames: range) -> list[dict]:
    """In one process: the same scene, the same frames. Per frame: wall and CPU seconds of its mi.render
    calls, and of the whole frame (FrameRenderer.render: sub-frame scene updates + mi.render + denoise +
    tonemap)."""
    import numpy as np

    from mvrender.video.executors import FrameWorker
    from mvrender.video.frames import tonemap

    worker = FrameWorker(job)
    r = worker.renderer
    r.render(frames.start)  # warm-up: compiles (or loads) the kernel; not counted
    timed = _TimedMi(r.mi)
    r.mi = timed
    out = []
    for i in frames:
        timed.times.clear()
        t0, c0 = time.perf_counter(), time.process_time()
        lin = r.render_linear(i)
        t1 = time.perf_counter()
        if r.denoiser is not None:
            lin = r.denoiser(lin)
        np.asarray(tonemap(lin, job.cfg.render.tonemap, job.cfg.render.exposure))
        t2, c2 = time.perf_counter(), time.process_time()
        render = sum(t for t, _ in timed.times)
        out.append({"render": render, "render_cpu": sum(c for _, c in timed.times), "frame": t2 - t0,
                    "frame_cpu": c2 - c0, "update": t1 - t0 - render, "post": t2 - t1})
    r.mi = timed._mi
    return out


def _sum(rows: list[dict], key: str, n: int | None = None) -> float:
    return sum(r[key] for r in rows[:n])


def cli_pass(frames: range, config: str, overrides: list[str], workers: int | None,
             tmp: Path) -> tuple[float, float]:
    """(wall, CPU seconds of it and its children) of `mvrender render` in a fresh process."""
    import resource

    out = tmp / f"o{time.monotonic_ns()}.mp4"
    cmd = [sys.executable, "-m", "mvrender", "render", str(DEMO_MID), "--audio", str(DEMO_WAV),
           "-o", str(out), "--frames", f"{frames.start}:{frames.stop}", "--config", config, "--quiet",
           "--work-dir", str(tmp / f"w{time.monotonic_ns()}")]
    for o in overrides:
        cmd += ["--set", o]
    if workers:
        cmd += ["--workers", str(workers)]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"mvrender render failed:\n{r.stderr}")
    return wall, (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)


def scenario(name: str, n: int, overrides: list[str], config: str, start: int, rounds: int,
             workers: int | None = None) -> dict:
    """Bare frames 2n in one process; `mvrender render` of n and of 2n frames (so the fixed start-up can be
    told from the cost per frame). Best of ``rounds`` for every measurement (interference only adds)."""
    from mvrender.pipeline import Request, plan_render
    from mvrender.video.executors import default_local_workers

    workers = workers or default_local_workers()[0]  # what a long job gets on this machine
    half, full = range(start, start + n), range(start, start + 2 * n)
    bares, cli_n, cli_2n = [], [], []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plan = plan_render(Request(midi=DEMO_MID, audio=DEMO_WAV, config=config, overrides=overrides,
                           force=True, output=tmp / "unused.mp4"))
        for _ in range(rounds):
            bares.append(bare_pass(plan.job, full))
            cli_n.append(cli_pass(half, config, overrides, workers, tmp))
            cli_2n.append(cli_pass(full, config, overrides, workers, tmp))
    best = lambda key, k=None: min(_sum(b, key, k) for b in bares)  # noqa: E731
    b2, b1 = best("render"), best("render", n)
    f2, f1 = best("frame"), best("frame", n)
    w1, w2 = min(w for w, _ in cli_n), min(w for w, _ in cli_2n)
    cpu2 = min(c for _, c in cli_2n)
    print(f"\n{name}: --config {config} " + " ".join(f"--set {o}" for o in overrides)
          + f"; frames {full.start}:{full.stop} (and the first {n})")
    print(f"  bare mi.render          {b2:7.2f} s ({b2 / (2 * n) * 1000:.0f} ms/frame), "
          f"{best('render_cpu'):.2f} s CPU   [passes: "
          + ", ".join(f"{_sum(b, 'render'):.2f}" for b in bares) + "]")
    print(f"  whole frames in-process {f2:7.2f} s: + scene updates "
          f"{best('update') / (2 * n) * 1000:.0f} ms/frame, "
          f"+ denoise & tonemap {best('post') / (2 * n) * 1000:.0f} ms/frame")
    print(f"  mvrender render --workers {workers}: {w1:.2f} s for {n} frames, {w2:.2f} s for {2 * n} "
          f"({cpu2:.2f} s CPU)   [runs: "
          + ", ".join(f"{a:.2f}/{b:.2f}" for (a, _), (b, _) in zip(cli_n, cli_2n)) + "]")
    per_frame = (w2 - w1) / n
    fixed = w1 - n * per_frame
    out = {"name": name, "ratio": w2 / b2, "marginal": (w2 - w1) / (b2 - b1), "runner": w2 / f2,
           "runner_marginal": (w2 - w1) / (f2 - f1), "fixed": fixed, "cpu": cpu2 / best("render_cpu")}
    print(f"  ratio {out['ratio']:.3f} ({2 * n} frames; CPU {out['cpu']:.3f}); per added frame "
          f"{out['marginal']:.3f};  against whole in-process frames {out['runner']:.3f}, per added frame "
          f"{out['runner_marginal']:.3f};  fixed start-up ~{fixed:.1f} s")
    return out


def main() -> int:
    warnings.simplefilter("ignore")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=None,
                    help="n: the runs render n and 2n frames (default: each scenario's)")
    ap.add_argument("--start", type=int, default=48, help="first song frame (default 48)")
    ap.add_argument("--config", default="preview", help="for --set runs (default preview)")
    ap.add_argument("--set", dest="overrides", action="append", default=None, metavar="KEY=VALUE",
                    help="one scenario with these overrides instead of the built-in four")
    ap.add_argument("--name", default="custom")
    ap.add_argument("--rounds", type=int, default=2, help="repeats; the best of each is used (default 2)")
    ap.add_argument("--scenario", type=int, action="append", default=None, metavar="K",
                    help="run built-in scenario K (1-based; repeatable; default 1 2 3 4; 5 is the final "
                    "config, ~10 minutes a round)")
    args = ap.parse_args()
    import os

    print(f"mvrender overhead benchmark: {os.cpu_count()} CPUs; target ratio <= 1.05")
    chosen = args.scenario or DEFAULT_SCENARIOS
    runs = ([(args.name, args.frames or 24, args.config, args.overrides, None)] if args.overrides is not None
            else [(n, args.frames or f, c, o, w) for k, (n, f, c, o, w) in enumerate(SCENARIOS, 1)
                  if k in chosen])
    results = [scenario(n, f, o, c, args.start, args.rounds, w) for n, f, c, o, w in runs]
    print("\nsummary: wall of `mvrender render` / sum of bare mi.render (target <= 1.05): for the run, and"
          " per added frame (start-up excluded: what a long job tends to); then the same against whole"
          " frames rendered in one process (what the job runner itself adds)")
    for r in results:
        print(f"  {r['ratio']:6.3f} run, {r['marginal']:6.3f} per frame | runner {r['runner']:.3f} run, "
              f"{r['runner_marginal']:.3f} per frame | start-up {r['fixed']:.1f} s   {r['name']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
