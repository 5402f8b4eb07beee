"""Benchmark: what the kit finishes and the club stage cost per frame, against today's look.

For each kit the same frames are rendered by two FrameRenderers in one process, interleaved: the kit as
shipped (finishes, textures, 192-section grooved cymbals, front-head logo) and the same kit with every
look field removed (its ``material`` on plain geometry: the look before finishes). A third pair puts the
shipped rock kit on the club stage against the studio. Whole frames at the preset (sub-frames with their
scene updates, ``mi.render``, denoise, tonemap); the first frame of each renderer (scene load, kernel
compile, textures) is not counted. Median and best of ``--rounds`` × 3 frames each.

    .venv/bin/python bench/finishes.py                       # preview preset, three-quarter rig
    .venv/bin/python bench/finishes.py --rounds 5 --set camera.rig=\\'hihat-close\\'
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEMO_MID = REPO / "demo" / "demo.mid"
TIMES = 6.0 + np.arange(4) / 24.0


def plain(kit):
    """The kit without its look fields (the same file path, so the same shipped pose library)."""
    from mvrender.animation.kit import Kit, Piece

    blank = {f: Piece.model_fields[f].default for f in Piece.LOOK_FIELDS}
    pieces = {n: p.model_copy(update=blank) for n, p in kit.pieces.items()}
    return Kit(kit.spec.model_copy(update={"pieces": pieces}), kit.path, kit._gm, kit._td11)


def renderer(kit_name: str, config: str, sets: list[str], look: bool):
    from mvrender.config import load_config
    from mvrender.pipeline import Request, frame_renderer, kit_and_profile, read_song

    req = Request(midi=DEMO_MID, kit=kit_name)
    kit, profile = kit_and_profile(req)
    song = read_song(req, kit if look else plain(kit), profile)
    r = frame_renderer(song, load_config(config, sets), song.motion(TIMES))
    r.render(0)
    return r


def race(pair: dict, rounds: int) -> dict[str, tuple[list[float], list[float]]]:
    """{name: (wall seconds, CPU seconds of this process) per frame}."""
    out = {name: ([], []) for name in pair}
    for _ in range(rounds):
        for name, r in pair.items():
            for i in (1, 2, 3):
                t, c = time.perf_counter(), time.process_time()
                r.render(i)
                out[name][0].append(time.perf_counter() - t)
                out[name][1].append(time.process_time() - c)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="preview")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--kits", default="rock,jazz,metal")
    args = ap.parse_args()
    sets = ["camera.rig='three-quarter'", *args.sets]
    print(f"{args.config} {' '.join(sets)}: wall seconds per whole frame, median (best)")
    for kit in args.kits.split(","):
        pair = {"today": renderer(kit, args.config, sets, False),
                "finishes": renderer(kit, args.config, sets, True)}
        _report(kit, race(pair, args.rounds))
        del pair
    pair = {"studio": renderer("rock", args.config, sets, True),
            "club": renderer("rock", args.config, sets + ["stage=club"], True)}
    _report("rock, stage", race(pair, args.rounds))


def _report(title: str, times: dict) -> None:
    """Wall seconds, median (best), and the ratio of CPU seconds, which load on the machine disturbs less."""
    (a, (ta, ca)), (b, (tb, cb)) = times.items()
    print(f"  {title:12s} {a} {np.median(ta):.3f} ({min(ta):.3f})  {b} {np.median(tb):.3f} ({min(tb):.3f})  "
          f"wall ratio {np.median(tb) / np.median(ta):.3f} (best {min(tb) / min(ta):.3f})  "
          f"CPU ratio {np.median(cb) / np.median(ca):.3f}", flush=True)


if __name__ == "__main__":
    main()
