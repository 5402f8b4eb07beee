"""Forward kinematics on a tiny inline chain, and the solved poses of the rock kit."""

import numpy as np
import pytest

from mvrender.animation.kinematics import euler_matrices, forward_kinematics, transform_points


def test_three_joint_chain_positions():
    parents = np.array([-1, 0, 1])
    offsets = np.array([[1.0, 2.0, 3.0], [0.0, -1.0, 0.0], [0.0, -0.5, 0.0]])
    angles = np.zeros((2, 3, 3))
    angles[1, 1, 0] = 90.0  # frame 1: the middle joint swings forwards (+rx) by 90°
    world = forward_kinematics(parents, offsets, angles)
    assert world.shape == (2, 3, 4, 4)
    np.testing.assert_allclose(world[0, 2, :3, 3], [1.0, 0.5, 3.0], atol=1e-12)
    # +rx swings a bone hanging along -Y towards -Z (forwards, the drummer faces -Z)
    np.testing.assert_allclose(world[1, 2, :3, 3], [1.0, 1.0, 2.5], atol=1e-12)


def test_euler_convention_and_orthonormal():
    rng = np.random.default_rng(1)
    a = rng.uniform(-180, 180, (50, 3))
    R = euler_matrices(a)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    rz = euler_matrices(np.array([0.0, 90.0, 0.0]))
    np.testing.assert_allclose(rz @ [0, -1, 0], [1, 0, 0], atol=1e-12)  # +rz swings -Y towards +X


def test_transform_points_batch():
    m = np.repeat(np.eye(4)[None], 4, axis=0)
    m[:, :3, 3] = np.arange(12).reshape(4, 3)
    np.testing.assert_allclose(transform_points(m, np.array([1.0, 1.0, 1.0])), np.arange(12).reshape(4, 3) + 1)
