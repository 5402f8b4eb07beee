"""The onset network: a small feed-forward net that reads the band spectrogram around each 10 ms frame and
says, per drum class, how likely a hit starts there (after Vogl et al., "Drum transcription via joint beat
and drum modeling using convolutional recurrent neural networks", 2017, shrunk to what numpy runs in a
fraction of a second a minute of audio).

    x = features(bands.v, bands.raw)       # (T, 2 * n_bands) float32: log magnitudes, the song's loudness
    p = Ensemble.load().activations(x)     # (T, len(CLASSES)) float32 in 0..1

Layer 1 maps each frame's bands to F_HIDDEN features (the same weights for every frame); layer 2 reads
those over the CONTEXT frames around the frame; layer 3 gives one sigmoid per class. The package ships
an ensemble of such networks (their activations averaged) with one pick level per class (network.npz,
about 0.5 MB), trained by tools/train_transcriber.py on drum parts it makes up, played through other
soundfonts than the one the tests and benchmark use; nothing is downloaded. The weights are made, not
kept in the repository: `make setup` trains them into WEIGHTS, and a wheel built from the checkout
carries them there.
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from dataclasses import dataclass
from functools import cache, lru_cache
from pathlib import Path

import numpy as np

from mvrender.errors import ModelError
from mvrender.resources import package_root

WEIGHTS = package_root() / "transcribe" / "network.npz"    # trained by `make setup`; a wheel carries it
WEIGHTS_ENV = "MVRENDER_TRANSCRIBER_WEIGHTS"                # another weights file, when set
# What the network tells apart, with the GM notes each class stands for (the first is the one written).
CLASSES: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("kick", (36, 35)),
    ("snare", (38, 37, 39, 40)),
    ("hihat", (42,)),
    ("hihat_pedal", (44,)),
    ("hihat_open", (46,)),
    ("tom", (47, 41, 43, 45, 48, 50)),
    ("crash", (49, 52, 55, 57)),
    ("ride", (51, 53, 59)),
)
GM_NAMES = {36: "kick", 38: "snare", 42: "closed hi-hat", 44: "hi-hat pedal", 46: "open hi-hat",
            50: "high tom", 47: "mid tom", 43: "floor tom", 49: "crash", 51: "ride"}
CONTEXT = np.arange(-4, 7)        # frames read around each frame (the sound of a hit grows after its start)
F_HIDDEN, HIDDEN = 48, 256
LOG_GAIN = 1000.0                 # log1p(LOG_GAIN * magnitude / the song's loud frame)


def weights_path() -> Path:
    """The weights file the transcriber loads: $MVRENDER_TRANSCRIBER_WEIGHTS when set, else WEIGHTS."""
    explicit = os.environ.get(WEIGHTS_ENV)
    return Path(explicit).expanduser() if explicit else WEIGHTS


@cache
def _digest(path: Path, mtime_ns: int) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def weights_digest(path: Path | None = None) -> str:
    """sha256 (hex) of the weights file ``path`` (default: weights_path()); ModelError naming it when
    there is none (the error says how to train it)."""
    path = _existing(path or weights_path())
    return _digest(path, path.stat().st_mtime_ns)


def _existing(path: Path) -> Path:
    if not path.is_file():
        raise ModelError("the transcriber's weights are missing: `make setup` in a checkout trains them "
                         f"(tools/train_transcriber.py, about 7 min), or set {WEIGHTS_ENV} to a weights "
                         "file", path=str(path))
    return path


def class_of_note(note: int) -> int:
    """Index into CLASSES of a GM drum note, -1 for a note no class stands for."""
    for i, (_, notes) in enumerate(CLASSES):
        if int(note) in notes:
            return i
    return -1


def features(v: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """(T, 2B) float32 from the percussive and whole band magnitudes ``v``, ``raw`` (B, T): log1p of each
    in units of the song's loud frame (the 99.5th percentile of the whole sound's frame sums), so the
    song's gain does not matter."""
    ref = max(float(np.percentile(raw.sum(axis=0), 99.5)), 1e-9) / raw.shape[0]
    return np.log1p(LOG_GAIN / ref * np.concatenate([v, raw], axis=0).T).astype(np.float32)


def padded(x: np.ndarray) -> np.ndarray:
    """``x`` (T, D) with the zero rows before and after it that the CONTEXT windows read past its ends."""
    z = np.zeros((-int(CONTEXT[0]), x.shape[1]), x.dtype), np.zeros((int(CONTEXT[-1]), x.shape[1]), x.dtype)
    return np.concatenate([z[0], x, z[1]])


@dataclass(frozen=True)
class Network:
    """Weights: mean, std (D,) feature standardisation; w1 (D, F_HIDDEN), b1; w2 (len(CONTEXT) *
    F_HIDDEN, HIDDEN), b2; w3 (HIDDEN, C), b3."""

    mean: np.ndarray
    std: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    w3: np.ndarray
    b3: np.ndarray

    def activations(self, x: np.ndarray, chunk: int = 4096, progress=None) -> np.ndarray:
        """(T, C) float32 onset probabilities of features ``x`` (T, D); ``progress(n)`` is told of every
        n frames done."""
        z = np.maximum(padded((x - self.mean) / self.std) @ self.w1 + self.b1, 0.0)
        out = np.zeros((x.shape[0], self.w3.shape[1]), np.float32)
        for a in range(0, x.shape[0], chunk):
            idx = np.arange(a, min(a + chunk, x.shape[0]))
            win = z[idx[:, None] + (CONTEXT - CONTEXT[0])[None, :]].reshape(idx.size, -1)
            h = np.maximum(win @ self.w2 + self.b2, 0.0)
            out[idx] = 1.0 / (1.0 + np.exp(-(h @ self.w3 + self.b3)))
            if progress is not None:
                progress(idx.size)
        return out


@dataclass(frozen=True)
class Ensemble:
    """Networks whose activations are averaged, and the pick level of each class for that average."""

    members: tuple[Network, ...]
    thresholds: np.ndarray

    @classmethod
    def load(cls, path: Path | None = None) -> "Ensemble":
        """From a file of ``thresholds`` and each member's fields as ``<i>.<field>`` (default:
        weights_path()); ModelError naming the file when there is none or it cannot be read."""
        path = _existing(Path(path) if path else weights_path())
        return _ensemble(path, path.stat().st_mtime_ns)

    @staticmethod
    def _read(path: Path) -> "Ensemble":
        fields = Network.__dataclass_fields__
        try:
            with np.load(path) as z:
                n = len({k.split(".")[0] for k in z.files if "." in k})
                members = tuple(Network(**{k: z[f"{i}.{k}"].astype(np.float32) for k in fields})
                                for i in range(n))
                ens = Ensemble(members=members, thresholds=z["thresholds"].astype(np.float32))
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise ModelError(f"cannot be read as the transcriber's weights ({exc}): `make setup` trains "
                             "them again", path=str(path)) from None
        if not members:
            raise ModelError("holds no network: `make setup` trains the transcriber again", path=str(path))
        return ens

    def save(self, path: Path) -> None:
        arrays = {f"{i}.{k}": np.asarray(getattr(m, k), np.float16 if k.startswith("w") else np.float32)
                  for i, m in enumerate(self.members) for k in Network.__dataclass_fields__}
        np.savez_compressed(path, thresholds=np.asarray(self.thresholds, np.float32), **arrays)

    def activations(self, x: np.ndarray, progress=None) -> np.ndarray:
        """(T, C) float32: the members' activations of features ``x`` (T, D), averaged; ``progress(n)``
        is told of the frames done, once over all members."""
        out = np.zeros((x.shape[0], len(self.thresholds)), np.float32)
        for i, m in enumerate(self.members):
            last = i == len(self.members) - 1
            out += m.activations(x, progress=progress if last else None)
        return out / len(self.members)


@lru_cache(maxsize=2)
def _ensemble(path: Path, mtime_ns: int) -> Ensemble:
    """Ensemble._read, once per file as it is (a retrained file is read again)."""
    return Ensemble._read(path)
