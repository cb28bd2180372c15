"""Quaternion and rotation helpers: the one place `sa` turns, composes and compares orientations.

Quaternions are (x, y, z, w), as everywhere in `sa` (ROS and PyBullet order). Every function is plain
numpy and broadcasts over leading dimensions, because they run per step inside vectorised loops where
building `scipy.spatial.transform.Rotation` objects costs more than the arithmetic; they are tested
against `scipy` (tests/test_rotations.py). `quat_from_matrix` is the exception: it wraps `scipy`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sa_cli.data import FloatArray

_CONJ = np.array([-1.0, -1.0, -1.0, 1.0])


def _norm(v: FloatArray) -> FloatArray:
    """Euclidean norm of the last axis, kept as a trailing axis of length 1."""
    out: FloatArray = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return out


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product a ⊗ b of (x, y, z, w) quaternions (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate (= inverse for unit quaternions) of (..., 4) quaternions."""
    out = np.array(q, dtype=float, copy=True)
    out[..., :3] *= -1.0
    return out


def quat_from_yaw(yaw: float) -> FloatArray:
    """Unit quaternion of a rotation by `yaw` (rad) about z."""
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def quat_from_rotvec(r: ArrayLike) -> FloatArray:
    """Unit quaternion (x, y, z, w) of a rotation vector (axis × angle, rad), shape (..., 3) → (..., 4)."""
    rv = np.asarray(r, dtype=float)
    angle = _norm(rv)
    half = 0.5 * angle
    # sin(θ/2)/θ, with its Taylor series near zero.
    small = angle < 1e-8
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([rv * scale, np.cos(half)], axis=-1)


def quat_to_rotvec(q: ArrayLike) -> FloatArray:
    """Rotation vector (..., 3) of unit quaternions (..., 4), taking the shortest rotation (angle ≤ π)."""
    qa = np.asarray(q, dtype=float)
    qa = np.where(qa[..., 3:4] < 0.0, -qa, qa)
    vec = qa[..., :3]
    s = _norm(vec)
    angle = 2.0 * np.arctan2(s, qa[..., 3:4])
    small = s < 1e-12
    scale = np.where(small, 2.0, angle / np.where(small, 1.0, s))
    return vec * scale


def quat_from_rpy(rpy: ArrayLike) -> FloatArray:
    """Quaternion of fixed-axis roll, pitch, yaw (rad; R = Rz(yaw) Ry(pitch) Rx(roll)), (..., 3) → (..., 4)."""
    e = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(e[..., 0] / 2), np.sin(e[..., 0] / 2)
    cp, sp = np.cos(e[..., 1] / 2), np.sin(e[..., 1] / 2)
    cy, sy = np.cos(e[..., 2] / 2), np.sin(e[..., 2] / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(np.asarray(q, float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def quat_from_matrix(m: ArrayLike) -> FloatArray:
    """Unit quaternions (..., 4) of rotation matrices (..., 3, 3) (`scipy`'s conversion)."""
    from scipy.spatial.transform import Rotation  # heavy; only the grasp executor needs it

    return np.asarray(Rotation.from_matrix(m).as_quat(), dtype=float)


def quat_angle(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Rotation angle (rad) between (…, 4) unit quaternions."""
    qa = np.asarray(a, float)
    qb = np.asarray(b, float)
    rel = quat_multiply(qb * _CONJ, qa)
    angle: FloatArray = 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))
    return angle


def rotation_vector(q_from: FloatArray, q_to: FloatArray) -> FloatArray:
    """Axis-angle vector (rad) of the shortest rotation taking orientation `q_from` to `q_to` (base frame).

    That is axis_angle(q_to ⊗ q_from⁻¹). Quaternions are (x, y, z, w), normalised here; a quaternion of
    norm ~0 (unknown orientation) gives a zero vector.
    """
    nf = np.linalg.norm(q_from, axis=-1, keepdims=True)
    nt = np.linalg.norm(q_to, axis=-1, keepdims=True)
    known = (nf > 1e-9) & (nt > 1e-9)
    qf = q_from / np.where(known, nf, 1.0)
    qt = q_to / np.where(known, nt, 1.0)
    e = quat_multiply(qt, qf * _CONJ)
    e = np.where(e[..., 3:4] < 0, -e, e)  # shortest way round
    xyz, w = e[..., :3], e[..., 3]
    s = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    # angle / s -> 2 as s -> 0 (small-angle limit), written to stay finite.
    factor = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return np.where(known, xyz * factor[..., None], 0.0)
