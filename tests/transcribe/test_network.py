"""The onset network: its training's gradients are right (finite differences), the package runs what the
training trained (the same outputs on the same windows), the weights `make setup` trained are complete,
a small run of the training tool writes weights the transcriber reads, and the made-up training parts
are playable drum parts. Training itself is tools/train_transcriber.py."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

from mvrender.transcribe import network as nw
from tools import train_transcriber as tt


def _trainer(d: int = 5, seed: int = 3) -> tt.Trainer:
    rng = np.random.default_rng(seed)
    tr = tt.Trainer(rng.normal(size=(50, d)).astype(np.float32), seed=seed)
    tr.p = {k: v.astype(np.float64) + rng.normal(0, 0.05, v.shape) for k, v in tr.p.items()}
    return tr


def test_the_training_gradients_match_finite_differences():
    rng = np.random.default_rng(0)
    tr = _trainer()
    xw = rng.normal(size=(6, len(nw.CONTEXT), 5))
    target = rng.choice([0.0, 0.5, 1.0], size=(6, len(nw.CLASSES)), p=[0.8, 0.1, 0.1])
    w = rng.choice([1.0, tt.QUIET_EVERY], size=6)        # the quiet frames' weight
    _, grads = tr.gradients(xw, target, w)
    for name, g in grads.items():
        for idx in [tuple(rng.integers(0, s) for s in g.shape) for _ in range(4)]:
            keep = tr.p[name][idx]
            tr.p[name][idx] = keep + 1e-6
            up, _ = tr.gradients(xw, target, w)
            tr.p[name][idx] = keep - 1e-6
            down, _ = tr.gradients(xw, target, w)
            tr.p[name][idx] = keep
            assert g[idx] == pytest.approx((up - down) / 2e-6, rel=1e-3, abs=1e-9), (name, idx)


def test_the_network_runs_what_was_trained():
    """Network.activations on a whole song = the trainer's forward pass on each frame's window (zeros
    past the ends), so a trained network transcribes as it was measured."""
    rng = np.random.default_rng(1)
    tr = _trainer()
    x = rng.normal(size=(40, 5)).astype(np.float32)
    net = tr.network()
    net = nw.Network(**{k: np.asarray(getattr(net, k), np.float64) for k in nw.Network.__dataclass_fields__})
    xs = nw.padded((x - tr.mean) / tr.std)
    frames = np.arange(len(x))
    xw = xs[frames[:, None] + (nw.CONTEXT - nw.CONTEXT[0])[None, :]]
    z1 = np.maximum(xw @ tr.p["w1"] + tr.p["b1"], 0.0).reshape(len(x), -1)
    z2 = np.maximum(z1 @ tr.p["w2"] + tr.p["b2"], 0.0)
    want = 1 / (1 + np.exp(-(z2 @ tr.p["w3"] + tr.p["b3"])))
    np.testing.assert_allclose(net.activations(x, chunk=7), want, rtol=1e-4, atol=1e-6)


def test_the_trained_weights_fit_the_network():
    ens = nw.Ensemble.load()
    d = 2 * 74
    assert len(ens.members) >= 2 and ens.thresholds.shape == (len(nw.CLASSES),)
    assert np.all((ens.thresholds > 0.05) & (ens.thresholds < 0.95))
    for net in ens.members:
        assert net.mean.shape == net.std.shape == (d,) and np.all(net.std > 0)
        assert net.w1.shape == (d, nw.F_HIDDEN)
        assert net.w2.shape == (len(nw.CONTEXT) * nw.F_HIDDEN, nw.HIDDEN)
        assert net.w3.shape == (nw.HIDDEN, len(nw.CLASSES)) and net.b3.shape == (len(nw.CLASSES),)
        assert all(np.isfinite(getattr(net, k)).all() for k in nw.Network.__dataclass_fields__)


def test_an_ensemble_averages_its_members_and_saves_as_it_loads(tmp_path):
    rng = np.random.default_rng(2)
    nets = tuple(_trainer(seed=s).network() for s in (4, 5))
    ens = nw.Ensemble(members=nets, thresholds=np.linspace(0.2, 0.6, len(nw.CLASSES)))
    x = rng.normal(size=(30, 5)).astype(np.float32)
    np.testing.assert_allclose(ens.activations(x), (nets[0].activations(x) + nets[1].activations(x)) / 2,
                               rtol=1e-6)
    ens.save(tmp_path / "e.npz")
    back = nw.Ensemble.load(tmp_path / "e.npz")
    np.testing.assert_allclose(back.thresholds, ens.thresholds)
    np.testing.assert_allclose(back.activations(x), ens.activations(x), atol=2e-3)   # float16 weights


def test_the_made_up_parts_are_drum_parts():
    for seed in range(5):
        part = tt.made_up_part(np.random.default_rng(seed), 30.0)
        assert len(part) > 60 and np.all(np.diff(part[:, 0]) >= 0)
        assert part[0, 0] >= 0 and part[-1, 0] < 30.0
        assert np.all((part[:, 2] >= 1) & (part[:, 2] <= 127))
        classes = np.array([nw.class_of_note(n) for n in part[:, 1]])
        assert np.all(classes >= 0)
        assert {0, 1, 2} <= set(classes.tolist())


def test_a_small_training_run_writes_weights_the_transcriber_reads(tmp_path, monkeypatch):
    """What `make setup` runs, at a tenth of a tenth of the clips and one epoch: the clips are made through
    the training soundfonts, the members trained, the pick levels chosen, and the file it writes is an
    ensemble that transcribes."""
    from tests.transcribe.conftest import _need_fluidsynth

    _need_fluidsynth()
    if any(c >= 0 and not (tt.SF2 / f).exists() for f, c, _ in tt.DRUM_FONTS):
        pytest.skip("needs the training soundfonts (make setup installs them: .ci/ensure-fluidsynth)")
    monkeypatch.setattr(tt, "RECIPES", tuple(dataclasses.replace(r, clips=10) for r in tt.RECIPES))
    monkeypatch.setattr(tt, "EPOCHS", 1)
    out = tmp_path / "weights" / "network.npz"
    monkeypatch.setattr(sys, "argv", ["train_transcriber.py", "--out", str(out), "--cache", str(tmp_path)])
    assert tt.main() == 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["network.npz"]      # no part file left
    assert len(list((tmp_path / "varied").glob("clip_*.npz"))) == 10
    ens = nw.Ensemble.load(out)
    assert len(ens.members) == tt.MEMBERS and np.all((ens.thresholds > 0.1) & (ens.thresholds < 0.9))
    x = nw.features(*(np.random.default_rng(0).random((2, 74, 300)).astype(np.float32)))
    act = ens.activations(x)
    assert act.shape == (300, len(nw.CLASSES)) and np.all((act >= 0) & (act <= 1))
