"""PyBullet depth rendering into point clouds with per-point ground-truth labels (DESIGN §6).

The depth buffer value d ∈ [0, 1] of OpenGL's perspective projection is linearized as
``z = far·near / (far − (far − near)·d)`` (distance along the optical axis); pixel (u, v) is
taken at its centre (u + 0.5, v + 0.5), plus the tiny renderer's measured half-pixel shifts
(`CameraSpec.renderer_col_shift`, `renderer_row_shift`); PyBullet's view and projection matrices are column-major
(``np.array(m).reshape(4, 4).T`` is the usual row-major matrix). Clouds are returned in the
camera's optical frame (X right, Y down, Z forward), the frame of a real RGB-D sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sa_cli.errors import SimulationError
from sa_cli.sim.arm import p  # pybullet, imported with its C-level stdout banner silenced


@dataclass(frozen=True)
class CameraSpec:
    """Intrinsics of the simulated RGB-D sensor (defaults: a Kinect v1 at 640 × 480).

    Attributes:
        width: image width (pixels).
        height: image height (pixels).
        fov_deg: vertical field of view (deg); Kinect v1: 43°.
        near: near clipping plane (m).
        far: far clipping plane (m); pixels at the far plane are "no return" (NaN).
        noise_sigma0: depth noise σ at z = 0 (m): σ(z) = σ0 + k·z² (a Kinect-like model).
        noise_k: quadratic depth-noise coefficient (1/m).
        renderer_col_shift: shift (pixels) of PyBullet's tiny renderer sampling point on top of
            the +0.5 pixel centre, along image columns (measured: −0.5, it samples at u).
        renderer_row_shift: the same along rows (measured: +0.5, it samples at v + 1 from the
            top). With both a rendered floor back-projects to z = 0 within 1e-4 m and cube edges
            land on the cube (tests/test_scenes.py); with plain pixel centres 160 × 120 images are
            off by up to 12 mm. Set both to 0 for a renderer that samples pixel centres.
    """

    width: int = 640
    height: int = 480
    fov_deg: float = 43.0
    near: float = 0.1
    far: float = 8.0
    noise_sigma0: float = 0.0005
    noise_k: float = 0.0015
    renderer_col_shift: float = -0.5
    renderer_row_shift: float = 0.5

    def validate(self) -> None:
        """Raises SimulationError on impossible values."""
        if self.width < 2 or self.height < 2 or not 0 < self.fov_deg < 180 or not 0 < self.near < self.far:
            raise SimulationError("camera: need width, height >= 2, 0 < fov < 180, 0 < near < far")


@dataclass(frozen=True)
class RenderedCloud:
    """An organized cloud rendered from PyBullet.

    Attributes:
        xyz: (H, W, 3) float32 points in the optical frame, NaN where nothing was hit.
        rgb: (H, W, 3) uint8 colours.
        body: (H, W) int32 PyBullet body unique id per pixel (−1: nothing).
        world_from_camera: (4, 4) pose of the optical frame in the world.
        link: (H, W) int32 link index of the body per pixel (−1: the base, or nothing); a compound body's
            parts are its base and links, so this tells which part a point is on.
    """

    xyz: np.ndarray
    rgb: np.ndarray
    body: np.ndarray
    world_from_camera: np.ndarray
    link: np.ndarray | None = None


def look_at_pose(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """World pose (4 × 4) of an optical frame at `eye` looking at `target` (Y toward −up).

    Raises:
        SimulationError: eye equals target, or the view direction is parallel to `up`.
    """
    eye = np.asarray(eye, dtype=np.float64)
    up_v = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    if np.linalg.norm(z) < 1e-9:
        raise SimulationError("camera eye equals target")
    z /= np.linalg.norm(z)
    x = np.cross(z, up_v)
    if np.linalg.norm(x) < 1e-9:
        raise SimulationError("camera looks along the up axis; pick another target")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def level_pose(world_from_camera: np.ndarray) -> np.ndarray:
    """The level camera frame (DESIGN §5.2): same origin, Y straight down, Z the horizontal forward.

    Raises:
        SimulationError: the camera looks straight down (no horizontal forward).
    """
    fwd = world_from_camera[:3, 2].copy()
    fwd[2] = 0.0
    if np.linalg.norm(fwd) < 1e-9:
        raise SimulationError("camera looks straight down; the level frame is undefined")
    z = fwd / np.linalg.norm(fwd)
    y = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, world_from_camera[:3, 3]
    return pose


def render(
    client: int,
    world_from_camera: np.ndarray,
    spec: CameraSpec | None = None,
    *,
    rng: np.random.Generator | None = None,
) -> RenderedCloud:
    """Render depth + colour + segmentation from a camera pose and back-project to a cloud.

    Args:
        client: PyBullet physics client id (p.DIRECT is enough: the tiny renderer is used).
        world_from_camera: (4, 4) optical-frame pose in the world (see `look_at_pose`).
        spec: intrinsics and noise.
        rng: adds depth noise σ(z) along each ray when given (deterministic for a seeded rng).

    Returns:
        The organized cloud in the optical frame.
    """
    spec = spec or CameraSpec()
    spec.validate()
    pose = np.asarray(world_from_camera, dtype=np.float64)
    eye = pose[:3, 3]
    target = eye + pose[:3, 2]
    up = -pose[:3, 1]
    view = p.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist(), physicsClientId=client)
    proj = p.computeProjectionMatrixFOV(spec.fov_deg, spec.width / spec.height, spec.near, spec.far,
                                        physicsClientId=client)
    # with this flag a pixel's value is uid + (link + 1) << 24 (PyBullet's getCameraImage documentation)
    _, _, rgba, depth, seg = p.getCameraImage(
        spec.width, spec.height, viewMatrix=view, projectionMatrix=proj,
        renderer=p.ER_TINY_RENDERER, flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=client,
    )
    depth = np.asarray(depth, dtype=np.float64).reshape(spec.height, spec.width)
    seg = np.asarray(seg, dtype=np.int64).reshape(spec.height, spec.width)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(spec.height, spec.width, 4)[..., :3]
    return backproject(depth, seg, rgb, view, proj, spec, rng=rng)


def backproject(
    depth: np.ndarray,
    seg: np.ndarray,
    rgb: np.ndarray,
    view: Any,
    proj: Any,
    spec: CameraSpec,
    *,
    rng: np.random.Generator | None = None,
) -> RenderedCloud:
    """Depth buffer → optical-frame points (the formulas of the module docstring).

    Args:
        depth: (H, W) OpenGL depth buffer values in [0, 1].
        seg: (H, W) segmentation mask: body unique id + (link index + 1) << 24; −1 background.
        rgb: (H, W, 3) colours.
        view: PyBullet view matrix (16 floats, column-major).
        proj: PyBullet projection matrix (16 floats, column-major).
        spec: the camera (near, far).
        rng: optional noise generator.

    Returns:
        The organized cloud.
    """
    h, w = depth.shape
    near, far = spec.near, spec.far
    z = far * near / (far - (far - near) * depth)
    hit = (depth < 1.0 - 1e-7) & (seg >= 0)
    if rng is not None:
        sigma = spec.noise_sigma0 + spec.noise_k * z**2
        z = z + rng.standard_normal(z.shape) * sigma
    p_mat = np.asarray(proj, dtype=np.float64).reshape(4, 4).T
    v_mat = np.asarray(view, dtype=np.float64).reshape(4, 4).T
    u = (np.arange(w) + 0.5 + spec.renderer_col_shift) / w * 2 - 1
    v = 1 - (np.arange(h) + 0.5 + spec.renderer_row_shift) / h * 2
    x_eye = u[None, :] * z / p_mat[0, 0]
    y_eye = v[:, None] * z / p_mat[1, 1]
    xyz = np.stack([x_eye, -y_eye, z], axis=-1)  # OpenGL eye (x, y, −z) → optical (x, −y, z)
    xyz[~hit] = np.nan
    world_from_eye = np.linalg.inv(v_mat)
    world_from_cam = world_from_eye @ np.diag([1.0, -1.0, -1.0, 1.0])
    body = np.where(hit, seg & ((1 << 24) - 1), -1).astype(np.int32)
    link = np.where(hit, (seg >> 24) - 1, -1).astype(np.int32)
    return RenderedCloud(xyz=xyz.astype(np.float32), rgb=rgb.copy(), body=body, world_from_camera=world_from_cam,
                         link=link)
