"""Forward kinematics: one vectorised pure function over a parents array, all frames at once."""

from __future__ import annotations

import numpy as np


def euler_matrices(angles_deg: np.ndarray) -> np.ndarray:
    """Rotation matrices ``Rx(rx) @ Rz(rz) @ Ry(ry)``.

    angles_deg : (..., 3) float, degrees (rx, rz, ry)
    returns    : (..., 3, 3) float64
    """
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    cx, sx = np.cos(a[..., 0]), np.sin(a[..., 0])
    cz, sz = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(a.shape[:-1] + (3, 3))
    # Rz @ Ry first, then Rx on the left (closed form of the product)
    out[..., 0, 0] = cz * cy
    out[..., 0, 1] = -sz
    out[..., 0, 2] = cz * sy
    m10, m11, m12 = sz * cy, cz, sz * sy
    m20, m21, m22 = -sy, 0.0, cy
    out[..., 1, 0] = cx * m10 - sx * m20
    out[..., 1, 1] = cx * m11 - sx * m21
    out[..., 1, 2] = cx * m12 - sx * m22
    out[..., 2, 0] = sx * m10 + cx * m20
    out[..., 2, 1] = sx * m11 + cx * m21
    out[..., 2, 2] = sx * m12 + cx * m22
    return out


def forward_kinematics(parents: np.ndarray, offsets: np.ndarray, angles_deg: np.ndarray,
                       root: np.ndarray | None = None, dtype=np.float64) -> np.ndarray:
    """World transforms of every joint.

    parents    : (J,) int, parent index (-1 for a root); parents precede children
    offsets    : (J, 3) metres, joint origin in the parent's frame (a root's offset is its world position)
    angles_deg : (F, J, 3) joint angles (rx, rz, ry), degrees
    root       : optional (F, 4, 4) extra transform applied above every root
    dtype      : of the result (float32 for a Motion, float64 for the IK solver)
    returns    : (F, J, 4, 4) joint_world

    Internally the frame axis is last, so every product is a contiguous vector operation over frames.
    """
    angles_deg = np.asarray(angles_deg, dtype=np.float64)
    n_frames, n_joints = angles_deg.shape[:2]
    # joints whose angles never change (and whose ancestors don't) are solved once and broadcast
    varying = np.any(angles_deg != angles_deg[:1], axis=0).any(axis=-1)
    moving = np.zeros(n_joints, dtype=bool)
    for j in range(n_joints):
        moving[j] = varying[j] or root is not None or (parents[j] >= 0 and moving[parents[j]])
    local = np.ascontiguousarray(np.moveaxis(euler_matrices(angles_deg[:, moving]), (0, 1), (3, 2)))
    slot = np.cumsum(moving) - 1
    first = euler_matrices(angles_deg[0])                               # (J, 3, 3)
    rot = np.empty((n_joints, 3, 3, n_frames))
    pos = np.empty((n_joints, 3, n_frames))
    for j in range(n_joints):
        p = parents[j]
        if moving[j]:
            L = local[:, :, slot[j]]
        else:
            L = first[j][:, :, None]
        if p < 0:
            if root is None:
                rot[j] = L
                pos[j] = offsets[j][:, None]
                continue
            P = np.moveaxis(root[:, :3, :3], 0, 2)
            pp = np.moveaxis(root[:, :3, 3], 0, 1)
        else:
            P, pp = rot[p], pos[p]
        if not moving[j]:  # constant: compute on one frame, broadcast
            P0, pp0 = P[:, :, :1], pp[:, :1]
            rot[j] = np.einsum("rkf,kcf->rcf", P0, L)
            pos[j] = np.einsum("rkf,k->rf", P0, offsets[j]) + pp0
            continue
        for r in range(3):
            for c in range(3):
                rot[j, r, c] = P[r, 0] * L[0, c] + P[r, 1] * L[1, c] + P[r, 2] * L[2, c]
            o = offsets[j]
            pos[j, r] = P[r, 0] * o[0] + P[r, 1] * o[1] + P[r, 2] * o[2] + pp[r]
    world = np.zeros((n_frames, n_joints, 4, 4), dtype=dtype)
    world[..., :3, :3] = np.moveaxis(rot, (0, 3), (1, 0))
    world[..., :3, 3] = np.moveaxis(pos, (0, 2), (1, 0))
    world[..., 3, 3] = 1.0
    return world


def transform_points(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (..., 4, 4) transforms to (3,) or (..., 3) points → (..., 3)."""
    points = np.asarray(points, dtype=np.float64)
    return (matrices[..., :3, :3] @ points[..., None])[..., 0] + matrices[..., :3, 3]
