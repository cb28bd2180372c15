"""Point clouds as numpy arrays: the `Cloud` container, units, voxel grids, normals, frames.

Pure numpy/scipy (DESIGN §1, §5): no file I/O here (readers live in `sa_cli.replay.clouds`).
Conventions: coordinates are float64 metres; a camera frame is the optical frame of the sensor
(X left-to-right, Y top-to-bottom, Z back-to-front), so the ground's "up" is ``-Y`` when the camera
is level (DESIGN §5.2).
"""

from __future__ import annotations

import numpy as np

# One normal estimator for all of perception, PCL's NormalEstimation (docs/perception.md): re-exported here.
from sa_cli.algorithms.perception.surface import estimate_normals as estimate_normals

# The container and its constructor live in the leaf module; re-exported here.
from sa_cli.data import MM_MEDIAN_RANGE as MM_MEDIAN_RANGE
from sa_cli.data import Cloud as Cloud
from sa_cli.data import FloatArray, IntArray
from sa_cli.data import detect_units as detect_units
from sa_cli.data import make_cloud as make_cloud
from sa_cli.data import unpack_rgb as unpack_rgb


def camera_pose_from_transform(world_from_camera: FloatArray) -> tuple[float, FloatArray]:
    """Camera height above the ground and the up axis in the camera frame, from its world pose.

    The world is z-up with the ground at z = 0 (the PyBullet scenes; ROS ``map``/``odom`` frames).

    Args:
        world_from_camera: (4, 4) pose of the cloud's frame in the world.

    Returns:
        (height, up (3,)) with up = Rᵀ·(0, 0, 1).
    """
    m = np.asarray(world_from_camera, dtype=np.float64)
    return float(m[2, 3]), m[:3, :3].T @ np.array([0.0, 0.0, 1.0])


def voxel_downsample(xyz: FloatArray, voxel: float) -> tuple[FloatArray, IntArray]:
    """Voxel-grid filter (PCL ``VoxelGrid`` semantics: one centroid per occupied voxel).

    Args:
        xyz: (N, 3) points.
        voxel: edge length of the cubic voxels (m), > 0.

    Returns:
        (centroids (M, 3), inverse (N,)) with ``inverse[i]`` the voxel of point i; voxels are
        ordered by their integer key, so the result is deterministic.

    Raises:
        ValueError: `voxel` is not positive.
    """
    if voxel <= 0:
        raise ValueError("voxel must be > 0")
    if len(xyz) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    keys = np.floor(xyz / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, inverse = np.unique(flat, return_inverse=True)
    inverse = inverse.ravel()
    m = int(inverse.max()) + 1
    counts = np.bincount(inverse, minlength=m).astype(np.float64)
    centroids = np.stack([np.bincount(inverse, weights=xyz[:, k], minlength=m) for k in range(3)], axis=1)
    return centroids / counts[:, None], inverse.astype(np.int64)


def plane_basis(normal: FloatArray, forward: FloatArray | None = None) -> FloatArray:
    """An orthonormal basis (3, 3) whose rows are (u, v, n) with n = `normal`.

    Args:
        normal: (3,) plane normal (normalized here).
        forward: optional (3,) direction whose projection on the plane becomes ``v``
            (default the camera's +Z, or +X when Z is nearly parallel to the normal).

    Returns:
        Rows u, v, n, right-handed (u × v = n).
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    f = np.array([0.0, 0.0, 1.0]) if forward is None else np.asarray(forward, dtype=np.float64)
    f = f - n * (f @ n)
    if np.linalg.norm(f) < 1e-6:
        f = np.array([1.0, 0.0, 0.0]) - n * n[0]
    v = f / np.linalg.norm(f)
    u = np.cross(v, n)
    return np.stack([u, v, n])


def project(xyz: FloatArray, rows: FloatArray) -> FloatArray:
    """Coordinates of (N, 3) points along the rows of a (k, 3) matrix: ``xyz @ rows.T``.

    Computed with `np.einsum` rather than BLAS: for an inner dimension of 3 it is as fast
    single-threaded and does not stall when BLAS threads compete for busy cores (measured 10×
    faster on a loaded 2-core machine for 300k points).
    """
    out: FloatArray = np.einsum("ij,kj->ik", np.asarray(xyz, dtype=np.float64), np.asarray(rows, dtype=np.float64))
    return out


def dot3(xyz: FloatArray, v: FloatArray) -> FloatArray:
    """``xyz @ v`` for (N, 3) points and a (3,) vector, without BLAS (see `project`)."""
    out: FloatArray = np.einsum("ij,j->i", np.asarray(xyz, dtype=np.float64), np.asarray(v, dtype=np.float64))
    return out


def transform_points(xyz: FloatArray, matrix: FloatArray) -> FloatArray:
    """Apply a 4×4 homogeneous transform to (N, 3) points."""
    m = np.asarray(matrix, dtype=np.float64)
    return project(xyz, m[:3, :3]) + m[:3, 3]
