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
    np.testing.assert_allclose(transform_points(m, np.array([1.0, 1.0, 1.0])),
                               np.arange(12).reshape(4, 3) + 1)


def _reference_fk(parents, offsets, angles):
    """One frame, one joint at a time: parent_world @ translate(offset) @ rotation(angles)."""
    world = np.zeros((len(angles), len(parents), 4, 4))
    for f in range(len(angles)):
        for j, p in enumerate(parents):
            local = np.eye(4)
            local[:3, :3] = euler_matrices(angles[f, j])
            local[:3, 3] = offsets[j]
            world[f, j] = local if p < 0 else world[f, p] @ local
    return world


@pytest.mark.parametrize("dtype, atol", [(np.float64, 1e-12), (np.float32, 2e-6)])
def test_fk_equals_the_joint_by_joint_products(dtype, atol):
    # a branching skeleton, more frames than one block, a still root and a joint that never turns
    parents = np.array([-1, 0, 1, 1, 3, 0, 5])
    rng = np.random.default_rng(4)
    offsets = rng.uniform(-0.4, 0.4, (7, 3))
    angles = rng.uniform(-120.0, 120.0, (2500, 7, 3))
    angles[:, 0] = angles[0, 0]
    angles[:, 4] = (10.0, -20.0, 30.0)
    ref = _reference_fk(parents, offsets, angles)
    world = forward_kinematics(parents, offsets, angles, dtype=dtype)
    assert world.shape == (2500, 7, 4, 4) and world.dtype == dtype
    np.testing.assert_allclose(world, ref, atol=atol)
    np.testing.assert_allclose(forward_kinematics(parents, offsets, angles, dtype=dtype, joints=[4, 2]),
                               ref[:, [4, 2]], atol=atol)
