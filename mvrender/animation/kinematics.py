"""Forward kinematics: one vectorised pure function over a parents array, all frames at once."""

from __future__ import annotations

import numpy as np

FRAME_BLOCK = 2000   # frames solved together: their work stays in cache (no power of two: rows a page
                     # apart alias)


def euler_matrices(angles_deg: np.ndarray) -> np.ndarray:
    """Rotation matrices ``Rx(rx) @ Rz(rz) @ Ry(ry)``.

    angles_deg : (..., 3) float, degrees (rx, rz, ry)
    returns    : (..., 3, 3) float64
    """
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    return np.moveaxis(_euler_frame_last(np.moveaxis(a, -1, 0)), (0, 1), (-2, -1))


def _euler_frame_last(a: np.ndarray) -> np.ndarray:
    """``Rx @ Rz @ Ry`` of radians a (3, ...) = (rx, rz, ry) → (3, 3, ...), in a's dtype."""
    return rotations(np.cos(a), np.sin(a), np.empty((3, 3) + a.shape[1:], dtype=a.dtype))


def rotations(cos: np.ndarray, sin: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``Rx @ Rz @ Ry`` (3, 3, ...) into ``out`` from the cosines and sines (3, ...) of (rx, rz, ry): the
    closed form of the product (Rz @ Ry first, then Rx on the left)."""
    (cx, cz, cy), (sx, sz, sy) = cos, sin
    np.multiply(cz, cy, out=out[0, 0, ...])
    np.negative(sz, out=out[0, 1, ...])
    np.multiply(cz, sy, out=out[0, 2, ...])
    m10, m12 = sz * cy, sz * sy
    np.multiply(cx, m10, out=out[1, 0, ...])
    out[1, 0, ...] += sx * sy
    np.multiply(cx, cz, out=out[1, 1, ...])
    np.multiply(cx, m12, out=out[1, 2, ...])
    out[1, 2, ...] -= sx * cy
    np.multiply(sx, m10, out=out[2, 0, ...])
    out[2, 0, ...] -= cx * sy
    np.multiply(sx, cz, out=out[2, 1, ...])
    np.multiply(sx, m12, out=out[2, 2, ...])
    out[2, 2, ...] += cx * cy
    return out


def forward_kinematics(parents: np.ndarray, offsets: np.ndarray, angles_deg: np.ndarray,
                       root: np.ndarray | None = None, dtype=np.float64,
                       joints: np.ndarray | None = None) -> np.ndarray:
    """World transforms of every joint (or of ``joints`` only).

    parents    : (J,) int, parent index (-1 for a root); parents precede children
    offsets    : (J, 3) metres, joint origin in the parent's frame (a root's offset is its world position)
    angles_deg : (F, J, 3) joint angles (rx, rz, ry), degrees (fastest with the frame axis contiguous)
    root       : optional (F, 4, 4) extra transform applied above every root
    dtype      : of the result and of the arithmetic (float32 for a Motion, float64 for the IK solver)
    joints     : optional (N,) joint indices to return; only they and their ancestors are solved
    returns    : (F, J, 4, 4) joint_world, or (F, N, 4, 4) with ``joints``

    Joints whose angles never change (nor their ancestors') are solved once. The others are solved in
    blocks of FRAME_BLOCK frames with the frame axis last, so every product is a contiguous vector
    operation over the frames of a block, and a block's work stays in cache.
    """
    angles_deg = np.asarray(angles_deg)
    n_frames, n_joints = angles_deg.shape[:2]
    wanted = np.arange(n_joints) if joints is None else np.asarray(joints, dtype=np.int64)
    needed = np.zeros(n_joints, dtype=bool)
    for j in wanted:
        while j >= 0 and not needed[j]:
            needed[j], j = True, parents[j]
    varying = np.any(angles_deg != angles_deg[:1], axis=0).any(axis=1)
    moving = np.zeros(n_joints, dtype=bool)
    for j in np.flatnonzero(needed):
        moving[j] = varying[j] or root is not None or (parents[j] >= 0 and moving[parents[j]])
    turning = varying & moving                       # the joints whose own rotation changes
    slot, turning_slot = np.cumsum(needed) - 1, np.cumsum(turning) - 1
    offsets = offsets.astype(dtype)
    first = _euler_frame_last(np.radians(angles_deg[0].astype(dtype)).T)       # (3, 3, J)
    block = min(FRAME_BLOCK, n_frames)
    world = np.empty((int(needed.sum()), 4, 4, block), dtype=dtype)           # one block, frame axis last
    world[:, 3, :3] = 0.0
    world[:, 3, 3] = 1.0
    for j in np.flatnonzero(needed & ~moving):  # constant: solved on one frame, kept for every block
        p, out = parents[j], world[slot[j]]
        if p < 0:
            out[:3, :3] = first[:, :, j, None]
            out[:3, 3] = offsets[j][:, None]
        else:
            P = world[slot[p], :3, :3, :1]
            out[:3, :3] = np.einsum("rkf,kcf->rcf", P, first[:, :, j, None])
            out[:3, 3] = np.einsum("rkf,k->rf", P, offsets[j]) + world[slot[p], :3, 3, :1]
    result = np.empty((n_frames, len(wanted), 4, 4), dtype=dtype)
    for f0 in range(0, n_frames, block):
        f1 = min(f0 + block, n_frames)
        w = world[..., :f1 - f0]
        rad = np.radians(angles_deg[f0:f1].transpose(2, 1, 0)[:, turning], dtype=dtype)  # (3, Jt, B)
        local = _euler_frame_last(rad)                                                  # (3, 3, Jt, B)
        if root is not None:
            root_rot = np.moveaxis(root[f0:f1, :3, :3].astype(dtype), 0, 2)
            root_pos = np.moveaxis(root[f0:f1, :3, 3].astype(dtype), 0, 1)
        for j in np.flatnonzero(moving):
            p, out = parents[j], w[slot[j]]
            L = local[:, :, turning_slot[j]] if turning[j] else first[:, :, j, None]
            if p < 0 and root is None:
                out[:3, :3] = L
                out[:3, 3] = offsets[j][:, None]
                continue
            P, pp = (root_rot, root_pos) if p < 0 else (w[slot[p], :3, :3], w[slot[p], :3, 3])
            np.einsum("rkf,kcf->rcf", P, L, out=out[:3, :3])
            np.einsum("rkf,k->rf", P, offsets[j], out=out[:3, 3])
            out[:3, 3] += pp
        result[f0:f1] = (w if joints is None else w[slot[wanted]]).transpose(3, 0, 1, 2)
    return result


def transform_points(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (..., 4, 4) transforms to (3,) or (..., 3) points → (..., 3), float64."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim == 1:  # one point for all: a sum of the matrices' columns
        x, y, z = points
        return (matrices[..., :3, 0] * x + matrices[..., :3, 1] * y + matrices[..., :3, 2] * z
                + matrices[..., :3, 3])
    return (matrices[..., :3, :3] @ points[..., None])[..., 0] + matrices[..., :3, 3]
