"""Benchmark: picture error against time per frame, for the presets and the settings that trade one for
the other (samples, sub-frames, the denoiser and its albedo/normal guides).

Every row renders the same frames of a song (the demo at 6.2 s by default; ``--song`` for another, e.g. a
Groove MIDI file) with one setting and compares each, in linear radiance, with a reference of the same
look: the same config at ``--ref-spp`` samples (1024), sub-frames and all, not denoised. The references
are rendered once and kept in the user cache (``$MVRENDER_CACHE_DIR/bench/``). The rows are timed side
by side, alternating, best of ``--rounds``: wall and CPU seconds of a whole frame in one process (its
sub-frames' scene updates and renders, the guides' pass, the denoiser). relMSE is ``mvrender compare``'s
(mean of (a - b)² / (b² + 0.01)), SSIM on the sRGB luma.

    .venv/bin/python bench/quality.py                          # the demo, preview-sized rows
    .venv/bin/python bench/quality.py --song tests/data/corpus/real_drums/<file>.mid --times 4 9
"""

from __future__ import annotations

import argparse
import hashlib
import time
import warnings
from pathlib import Path

import numpy as np

from mvrender import pipeline
from mvrender.resources import cache_dir
from mvrender.video.compare import relative_mse, ssim

# the continuous blur the sub-frames stand for: the rows marked with it are compared with this look
TRUE_BLUR = ("render.motion_samples=32", "render.motion_streaks=false")
ROWS = [  # name, config, overrides[, the reference's look when not the row's own]
    ("draft", "draft", []),
    ("preview", "preview", []),
    ("preview + aux", "preview", ["render.denoise_aux=true"]),
    ("preview 2 spp", "preview", ["render.spp=2"]),
    ("preview 2 spp + aux", "preview", ["render.spp=2", "render.denoise_aux=true"]),
    ("preview 8 spp", "preview", ["render.spp=8"]),
    ("preview 8 spp + aux", "preview", ["render.spp=8", "render.denoise_aux=true"]),
    ("preview, OIDN high", "preview", ["render.denoise_quality=high"]),
    ("preview, no denoise", "preview", ["render.denoise=off"]),
    ("preview", "preview", [], TRUE_BLUR),
    ("2 sub-frames, ghosts (the old preview)", "preview",
     ["render.motion_samples=2", "render.motion_streaks=false"], TRUE_BLUR),
    ("2 sub-frames + streaks", "preview", ["render.motion_samples=2", "render.motion_streaks=true"],
     TRUE_BLUR),
    ("2 sub-frames, ghosts", "preview", ["render.motion_samples=2", "render.motion_streaks=false"]),
]
LOOK_KEYS = ("render.spp", "render.denoise", "render.denoise_quality", "render.denoise_aux")


def _renderer(song, midi: Path, name: str, overrides: list[str], times: np.ndarray):
    cfg = pipeline.config_of(pipeline.Request(midi=midi, config=name, overrides=tuple(overrides)))
    return cfg, pipeline.frame_renderer(song, cfg, song.motion(times))


def _reference(song, midi: Path, name: str, overrides: list[str], times: np.ndarray,
               spp: int) -> list[np.ndarray]:
    """The look of (config, overrides) at ``spp`` samples, not denoised, per time: cached."""
    look = [o for o in overrides if not o.startswith(LOOK_KEYS)]
    key = hashlib.sha256(repr((midi.read_bytes(), name, look, times.tolist(), spp)).encode()).hexdigest()[:16]
    path = cache_dir() / "bench" / f"reference-{key}.npz"
    if path.exists():
        with np.load(path) as z:
            return [z[f"f{i}"] for i in range(len(times))]
    _, r = _renderer(song, midi, name, [*look, f"render.spp={spp}", "render.denoise=off"], times)
    print(f"  rendering the {spp}-spp reference of {name} {' '.join(look)} ({len(times)} frames) ...",
          flush=True)
    frames = [r.render_linear(i) for i in range(len(times))]
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **{f"f{i}": f for i, f in enumerate(frames)})
    return frames


def _timed(r, i: int) -> tuple[np.ndarray, float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    linear, _ = r.render(i)
    return linear, time.perf_counter() - w0, time.process_time() - c0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--song", type=Path, default=None, help="a MIDI file (default: the demo)")
    ap.add_argument("--times", type=float, nargs="+", default=[6.2], help="seconds of the frames compared")
    ap.add_argument("--ref-spp", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--rows", type=str, default=None, help="comma-separated row numbers (default: all)")
    ap.add_argument("--crop", type=str, default="260,50,440,170",
                    help="x0,y0,x1,y1 of 640x360 for the 'moving' relMSE (default: the demo's hands)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    req = pipeline.demo_request() if args.song is None else pipeline.Request(midi=args.song)
    song = pipeline.read_song(req)
    times = np.asarray(args.times, dtype=np.float64)
    rows = ROWS if args.rows is None else [ROWS[int(k)] for k in args.rows.split(",")]
    print(f"{req.midi.name} at {', '.join(f'{t:g} s' for t in times)}; references at {args.ref_spp} spp")
    setups = []
    for label, name, overrides, *truth in rows:
        cfg, r = _renderer(song, req.midi, name, overrides, times)
        ref = _reference(song, req.midi, name, list(truth[0]) if truth else overrides, times, args.ref_spp)
        label += " (vs 32 sub-frames)" if truth else ""
        r.render(0)                                            # compiles its kernels: not counted
        setups.append((label, cfg, r, ref, [np.inf] * len(times), [np.inf] * len(times), [None] * len(times)))
    for _ in range(args.rounds):
        for _label, _cfg, r, _ref, wall, cpu, images in setups:
            for i in range(len(times)):
                images[i], w, c = _timed(r, i)
                wall[i], cpu[i] = min(wall[i], w), min(cpu[i], c)
    print(f"{'setting':42s} {'size':>9s} {'spp':>4s} {'sub':>3s} {'denoise':>13s} {'s/frame':>8s} "
          f"{'CPU s':>6s} {'relMSE':>8s} {'SSIM':>6s} {'moving':>8s}")
    x0, y0, x1, y1 = (int(v) for v in args.crop.split(","))
    for label, cfg, r, ref, wall, cpu, images in setups:
        rr = cfg.render
        den = "off" if r.denoiser is None else f"{rr.denoise_quality}{'+aux' if r.aov is not None else ''}"
        err = np.mean([relative_mse(a, b) for a, b in zip(images, ref)])
        sim = np.mean([ssim(a, b) for a, b in zip(images, ref)])
        sx, sy = rr.width / 640, rr.height / 360                 # the crop, scaled to the row's size
        box = (slice(int(y0 * sy), int(y1 * sy)), slice(int(x0 * sx), int(x1 * sx)))
        moving = np.mean([relative_mse(a[box], b[box]) for a, b in zip(images, ref)])
        print(f"{label:42s} {rr.width:4d}x{rr.height:<4d} {rr.spp:4d} {r.K:3d} {den:>13s} "
              f"{np.mean(wall):8.3f} {np.mean(cpu):6.2f} {err:8.5f} {sim:6.4f} {moving:8.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
