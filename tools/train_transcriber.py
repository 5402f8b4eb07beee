"""Train the transcriber's onset networks (mvrender/transcribe/network.npz) on drum parts made up here, played
by FluidSynth through soundfonts other than the one the tests and the benchmark use (fluid-soundfont-gm is
never heard in training): TimGM6mb, the Csound GM bank, the two AVL drum kits and an OPL3 FM bank
(Debian's timgm6mb-soundfont, csound-soundfont, avldrums.lv2-soundfont and opl3-soundfont), and
mvrender's own synthesiser. Half the clips have the non-drum parts of two Freedoom songs under them
(d_dm09 and d_e4m3, transposed and with their programs shuffled; never the two songs the tests and the
benchmark mix in), at -14 to 0 dB.

    bash .ci/ensure-fluidsynth                              # fluidsynth and the soundfonts
    .venv/bin/python tools/train_transcriber.py [--out F] [--scale 1] [--cache DIR]

`make setup` runs it (about 7 minutes on 2 cores): the weights are made, never committed. It makes the
clips of every recipe (RECIPES; the last tenth of each held out), trains MEMBERS networks on all the
training clips, each from its own seed, and ships them as one ensemble whose pick level per class is
the one with the best F-measure (±50 ms) on the held-out clips; it prints those F-measures.
``--scale N`` makes N times the clips (and takes about N times as long).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import dataclass
from multiprocessing import Pool
from pathlib import Path

import mido
import numpy as np
from mir_eval.util import match_events
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mvrender.transcribe import network as nw  # noqa: E402
from mvrender.transcribe.spectrum import BandSpectrogram  # noqa: E402
from tests.transcribe import groove  # noqa: E402

SF2 = Path("/usr/share/sounds/sf2")
SYNTH = "mvrender's own synthesiser"     # the drum voices of mvrender.video.synth, a kit no soundfont has
# soundfont, its drums' MIDI channel (the AVL kits are a melodic preset), how often it is drawn
DRUM_FONTS = (("TimGM6mb.sf2", 9, 1.0), ("sf_GMbank.sf2", 9, 1.0), ("Black_Pearl_4_LV2.sf2", 0, 1.5),
              ("Red_Zeppelin_4_LV2.sf2", 0, 1.5), ("OPL-3_FM_128M.sf2", 9, 0.5), (SYNTH, -1, 1.0))
ACC_FONTS = ("TimGM6mb.sf2", "sf_GMbank.sf2")
ACC_SONGS = ("freedoom_d_dm09.mid", "freedoom_d_e4m3.mid")
AVL_NOTES = {35: 36, 48: 47, 50: 45, 52: 49, 55: 57}   # the AVL kits have no sound of their own for these
SYNTH_VOICES = {35: "BASS", 36: "BASS", 37: "SIDESTICK", 38: "SNARE", 40: "SNARE", 41: "FLOORTOM2",
                42: "HIHATCLOSED", 43: "FLOORTOM", 44: "HIHATPEDAL", 45: "LOWTOM", 46: "HIHATOPEN",
                47: "MIDTOM", 48: "HIGHTOM", 49: "CRASH", 50: "HIGHTOM", 51: "RIDE", 52: "CHINA",
                53: "RIDEBELL", 55: "SPLASH", 57: "CRASH2", 59: "RIDE"}
SPEED = (0.8, 1.25)      # the drums are played this much faster or slower (tuning and size of the kit)
CLIP_S = 30.0
POSITIVE_WEIGHT, WEIGHT_DECAY = 5.0, 1e-5
QUIET_EVERY = 3    # an epoch reads every frame near an onset and one in 3 of the rest, weighted 3x


@dataclass(frozen=True)
class Recipe:
    """A set of training clips: which drum sources (rows of DRUM_FONTS), how often the drums are played
    faster or slower (SPEED), how many clips (the last tenth held out). With --cache, its clips are kept
    under <cache>/<name> (clip k is the same clip in any size of the set)."""

    name: str
    fonts: tuple[int, ...]
    speed_p: float
    clips: int


RECIPES = (Recipe("plain", (0, 1, 2, 3), 0.0, 180),           # the soundfonts as they are
           Recipe("varied", (0, 1, 2, 3, 4, 5), 0.7, 180))     # + FM and synthesised kits, the drums retuned
MEMBERS, EPOCHS = 2, 8     # the ensemble's networks, each trained on all the clips from its own seed


def made_up_part(rng: np.random.Generator, duration_s: float) -> np.ndarray:
    """(N, 3) rows (time_s, GM note, velocity): sections of grooves on a 16th / triplet / 8th grid with
    a time-keeper (closed, open or pedal hi-hat, ride), kicks, backbeats and ghost notes, fills on the
    toms, crashes on section starts, human timing, and a few notes anywhere."""
    rows, t = [], 0.0
    while t < duration_s:
        bpm = float(np.exp(rng.uniform(np.log(60), np.log(210))))
        sub = int(rng.choice([4, 3, 2], p=[0.55, 0.25, 0.2]))
        step = 60.0 / bpm / sub
        n_bars = int(rng.integers(2, 6))
        keeper = rng.choice([42, 51, 46, 44, 0], p=[0.45, 0.3, 0.07, 0.06, 0.12])
        keep_every = int(rng.choice([1, 2] if sub != 2 else [1]))
        p_kick = rng.uniform(0.05, 0.5, size=4 * sub)
        p_kick[0] = rng.uniform(0.7, 1.0)
        p_ghost = rng.uniform(0.0, 0.45)
        # every piece at its own level, as drummers play (a kick at 50 under a backbeat at 110)
        base = {n: rng.uniform(30, 120) for n in (36, 38, 42, 46, 44, 51, 49)}
        p_kick_ghost = rng.uniform(0.0, 0.2)
        if rng.random() < 0.6:
            rows.append((t, int(rng.choice([49, 57, 52, 55], p=[0.6, 0.2, 0.1, 0.1])), rng.uniform(70, 127)))
        for bar in range(n_bars):
            fill = bar == n_bars - 1 and rng.random() < 0.5
            for k in range(4 * sub):
                at = t + (bar * 4 * sub + k) * step
                beat, pos = divmod(k, sub)
                in_fill = fill and beat >= 4 - int(rng.integers(1, 3))
                if in_fill:
                    if rng.random() < 0.8:
                        note = int(rng.choice([50, 48, 47, 45, 43, 41, 38]))
                        rows.append((at, note, rng.uniform(50, 127)))
                    continue
                if rng.random() < p_kick[k]:
                    rows.append((at, 36 if rng.random() < 0.9 else 35, base[36] + rng.normal(0, 15)))
                elif rng.random() < p_kick_ghost:
                    rows.append((at, 36, rng.uniform(10, 50)))
                if pos == 0 and beat % 2 == 1 and rng.random() < 0.92:
                    rows.append((at, 38 if rng.random() < 0.85 else int(rng.choice([37, 40])),
                                 base[38] + rng.normal(0, 15)))
                elif rng.random() < p_ghost:
                    rows.append((at, 38, rng.uniform(8, 50)))
                if keeper and k % keep_every == 0:
                    note = int(keeper)
                    if note == 42 and rng.random() < 0.06:
                        note = 46
                    accent = 1.0 if pos == 0 else rng.uniform(0.3, 1.0)
                    rows.append((at, note, base.get(note, 80) * accent + rng.normal(0, 15)))
                if keeper in (51, 0) and pos == 0 and beat % 2 == 1 and rng.random() < 0.7:
                    rows.append((at, 44, rng.uniform(30, 90)))
        t += n_bars * 4 * sub * step
    for _ in range(int(rng.poisson(0.4 * duration_s))):
        rows.append((rng.uniform(0, duration_s), int(rng.choice([36, 38, 42, 46, 44, 41, 45, 48, 49, 51, 53,
                                                                  57, 59, 37, 40])), rng.uniform(10, 127)))
    out = np.asarray(rows, dtype=np.float64)
    out[:, 0] += rng.normal(0, 0.008, size=len(out)) * (out[:, 0] > 0.02)
    out[:, 2] = np.clip(np.round(out[:, 2]), 1, 127)
    out = out[(out[:, 0] >= 0.0) & (out[:, 0] < duration_s - 0.3)]
    return out[np.argsort(out[:, 0], kind="stable")]


def _drums(part: np.ndarray, font: str, channel: int, folder: Path, reverb: bool) -> np.ndarray:
    """The part played by ``font`` on ``channel`` (mono), or by mvrender's synthesiser (channel -1)."""
    if channel < 0:
        from mvrender.video.synth import synthesize

        voices = [SYNTH_VOICES[int(n)] for n in part[:, 1]]
        sound = synthesize(part[:, 0], voices, part[:, 2] / 127.0, CLIP_S + 1.0)
        return sound.mean(axis=1).astype(np.float64)
    smf = groove.drum_smf(part, folder / "d.mid", channel)
    return groove.fluidsynth(smf, folder / "d.wav", SF2 / font, reverb)


def _fitted(x: np.ndarray, speed: float, n: int) -> np.ndarray:
    """``x`` played ``speed`` times as fast (linear interpolation), cut or padded to ``n`` samples."""
    if speed != 1.0:
        x = np.interp(np.arange(0.0, x.size - 1, speed), np.arange(x.size), x)
    return groove.fit(x, n)


def _shuffled_accompaniment(rng, folder: Path) -> Path:
    """A random 30 s of a training song's non-drum parts, transposed, with random programs."""
    song = str(rng.choice(ACC_SONGS))
    mid = groove.accompaniment_smf(song, float(rng.uniform(0, 90)), CLIP_S, folder / "acc0.mid")
    shift, programs = int(rng.integers(-5, 6)), rng.integers(0, 104, size=16)
    f = mido.MidiFile(mid)
    for msg in f.tracks[0]:
        if msg.type in ("note_on", "note_off"):
            msg.note = int(np.clip(msg.note + shift, 0, 127))
        elif msg.type == "program_change" and rng.random() < 0.7:
            msg.program = int(programs[msg.channel])
    f.save(folder / "acc.mid")
    return folder / "acc.mid"


def make_clip(job: tuple[Path, Recipe, int]) -> Path:
    """<cache>/<recipe>/clip_<seed>.npz: features x (T, D) float16 and labels y (T, C) uint8 (2 at an
    onset's frame, 1 beside it) of one made-up clip (the same clip for the same seed in any size of the
    recipe)."""
    cache, recipe, seed = job
    out = cache / recipe.name / f"clip_{seed:04d}.npz"
    if out.exists():
        return out
    rng = np.random.default_rng(seed)
    rows = [DRUM_FONTS[i] for i in recipe.fonts]
    w = np.array([p for _, _, p in rows])
    font, channel, _ = rows[int(rng.choice(len(rows), p=w / w.sum()))]
    part = made_up_part(rng, CLIP_S)
    if channel == 0:
        part[:, 1] = [AVL_NOTES.get(int(n), int(n)) for n in part[:, 1]]
    n = int(CLIP_S * groove.SAMPLE_RATE)
    speed = float(np.exp(rng.uniform(*np.log(SPEED)))) if recipe.speed_p and rng.random() < recipe.speed_p \
        else 1.0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        reverb = bool(rng.random() < 0.7)
        mix = _fitted(_drums(part, font, channel, folder, reverb), speed, n)
        part[:, 0] /= speed
        if rng.random() < 0.5:
            acc = groove.fit(groove.fluidsynth(_shuffled_accompaniment(rng, folder), folder / "a.wav",
                                               SF2 / str(rng.choice(ACC_FONTS)), reverb), n)
            mix = groove.mix_under(mix, acc, rng.uniform(-14, 0))
    mix = mix * rng.uniform(0.2, 1.0) / max(float(np.abs(mix).max()), 1e-9)
    bands = BandSpectrogram.of(mix.astype(np.float32), groove.SAMPLE_RATE)
    tilt = np.exp(np.cumsum(rng.normal(0, 0.04, bands.v.shape[0])))[:, None]   # a random EQ
    x = nw.features(bands.v * tilt, bands.raw * tilt)
    y = np.zeros((x.shape[0], len(nw.CLASSES)), np.uint8)
    for t, note, _ in part:
        c = nw.class_of_note(int(note))
        f = int(bands.frame(t))
        if c >= 0 and f < len(y):
            y[max(f - 1, 0): f + 2, c] = np.maximum(y[max(f - 1, 0): f + 2, c], 1)
            y[f, c] = 2
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, x=x.astype(np.float16), y=y)
    return out


def _clip(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A clip's features x (T, D) float32 and labels y (T, C) uint8."""
    with np.load(path) as z:
        return z["x"].astype(np.float32), z["y"]


def load(paths: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x (T, D) float32, y (T, C) uint8 of the clips one after another with zero gaps between them
    (so no window reads two clips), and the frame indices that are clips' frames."""
    gap = int(max(-nw.CONTEXT[0], nw.CONTEXT[-1]))
    xs, ys, idx, at = [], [], [], gap
    for p in paths:
        x, y = _clip(p)
        xs += [np.zeros((gap, x.shape[1]), np.float32), x]
        ys += [np.zeros((gap, y.shape[1]), np.uint8), y]
        idx.append(np.arange(at, at + len(x)))
        at += len(x) + gap
    xs.append(np.zeros((gap, xs[-1].shape[1]), np.float32))
    ys.append(np.zeros((gap, ys[-1].shape[1]), np.uint8))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(idx)


class Trainer:
    """Adam on the weighted cross-entropy of the network's sigmoids against the widened onset labels."""

    def __init__(self, x: np.ndarray, seed: int = 0):
        rng = np.random.default_rng(seed)
        d, k = x.shape[1], len(nw.CONTEXT) * nw.F_HIDDEN
        c = len(nw.CLASSES)
        self.mean, self.std = x.mean(axis=0), x.std(axis=0) + 1e-3
        self.p = {"w1": rng.normal(0, np.sqrt(2 / d), (d, nw.F_HIDDEN)), "b1": np.zeros(nw.F_HIDDEN),
                  "w2": rng.normal(0, np.sqrt(2 / k), (k, nw.HIDDEN)), "b2": np.zeros(nw.HIDDEN),
                  "w3": rng.normal(0, np.sqrt(1 / nw.HIDDEN), (nw.HIDDEN, c)), "b3": np.full(c, -4.0)}
        self.p = {n: v.astype(np.float32) for n, v in self.p.items()}
        self.m = {n: np.zeros_like(v) for n, v in self.p.items()}
        self.v = {n: np.zeros_like(v) for n, v in self.p.items()}
        self.t = 0

    def gradients(self, xw: np.ndarray, target: np.ndarray,
                  w: np.ndarray | None = None) -> tuple[float, dict[str, np.ndarray]]:
        """The loss over windows ``xw`` (n, len(CONTEXT), D) standardised against ``target`` (n, C) in
        0..1 (onsets' frames weighted POSITIVE_WEIGHT x, each window ``w`` (n,) x more) and its gradient
        by each weight."""
        p, n = self.p, len(xw)
        flat = xw.reshape(-1, xw.shape[2])
        a1 = flat @ p["w1"] + p["b1"]
        z1 = np.maximum(a1, 0.0).reshape(n, -1)
        a2 = z1 @ p["w2"] + p["b2"]
        z2 = np.maximum(a2, 0.0)
        out = 1.0 / (1.0 + np.exp(-(z2 @ p["w3"] + p["b3"])))
        weight = np.where(target > 0, np.float32(POSITIVE_WEIGHT), np.float32(1.0))   # float32 throughout
        if w is not None:
            weight = weight * w[:, None]
        eps = 1e-7
        loss = float(-(weight * (target * np.log(out + eps) + (1 - target) * np.log(1 - out + eps))).sum()
                     / out.size)
        g3 = weight * (out - target) / out.size
        grads = {"w3": z2.T @ g3, "b3": g3.sum(axis=0)}
        g2 = (g3 @ p["w3"].T) * (a2 > 0)
        grads["w2"], grads["b2"] = z1.T @ g2, g2.sum(axis=0)
        g1 = (g2 @ p["w2"].T).reshape(a1.shape) * (a1 > 0)
        grads["w1"], grads["b1"] = flat.T @ g1, g1.sum(axis=0)
        return loss, grads

    def step(self, xw: np.ndarray, target: np.ndarray, lr: float, w: np.ndarray | None = None) -> float:
        """One Adam step (with a little weight decay) on a batch; returns its loss."""
        loss, grads = self.gradients(xw, target, w)
        self.t += 1
        for k, g in grads.items():
            g = g.astype(np.float32) + (WEIGHT_DECAY * self.p[k] if k.startswith("w") else 0.0)
            self.m[k] = 0.9 * self.m[k] + 0.1 * g
            self.v[k] = 0.999 * self.v[k] + 0.001 * g * g
            mh, vh = self.m[k] / (1 - 0.9 ** self.t), self.v[k] / (1 - 0.999 ** self.t)
            self.p[k] -= lr * mh / (np.sqrt(vh) + 1e-8)
        return loss

    def network(self) -> nw.Network:
        return nw.Network(mean=self.mean, std=self.std, **self.p)


def train(x, y, idx, epochs: int, seed: int = 0, batch: int = 512) -> Trainer:
    tr = Trainer(x[idx], seed=seed)
    xs = ((x - tr.mean) / tr.std).astype(np.float32)
    gaps = np.ones(len(x), dtype=bool)
    gaps[idx] = False
    xs[gaps] = 0.0      # past a clip's ends, zeros after standardising: what Network.activations reads there
    target = np.where(y == 2, 1.0, np.where(y == 1, 0.5, 0.0)).astype(np.float32)
    rng = np.random.default_rng(seed + 1)
    busy = (y > 0).any(axis=1)          # an onset of some class within a frame
    loud, quiet = idx[busy[idx]], idx[~busy[idx]]
    n_batches = (len(loud) + len(quiet) // QUIET_EVERY) // batch
    n_steps = epochs * n_batches
    for e in range(epochs):
        t0, losses = time.perf_counter(), []
        pick = np.concatenate([loud, rng.choice(quiet, len(quiet) // QUIET_EVERY, replace=False)])
        for b in np.array_split(rng.permutation(pick), n_batches):
            lr = 1e-3 * 0.5 * (1 + np.cos(np.pi * tr.t / n_steps))
            w = np.where(busy[b], np.float32(1.0), np.float32(QUIET_EVERY))
            losses.append(tr.step(xs[b[:, None] + nw.CONTEXT[None, :]], target[b], lr, w))
        dt = time.perf_counter() - t0
        print(f"member {seed + 1}, epoch {e + 1}/{epochs}: loss {np.mean(losses):.4f} ({dt:.0f} s)",
              flush=True)
    return tr


def held_out_thresholds(net, paths: list[Path]) -> np.ndarray:
    """(C,) each class's pick level with the best pooled F (±50 ms) of ``net`` (a Network or an
    Ensemble) over the held-out clips ``paths``; prints them."""
    from mvrender.transcribe.hits import peak_frames

    levels = np.round(np.arange(0.15, 0.85, 0.05), 2)
    counts = np.zeros((len(nw.CLASSES), len(levels), 3))     # matched, references, estimates
    for p in paths:
        x, y = _clip(p)
        act = net.activations(x)
        for c in range(len(nw.CLASSES)):
            ref = np.flatnonzero(y[:, c] == 2)
            for j, lv in enumerate(levels):
                est = peak_frames(act[:, c], lv)
                counts[c, j] += (len(match_events(ref, est, 5)), ref.size, est.size)   # ±50 ms
    best = []
    for c, (name, _) in enumerate(nw.CLASSES):
        m, n, e = counts[c].T
        f = 2 * m / np.maximum(n + e, 1)
        j = int(np.argmax(f))
        best.append(levels[j])
        print(f"  {name:12s} held-out F {f[j]:.3f} at {levels[j]:.2f} ({int(n[j])} hits)")
    return np.asarray(best)


def clips(recipe: Recipe, pool, cache: Path, scale: int = 1) -> tuple[list[Path], list[Path]]:
    """(training clips, held-out clips: the last tenth) of ``recipe`` with ``scale`` times its clips,
    made in ``pool`` (or found in ``cache``)."""
    t0, n = time.perf_counter(), recipe.clips * scale
    jobs = [(cache, recipe, i) for i in range(n)]
    paths = list(tqdm(pool.imap(make_clip, jobs, chunksize=4), total=n, desc=f"{recipe.name} clips",
                      unit="clip", mininterval=5.0))
    print(f"{recipe.name}: {n} clips in {time.perf_counter() - t0:.0f} s", flush=True)
    return paths[:n - n // 10], paths[n - n // 10:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=nw.WEIGHTS, help="the weights file (default: %(default)s)")
    ap.add_argument("--scale", type=int, default=1, help="this many times the clips (and the time)")
    ap.add_argument("--cache", type=Path, default=None,
                    help="keep the clips in this folder, for the next run (default: a temporary folder, "
                         "deleted at the end)")
    args = ap.parse_args()
    missing = [f for f, c, _ in DRUM_FONTS if c >= 0 and not (SF2 / f).exists()]
    if missing:
        print(f"needs the soundfonts {', '.join(missing)} in {SF2}: bash .ci/ensure-fluidsynth",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mvrender-train-") as tmp:
        cache, trained, held_out = args.cache or Path(tmp), [], []
        with Pool(2) as pool:
            for recipe in RECIPES:
                t, h = clips(recipe, pool, cache, args.scale)
                trained, held_out = trained + t, held_out + h
        x, y, idx = load(trained)
        members = tuple(train(x, y, idx, EPOCHS, seed=seed).network() for seed in range(MEMBERS))
        print(f"the ensemble of {len(members)}, on the {len(held_out)} held-out clips:")
        ens = nw.Ensemble(members=members, thresholds=np.full(len(nw.CLASSES), 0.5))
        ens = nw.Ensemble(members=members, thresholds=held_out_thresholds(ens, held_out))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    part = args.out.with_name(args.out.name + ".part.npz")    # np.savez keeps a name ending in .npz
    ens.save(part)
    part.replace(args.out)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB) in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
