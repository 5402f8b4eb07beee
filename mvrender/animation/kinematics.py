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
    one, zero = np.ones_like(cx), np.zeros_like(cx)
    rx = np.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], -1).reshape(a.shape[:-1] + (3, 3))
    rz = np.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], -1).reshape(a.shape[:-1] + (3, 3))
    ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], -1).reshape(a.shape[:-1] + (3, 3))
    return rx @ rz @ ry


def forward_kinematics(parents: np.ndarray, offsets: np.ndarray, angles_deg: np.ndarray,
                       root: np.ndarray | None = None) -> np.ndarray:
    """World transforms of every joint.

    parents    : (J,) int, parent index (-1 for a root); parents precede children
    offsets    : (J, 3) metres, joint origin in the parent's frame (a root's offset is its world position)
    angles_deg : (F, J, 3) joint angles (rx, rz, ry), degrees
    root       : optional (F, 4, 4) extra transform applied above every root
    returns    : (F, J, 4, 4) float64 joint_world
    """
    angles_deg = np.asarray(angles_deg, dtype=np.float64)
    n_frames, n_joints = angles_deg.shape[:2]
    local = np.zeros((n_frames, n_joints, 4, 4))
    local[..., :3, :3] = euler_matrices(angles_deg)
    local[..., :3, 3] = offsets[None]
    local[..., 3, 3] = 1.0
    world = np.empty_like(local)
    for j in range(n_joints):
        p = parents[j]
        if p < 0:
            world[:, j] = local[:, j] if root is None else root @ local[:, j]
        else:
            world[:, j] = world[:, p] @ local[:, j]
    return world


def transform_points(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (..., 4, 4) transforms to (3,) or (..., 3) points → (..., 3)."""
    points = np.asarray(points, dtype=np.float64)
    return (matrices[..., :3, :3] @ points[..., None])[..., 0] + matrices[..., :3, 3]
