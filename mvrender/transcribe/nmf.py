"""Non-negative matrix factorisation with drum templates adapted to the song (semi-adaptive NMF,
Dittmar & Gärtner 2014): V ≈ W H under the generalised Kullback-Leibler divergence, W starting at the
templates and let drift towards the song's own drum sounds, a little more each iteration.

    w, h = factorise(v, w0)      # v : (B, T), w0 : (B, K) → w : (B, K) columns summing to 1, h : (K, T)
"""

from __future__ import annotations

import numpy as np

N_ITER = 40
ADAPT = 0.6               # how far W may move from the templates by the last iteration (0: fixed)
EPS = 1e-9


def factorise(v: np.ndarray, w0: np.ndarray, n_iter: int = N_ITER, adapt: float = ADAPT,
              progress=None) -> tuple[np.ndarray, np.ndarray]:
    """W (B, K) and H (K, T) float32 with V ≈ W H. W is the blend (1 - a) W0 + a W_upd, a rising from 0
    to ``adapt`` as (i / n_iter)²; columns kept summing to 1, so H carries each component's magnitude.
    ``progress(1)`` is called after every iteration."""
    v = np.asarray(v, dtype=np.float32) + EPS
    w0 = np.asarray(w0, dtype=np.float32)
    w = w0.copy()
    h = np.maximum(w.T @ v, EPS) / max(float(w.shape[0]), 1.0)
    for i in range(n_iter):
        wh = w @ h + EPS
        h *= (w.T @ (v / wh)) / (w.sum(axis=0)[:, None] + EPS)
        if adapt > 0:
            wh = w @ h + EPS
            upd = w * ((v / wh) @ h.T) / (h.sum(axis=1)[None, :] + EPS)
            upd /= upd.sum(axis=0, keepdims=True) + EPS
            a = adapt * ((i + 1) / n_iter) ** 2
            w = (1 - a) * w0 + a * upd
            w /= w.sum(axis=0, keepdims=True) + EPS
        if progress is not None:
            progress(1)
    return w, h
