"""Benchmark: frames per minute of the job runner, side by side in one run.

    local, 1 worker  (every core's thread)
    local, 2 workers (every core's thread each: oversubscribed)
    local, 2 workers (the cores split: the default for a job of 48+ frames on a multi-core machine)
    Ray, 2 actors    (1 CPU each) on a local Ray instance bound to 127.0.0.1
    Ray, 2 actors    (2 CPUs each: the default --ray-cpus-per-actor)  [only with >= 4 CPUs]

Each runs the same job (the demo, the same frames, the same config) through ``run_job`` into its own work
dir and MP4, in interleaved rounds (best of each kept: these machines are noisy). Two rates: 'steady'
counts frames per minute from the first finished frame to the last (rendering throughput), 'overall'
from the start (worker start-up and scene loads included).

    .venv/bin/python bench/scaling.py [--frames 24] [--config preview] [--set KEY=VALUE ...] [--no-ray]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEMO_MID = REPO / "demo" / "demo.mid"
DEMO_WAV = REPO / "demo" / "demo.wav"


class Timed:
    """Wraps an executor: records when each frame comes back."""

    def __init__(self, ex):
        self.ex = ex
        self.stamps: list[float] = []

    def next_result(self):
        r = self.ex.next_result()
        self.stamps.append(time.perf_counter())
        return r

    def __getattr__(self, name):
        return getattr(self.ex, name)


def run(label: str, make, plan, frames: range, tmp: Path) -> dict:
    from mvrender.video.jobs import JobSpec, run_job

    spec = JobSpec(name=label, output=tmp / f"{len(os.listdir(tmp))}.mp4",
                   work_dir=tmp / f"w{len(os.listdir(tmp))}", frames=frames,
                   inputs=dict(plan.spec.inputs), quiet=True)
    ex = Timed(make())
    t0 = time.perf_counter()
    run_job(spec, plan.job, ex, audio_path=DEMO_WAV, audio_offset_s=0.0, crf=plan.job.cfg.output.crf,
            preset=plan.job.cfg.output.preset)
    wall = time.perf_counter() - t0
    n = len(frames)
    s = ex.stamps
    steady = (len(s) - 1) / (s[-1] - s[0]) * 60.0 if len(s) > 1 and s[-1] > s[0] else float("nan")
    return {"label": label, "wall": wall, "overall": n / wall * 60.0, "steady": steady,
            "first": s[0] - t0 if s else float("nan")}


def main() -> int:
    warnings.simplefilter("ignore")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--start", type=int, default=48)
    ap.add_argument("--config", default="preview")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved repeats; the best of each (default 2)")
    args = ap.parse_args()

    from mvrender.pipeline import Request, plan_render
    from mvrender.video.executors import LocalExecutor, RayExecutor, local_ray_env

    cores = len(os.sched_getaffinity(0))
    frames = range(args.start, args.start + args.frames)
    results = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plan = plan_render(Request(midi=DEMO_MID, audio=DEMO_WAV, config=args.config,
                           overrides=args.overrides, force=True, output=tmp / "unused.mp4"))
        cfg = plan.job.cfg.render
        print(f"mvrender scaling benchmark: {cores} cores; {len(frames)} frames of the demo at {cfg.width}x"
              f"{cfg.height}, {cfg.spp} spp, {cfg.subframes} sub-frame(s), denoise {cfg.denoise}")
        half = max(1, cores // 2)
        cases = [(f"local, 1 worker x {cores} threads", lambda: LocalExecutor(workers=1, threads=cores)),
                 (f"local, 2 workers x {cores} threads", lambda: LocalExecutor(workers=2, threads=cores)),
                 (f"local, 2 workers x {half} thread(s)", lambda: LocalExecutor(workers=2, threads=half))]
        ray = None
        if not args.no_ray:
            local_ray_env()
            try:
                import ray
            except ImportError:
                print("(ray is not installed: pip install 'mvrender[ray]')")
        if ray is not None:
            ray.init(address="local", num_cpus=cores, include_dashboard=False, _node_ip_address="127.0.0.1",
                     log_to_driver=False, configure_logging=False)
            cases.append(("ray, 2 actors x 1 CPU", lambda: RayExecutor(actors=2, cpus_per_actor=1)))
            if cores >= 4:
                cases.append(("ray, 2 actors x 2 CPUs", lambda: RayExecutor(actors=2, cpus_per_actor=2)))
        runs: dict[str, list[dict]] = {label: [] for label, _ in cases}
        try:
            for k in range(args.rounds):  # interleaved rounds; the best of each case is kept
                for label, make in cases:
                    r = run(label, make, plan, frames, tmp)
                    runs[label].append(r)
                    print(f"  [{k + 1}] {label:30s} steady {r['steady']:6.1f} frames/min   overall "
                          f"{r['overall']:6.1f} frames/min   (wall {r['wall']:.1f} s, first frame after "
                          f"{r['first']:.1f} s)", flush=True)
        finally:
            if ray is not None:
                ray.shutdown()
    for label, _ in cases:
        rs = runs[label]
        if rs:
            results.append({"label": label, "steady": max(r["steady"] for r in rs),
                            "overall": max(r["overall"] for r in rs)})
    base = results[0]
    print("\nbest of each, frames per minute (steady / overall), and relative to 1 local worker:")
    for r in results:
        print(f"  {r['label']:32s} {r['steady']:6.1f} / {r['overall']:6.1f}    "
              f"{r['steady'] / base['steady']:5.2f}x / {r['overall'] / base['overall']:5.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
