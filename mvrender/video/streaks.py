"""Motion blur that streaks: each sub-frame smeared along its pixels' motion over its share of the shutter.

A sub-frame is a sharp picture at one moment, so K sub-frames of a fast stick show K sticks. Here each
sub-frame is blurred along where its surfaces move during the slice of the shutter it stands for
(``render.motion_streaks``): the K slices join into one streak.

- **Where each pixel goes.** A 1-spp primary-ray pass (Mitsuba's ``aov`` integrator: position, distance,
  shape and triangle index) says which triangle of which mesh a pixel shows and where on it. For the
  moving meshes the point's barycentric coordinates carry it to the same triangle posed at the slice's
  start and end (``Poser`` at those times: exact skinning, not a guess from the picture); both are
  projected through the sub-frame's camera. Static meshes do not move (the camera's own motion within
  a slice is left out: a slice is 1/96 s at the preview).
- **The smear** follows the reconstruction filter of McGuire, Hennessy, Bukowski and Osman, "A
  Reconstruction Filter for Plausible Motion Blur" (I3D 2012): the largest motion in each tile and its
  neighbours sets the direction a pixel gathers along, at jittered points over the slice. Each gathered
  pixel is what this pixel sees at that moment when its own streak reaches here (it is in front) or
  when this pixel's streak uncovers it (it is behind); else this pixel sees itself. So a stick smears
  over the drum head behind it and the head stays sharp, and a streak carries the light of the thing
  that made it (the paper's cone weights brighten a thin streak ~1.7x; these keep it within ~20%).
  Only pixels near motion are filtered: ~30 ms per sub-frame at 640x360.
"""

from __future__ import annotations

import numpy as np

from mvrender.scene.framing import project

MAX_RADIUS_PX = 32          # the longest half-streak (pixels); longer motion is clamped to it
SAMPLES = 15                # gathered pixels per pixel
SOFT_Z = 0.02               # metres: depths closer than this count as the same surface
AOVS = "pp:position,dd:depth,si:shape_index,pi:prim_index"   # the pass's six channels


def _pixels(points: np.ndarray, to_world: np.ndarray, fov_x: float, width: int, height: int) -> np.ndarray:
    """(N, 2) pixel coordinates (x right, y down; a pixel's centre at +0.5) of world points through the
    camera (``scene.framing.project``, scaled to the picture)."""
    xy, _ = project(points, to_world, fov_x, width / height)
    return xy * (width, height)


def barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N, 3) barycentric coordinates of points p in triangles (a, b, c) (each (N, 3)), clamped into the
    triangle (a pixel's sample may lie a hair outside the triangle the ray hit)."""
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = np.where(np.abs(d00 * d11 - d01 * d01) > 1e-20, d00 * d11 - d01 * d01, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    out = np.clip(np.stack([1.0 - v - w, v, w], axis=1), 0.0, 1.0)
    return out / np.maximum(out.sum(axis=1, keepdims=True), 1e-12)


def pixel_motion(aov: np.ndarray, meshes: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                 to_world: np.ndarray, fov_x: float) -> np.ndarray:
    """(H, W, 2) pixels each pixel's surface moves over the slice, end minus start (0 off the moving
    meshes). ``aov``: the (H, W, 6) pass (AOVS); ``meshes``: {shape index as the pass writes it:
    (faces (F, 3), vertices now, at the slice's start, at its end (V, 3))} of the moving meshes."""
    H, W = aov.shape[:2]
    flat = aov.reshape(-1, 6)
    shape = np.rint(flat[:, 4]).astype(np.int64)
    prim = np.rint(flat[:, 5]).astype(np.int64)
    out = np.zeros((H * W, 2), dtype=np.float32)
    for index, (faces, now, start, end) in meshes.items():
        sel = np.flatnonzero((shape == index) & (prim >= 0) & (prim < len(faces)))
        if len(sel) == 0:
            continue
        tri = faces[prim[sel]]
        w = barycentric(flat[sel, :3].astype(np.float64), now[tri[:, 0]], now[tri[:, 1]], now[tri[:, 2]])
        ends = [np.einsum("nk,nkc->nc", w, v[tri]) for v in (start, end)]
        a, b = (_pixels(e, to_world, fov_x, W, H) for e in ends)
        out[sel] = b - a
    return out.reshape(H, W, 2)


def _tile_max(v: np.ndarray, tile: int) -> np.ndarray:
    """(h, w, 2) the longest vector of each tile×tile tile, then of each tile's 3×3 neighbourhood."""
    H, W = v.shape[:2]
    h, w = -(-H // tile), -(-W // tile)
    pad = np.zeros((h * tile, w * tile, 2), dtype=v.dtype)
    pad[:H, :W] = v
    blocks = pad.reshape(h, tile, w, tile, 2).transpose(0, 2, 1, 3, 4).reshape(h, w, tile * tile, 2)
    pick = np.argmax((blocks ** 2).sum(-1), axis=2)
    tiles = np.take_along_axis(blocks, pick[..., None, None], axis=2)[:, :, 0]
    padded = np.pad(tiles, ((1, 1), (1, 1), (0, 0)))
    around = np.stack([padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=2)
    pick = np.argmax((around ** 2).sum(-1), axis=2)
    return np.take_along_axis(around, pick[..., None, None], axis=2)[:, :, 0]


def streak(image: np.ndarray, motion: np.ndarray, depth: np.ndarray, seed: int = 0,
           max_radius: int = MAX_RADIUS_PX, samples: int = SAMPLES) -> np.ndarray:
    """``image`` (H, W, C) smeared along ``motion`` (H, W, 2: pixels over the slice, end minus start),
    ``depth`` (H, W) metres from the camera (0: nothing hit, as far as can be)."""
    H, W = image.shape[:2]
    half = motion.astype(np.float32) * 0.5                       # the paper's V: half the streak
    length = np.hypot(half[..., 0], half[..., 1])
    half = half * np.minimum(1.0, max_radius / np.maximum(length, 1e-6))[..., None]
    length = np.minimum(length, max_radius)
    if length.max() < 0.5:
        return image
    tile = max_radius
    n = _tile_max(half, tile)
    vn = np.repeat(np.repeat(n, tile, axis=0), tile, axis=1)[:H, :W]
    yy, xx = np.nonzero(np.hypot(vn[..., 0], vn[..., 1]) >= 0.5)   # only where something near moves
    vy, vx = vn[yy, xx, 1], vn[yy, xx, 0]
    z = np.where(depth > 0, depth, 1e9).astype(np.float32)
    zx, lx = z[yy, xx], length[yy, xx]
    jitter = np.random.default_rng(seed).random(len(yy)).astype(np.float32) - 0.5
    here = image[yy, xx]
    acc = np.zeros_like(here)
    for i in range(samples):
        t = -1.0 + 2.0 * (i + 0.5 + jitter) / samples            # along [-1, 1]·vn, jittered
        y = np.clip(np.rint(yy + vy * t), 0, H - 1).astype(np.int64)
        x = np.clip(np.rint(xx + vx * t), 0, W - 1).astype(np.int64)
        d = np.hypot(y - yy, x - xx).astype(np.float32)
        ly, zy = length[y, x], z[y, x]
        front = np.clip(1.0 - (zy - zx) / SOFT_Z, 0.0, 1.0)     # the gathered pixel in front of this one
        behind = np.clip(1.0 - (zx - zy) / SOFT_Z, 0.0, 1.0)    # this one in front of it
        # it is seen here when its own streak reaches here, or when this pixel's streak uncovers it
        alpha = np.minimum(front * _cylinder(d, ly) + behind * _cylinder(d, lx), 1.0)[:, None]
        acc += alpha * image[y, x] + (1.0 - alpha) * here
    out = image.copy()
    out[yy, xx] = acc / samples
    return out


def _cylinder(d: np.ndarray, v: np.ndarray) -> np.ndarray:
    u = np.clip((d - 0.95 * v) / np.maximum(0.1 * v, 1e-6), 0.0, 1.0)
    return 1.0 - u * u * (3.0 - 2.0 * u)
