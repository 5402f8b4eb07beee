"""Drum transcription measured on audio nobody here synthesised: every Groove MIDI Dataset performance of
the corpus (tests/data/corpus/real_drums) through FluidSynth with fluid-soundfont-gm, alone and with the
bass and chords of a Freedoom song under it (-6 dB), scored with mir_eval's onset F-measure (±50 ms) per
class. The files looked at closely while the transcriber was designed (tests/transcribe/groove.py
TUNED_ON) are marked and left out of the held-out totals.

    .venv/bin/python bench/transcribe.py [--seconds 90] [--files funk,gospel] [--weights other.npz]

Prints one row per file and mix (F per class, the reference count in brackets; the beats' F-measure
against the file's own tempo map, mir_eval ±70 ms, and the tempo found over the played one) and the
pooled F (matches, references and estimates summed over the files) of the held-out files and of the
tuned ones, with their mean beat F (over the files long enough to score: 6 s and more).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from mvrender.transcribe import transcribe_file  # noqa: E402
from mvrender.transcribe.network import WEIGHTS_ENV  # noqa: E402
from tests.transcribe.groove import (  # noqa: E402
    ACCOMPANIMENTS,
    CLASSES,
    CORPUS,
    SPLITS,
    TUNED_ON,
    by_class,
    groove_clip,
    have_fluidsynth,
    reference_beats,
    render_clip,
    score,
    score_beats,
)

COLUMNS = (*CLASSES, "all")


def counts(s: dict) -> dict[str, tuple[float, float, float]]:
    """(matched, references, estimates) per column from score()'s (F, P, R, n_ref)."""
    out = {}
    for c in COLUMNS:
        f, p, r, n = s[c]
        matched = r * n
        out[c] = (matched, n, matched / p if p > 0 else (0.0 if n else 0.0))
    return out


def pooled(rows: list[dict]) -> dict[str, float]:
    out = {}
    for c in COLUMNS:
        m, n, e = (sum(r[c][i] for r in rows) for i in range(3))
        p, r = (m / e if e else 0.0), (m / n if n else 0.0)
        out[c] = 2 * p * r / (p + r) if p + r else float("nan")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=90.0, help="the first N seconds of each file (0: whole)")
    ap.add_argument("--files", default="", help="comma-separated parts of file names (default: all)")
    ap.add_argument("--weights", type=Path, help="the transcriber's weights file (default: the package's)")
    args = ap.parse_args()
    if args.weights:
        os.environ[WEIGHTS_ENV] = str(args.weights)
    if not have_fluidsynth():
        print("needs fluidsynth and fluid-soundfont-gm: bash .ci/ensure-fluidsynth", file=sys.stderr)
        return 2
    names = sorted(p.name for p in (CORPUS / "real_drums").glob("*.mid"))
    if args.files:
        names = [n for n in names if any(k in n for k in args.files.split(","))]
    table = {("held out", False): [], ("held out", True): [], ("tuned", False): [], ("tuned", True): []}
    beats = {k: [] for k in table}
    print(f"{'file':62s} {'mix':14s} " + " ".join(f"{c:>12s}" for c in COLUMNS)
          + "  audio  time  beat F  tempo")
    with tempfile.TemporaryDirectory(prefix="mvrender-bench-") as tmp:
        for i, name in enumerate(names):
            whole = groove_clip(name)
            clip = groove_clip(name, 0.0, min(args.seconds, whole.duration_s) if args.seconds else None)
            if len(clip.notes) < 8:
                continue
            for acc in (None, ACCOMPANIMENTS[i % len(ACCOMPANIMENTS)]):
                wav = render_clip(clip, Path(tmp), acc)
                t0 = time.perf_counter()
                part = transcribe_file(wav, Path(tmp) / "out.mid", quiet=True)
                dt = time.perf_counter() - t0
                s = score(clip.reference, by_class(part))
                tag = "tuned" if name in TUNED_ON else "held out"
                table[(tag, acc is not None)].append(counts(s))
                label = name.removeprefix("gmd_").removesuffix(".mid")
                label += f" [{SPLITS.get(name, 'train')}{', tuned' if name in TUNED_ON else ''}]"
                mix = "drums" if acc is None else "+" + Path(acc).stem.removeprefix("freedoom_")
                cells = " ".join(f"{s[c][0]:5.2f} ({s[c][3]:4d})" for c in COLUMNS)
                bf, ratio = score_beats(reference_beats(name, 0.0, clip.duration_s), part.beats)
                beats[(tag, acc is not None)].append(bf)
                print(f"{label:62s} {mix:14s} {cells} {clip.duration_s:5.0f}s {dt:5.1f}s  {bf:5.2f}  "
                      f"{ratio:4.2f}x", flush=True)
    print()
    print(f"{'pooled F':62s} {'':14s} " + " ".join(f"{c:>12s}" for c in COLUMNS) + "  mean beat F")
    for (tag, mixed), rows in table.items():
        if rows:
            f = pooled(rows)
            mix = "+accompaniment" if mixed else "drums"
            label = f"{tag} ({len(rows)} files)"
            print(f"{label:62s} {mix:14s} " + " ".join(f"{f[c]:12.3f}" for c in COLUMNS)
                  + f"  {np.nanmean(beats[(tag, mixed)]):11.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
