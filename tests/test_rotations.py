"""`sa_cli.algorithms.rotations` against `scipy.spatial.transform.Rotation` on random inputs."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sa_cli.algorithms.rotations import (
    quat_angle,
    quat_conjugate,
    quat_from_matrix,
    quat_from_rotvec,
    quat_from_rpy,
    quat_from_yaw,
    quat_multiply,
    quat_to_matrix,
    quat_to_rotvec,
    rotation_vector,
)

RNG = np.random.default_rng(18)
A = Rotation.random(200, random_state=1)
B = Rotation.random(200, random_state=2)


def _same_rotation(q1: np.ndarray, q2: np.ndarray) -> bool:
    """q and −q are the same rotation."""
    return bool(np.all(np.abs(np.abs(np.sum(q1 * q2, axis=-1)) - 1.0) < 1e-12))


def test_product_conjugate_and_matrix_match_scipy() -> None:
    assert _same_rotation(quat_multiply(A.as_quat(), B.as_quat()), (A * B).as_quat())
    assert np.allclose(quat_conjugate(A.as_quat()), A.inv().as_quat(), atol=1e-12)
    assert np.allclose(quat_to_matrix(A.as_quat()), A.as_matrix(), atol=1e-12)
    assert _same_rotation(quat_from_matrix(A.as_matrix()), A.as_quat())
    assert quat_to_matrix(A.as_quat()[0]).shape == (3, 3)  # one quaternion, too


def test_rotvec_rpy_and_yaw_match_scipy() -> None:
    v = RNG.normal(size=(200, 3)) * RNG.choice([1e-10, 1e-3, 1.0], size=(200, 1))
    assert np.allclose(quat_from_rotvec(v), Rotation.from_rotvec(v).as_quat(), atol=1e-12)
    rv = A.as_rotvec()
    assert np.allclose(quat_to_rotvec(A.as_quat()), rv, atol=1e-9)
    assert np.allclose(quat_to_rotvec(-A.as_quat()), rv, atol=1e-9)  # shortest rotation either sign
    rpy = RNG.uniform(-np.pi, np.pi, size=(200, 3))
    assert np.allclose(quat_from_rpy(rpy), Rotation.from_euler("xyz", rpy).as_quat(), atol=1e-12)
    for yaw in (-2.5, 0.0, 0.7, 3.0):
        assert np.allclose(quat_from_yaw(yaw), Rotation.from_euler("z", yaw).as_quat(), atol=1e-12)


def test_angle_and_rotation_vector_match_scipy() -> None:
    rel = B * A.inv()
    assert np.allclose(quat_angle(A.as_quat(), B.as_quat()), rel.magnitude(), atol=1e-9)
    assert np.allclose(rotation_vector(A.as_quat(), B.as_quat()), rel.as_rotvec(), atol=1e-9)
    # unnormalised inputs are normalised; a zero quaternion (orientation unknown) gives no rotation
    assert np.allclose(rotation_vector(3.0 * A.as_quat(), 0.5 * B.as_quat()), rel.as_rotvec(), atol=1e-9)
    assert np.array_equal(rotation_vector(np.zeros(4), B.as_quat()[0]), np.zeros(3))
