"""Train the transcriber's onset network (mvrender/transcribe/network.npz) on drum parts made up here, played
by FluidSynth through soundfonts other than the one the tests and the benchmark use (fluid-soundfont-gm is
never heard in training): TimGM6mb, the Csound GM bank and the two AVL drum kits (Debian's
timgm6mb-soundfont, csound-soundfont and avldrums.lv2-soundfont). Half the clips have the non-drum parts
of two Freedoom songs under them (d_dm09 and d_e4m3, transposed and with their programs shuffled; never
the two songs the tests and the benchmark mix in), at -14 to 0 dB.

    apt-get install fluidsynth timgm6mb-soundfont csound-soundfont avldrums.lv2-soundfont
    .venv/bin/python tools/train_transcriber.py [--out mvrender/transcribe/network.npz]   # ~40 min, 2 cores

It trains one network per recipe (RECIPES: the soundfonts as they are; and with an FM kit and
mvrender's own synthesiser added and the drums retuned) and ships them as one ensemble. The last tenth
of each recipe's clips is held out: the pick level of each class is the one with the best F-measure
(±50 ms) there, for each member and for the ensemble, and the script prints the held-out F per class.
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
CACHE = Path(tempfile.gettempdir()) / "mvrender-train-transcriber"


@dataclass(frozen=True)
class Recipe:
    """How one member of the shipped ensemble is trained: which drum sources (rows of DRUM_FONTS), how
    often the drums are played faster or slower (SPEED), how many clips (the last tenth held out) and
    epochs. Each recipe's clips and trained member are cached under CACHE/<name>. (Two third recipes made
    the ensemble no better on the benchmark's held-out files: more accompaniment and ghost notes; each
    kind of drum played alone through its own random EQ and level, then mixed.)"""

    name: str
    fonts: tuple[int, ...]
    speed_p: float
    clips: int
    epochs: int


RECIPES = (Recipe("plain", (0, 1, 2, 3), 0.0, 480, 14),     # the soundfonts as they are
           Recipe("varied", (0, 1, 2, 3, 4, 5), 0.7, 520, 14))   # + FM and synthesised kits, retuned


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
        keeper = rng.choice([42, 51, 46, 44, 0], p=[0.55, 0.2, 0.07, 0.06, 0.12])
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


def _drums_smf(part: np.ndarray, channel: int, path: Path) -> Path:
    msgs = []
    for t, note, vel in part:
        msgs.append((t, mido.Message("note_on", channel=channel, note=int(note), velocity=int(vel))))
        msgs.append((t + 0.1, mido.Message("note_off", channel=channel, note=int(note), velocity=0)))
    return groove._smf(msgs, path)


def _drums(part: np.ndarray, font: str, channel: int, folder: Path, reverb: bool) -> np.ndarray:
    """The part played by ``font`` on ``channel`` (mono), or by mvrender's synthesiser (channel -1)."""
    if channel < 0:
        from mvrender.video.synth import synthesize

        voices = [SYNTH_VOICES[int(n)] for n in part[:, 1]]
        sound = synthesize(part[:, 0], voices, part[:, 2] / 127.0, CLIP_S + 1.0)
        return sound.mean(axis=1).astype(np.float64)
    smf = _drums_smf(part, channel, folder / "d.mid")
    return groove._fluidsynth(smf, folder / "d.wav", SF2 / font, reverb)


def _fitted(x: np.ndarray, speed: float, n: int) -> np.ndarray:
    """``x`` played ``speed`` times as fast (linear interpolation), cut or padded to ``n`` samples."""
    if speed != 1.0:
        x = np.interp(np.arange(0.0, x.size - 1, speed), np.arange(x.size), x)
    return groove._fit(x, n)


def _shuffled_accompaniment(rng, folder: Path) -> Path:
    """A random 30 s of a training song's non-drum parts, transposed, with random programs."""
    song = str(rng.choice(ACC_SONGS))
    mid = groove._accompaniment_smf(song, float(rng.uniform(0, 90)), CLIP_S, folder / "acc0.mid")
    shift, programs = int(rng.integers(-5, 6)), rng.integers(0, 104, size=16)
    f = mido.MidiFile(mid)
    for msg in f.tracks[0]:
        if msg.type in ("note_on", "note_off"):
            msg.note = int(np.clip(msg.note + shift, 0, 127))
        elif msg.type == "program_change" and rng.random() < 0.7:
            msg.program = int(programs[msg.channel])
    f.save(folder / "acc.mid")
    return folder / "acc.mid"


def make_clip(job: tuple[Recipe, int]) -> Path:
    """CACHE/<recipe>/clip_<seed>.npz: features x (T, D) float16 and labels y (T, C) uint8 (2 at an
    onset's frame, 1 beside it) of one made-up clip."""
    recipe, seed = job
    out = CACHE / recipe.name / f"clip_{seed:04d}.npz"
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
            acc = groove._fit(groove._fluidsynth(_shuffled_accompaniment(rng, folder), folder / "a.wav",
                                                 SF2 / str(rng.choice(ACC_FONTS)), reverb), n)
            db = rng.uniform(-14, 0)
            mix = mix + 10 ** (db / 20) * groove._rms(mix) / max(groove._rms(acc), 1e-9) * acc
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


def load(paths: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x (T, D) float32, y (T, C) uint8 of the clips one after another with zero gaps between them
    (so no window reads two clips), and the frame indices that are clips' frames."""
    gap = int(max(-nw.CONTEXT[0], nw.CONTEXT[-1]))
    xs, ys, idx, at = [], [], [], gap
    for p in paths:
        with np.load(p) as z:
            x, y = z["x"].astype(np.float32), z["y"]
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

    def gradients(self, xw: np.ndarray, target: np.ndarray) -> tuple[float, dict[str, np.ndarray]]:
        """The loss over windows ``xw`` (n, len(CONTEXT), D) standardised against ``target`` (n, C) in
        0..1 (onsets' frames weighted POSITIVE_WEIGHT x) and its gradient by each weight."""
        p, n = self.p, len(xw)
        flat = xw.reshape(-1, xw.shape[2])
        a1 = flat @ p["w1"] + p["b1"]
        z1 = np.maximum(a1, 0.0).reshape(n, -1)
        a2 = z1 @ p["w2"] + p["b2"]
        z2 = np.maximum(a2, 0.0)
        out = 1.0 / (1.0 + np.exp(-(z2 @ p["w3"] + p["b3"])))
        weight = 1.0 + (POSITIVE_WEIGHT - 1.0) * (target > 0)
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

    def step(self, xw: np.ndarray, target: np.ndarray, lr: float) -> float:
        """One Adam step (with a little weight decay) on a batch; returns its loss."""
        loss, grads = self.gradients(xw, target)
        self.t += 1
        for k, g in grads.items():
            g = g.astype(np.float32) + (WEIGHT_DECAY * self.p[k] if k.startswith("w") else 0.0)
            self.m[k] = 0.9 * self.m[k] + 0.1 * g
            self.v[k] = 0.999 * self.v[k] + 0.001 * g * g
            mh, vh = self.m[k] / (1 - 0.9 ** self.t), self.v[k] / (1 - 0.999 ** self.t)
            self.p[k] -= lr * mh / (np.sqrt(vh) + 1e-8)
        return loss

    def network(self, thresholds: np.ndarray) -> nw.Network:
        return nw.Network(mean=self.mean, std=self.std, thresholds=np.asarray(thresholds, np.float32),
                          **self.p)


def train(x, y, idx, epochs: int, batch: int = 512) -> Trainer:
    tr = Trainer(x[idx])
    xs = ((x - tr.mean) / tr.std).astype(np.float32)
    xs[np.all(x == 0, axis=1)] = 0.0
    target = np.where(y == 2, 1.0, np.where(y == 1, 0.5, 0.0)).astype(np.float32)
    rng = np.random.default_rng(1)
    n_steps = epochs * (len(idx) // batch)
    for e in range(epochs):
        t0, losses = time.perf_counter(), []
        for b in np.array_split(rng.permutation(idx), len(idx) // batch):
            lr = 1e-3 * 0.5 * (1 + np.cos(np.pi * tr.t / n_steps))
            losses.append(tr.step(xs[b[:, None] + nw.CONTEXT[None, :]], target[b], lr))
        dt = time.perf_counter() - t0
        print(f"epoch {e + 1}/{epochs}: loss {np.mean(losses):.4f} ({dt:.0f} s)", flush=True)
    return tr


def held_out_thresholds(net, paths: list[Path]) -> np.ndarray:
    """(C,) each class's pick level with the best pooled F (±50 ms) of ``net`` (a Network or an
    Ensemble) over the held-out clips ``paths``; prints them."""
    from mvrender.transcribe.hits import peak_frames

    levels = np.round(np.arange(0.15, 0.85, 0.05), 2)
    counts = np.zeros((len(nw.CLASSES), len(levels), 3))     # matched, references, estimates
    for p in paths:
        with np.load(p) as z:
            x, y = z["x"].astype(np.float32), z["y"]
        act = net.activations(x)
        for c in range(len(nw.CLASSES)):
            ref = np.flatnonzero(y[:, c] == 2)
            for j, lv in enumerate(levels):
                est = peak_frames(act[:, c], lv)
                counts[c, j] += (_matched(ref, est, 5), ref.size, est.size)
    best = []
    for c, (name, _) in enumerate(nw.CLASSES):
        m, n, e = counts[c].T
        f = 2 * m / np.maximum(n + e, 1)
        j = int(np.argmax(f))
        best.append(levels[j])
        print(f"  {name:12s} held-out F {f[j]:.3f} at {levels[j]:.2f} ({int(n[j])} hits)")
    return np.asarray(best)


def member(recipe: Recipe, pool) -> tuple[nw.Network, list[Path]]:
    """The recipe's trained network (cached as CACHE/<name>/member.npz) and its held-out clips."""
    t0 = time.perf_counter()
    n_val = max(1, recipe.clips // 10)
    cached = CACHE / recipe.name / "member.npz"
    seeds = range(recipe.clips - n_val if cached.exists() else 0, recipe.clips)   # trained: the held-out
    paths = pool.map(make_clip, [(recipe, i) for i in seeds], chunksize=4)
    print(f"{recipe.name}: {len(paths)} clips in {time.perf_counter() - t0:.0f} s", flush=True)
    if cached.exists():
        return nw.Network.load(cached), paths[-n_val:]
    x, y, idx = load(paths[:-n_val])
    trainer = train(x, y, idx, recipe.epochs)
    net = trainer.network(np.full(len(nw.CLASSES), 0.5))
    net = trainer.network(held_out_thresholds(net, paths[-n_val:]))
    net.save(cached)
    return net, paths[-n_val:]


def _matched(ref: np.ndarray, est: np.ndarray, window: int) -> int:
    """Greedy one-to-one matches of frame lists within ``window`` frames."""
    used, n = set(), 0
    for r in ref:
        near = [e for e in est[np.abs(est - r) <= window] if e not in used]
        if near:
            used.add(min(near, key=lambda e: abs(e - r)))
            n += 1
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=nw.WEIGHTS)
    args = ap.parse_args()
    missing = [f for f, c, _ in DRUM_FONTS if c >= 0 and not (SF2 / f).exists()]
    if missing:
        print(f"needs the soundfonts {', '.join(missing)} in {SF2} (see the docstring)", file=sys.stderr)
        return 2
    members, held_out = [], []
    with Pool(2) as pool:
        for recipe in RECIPES:
            net, val = member(recipe, pool)
            members.append(net)
            held_out += val
    print(f"the ensemble of {len(members)}, on all {len(held_out)} held-out clips:")
    ens = nw.Ensemble(members=tuple(members), thresholds=np.full(len(nw.CLASSES), 0.5))
    ens = nw.Ensemble(members=ens.members, thresholds=held_out_thresholds(ens, held_out))
    ens.save(args.out)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
