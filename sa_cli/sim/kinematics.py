"""A kinematic 6-DoF end effector (plus gripper) for the study simulator, batched over trials.

The simulated arm is a free-flying end effector: a twist (vx, vy, vz, wx, wy, wz) in the base
(task) frame moves the position linearly and rotates the orientation about the world-frame axis
ω by ‖ω‖·dt (left multiplication, ``q ← exp(ω dt) ⊗ q``). Quaternions are (x, y, z, w), as
everywhere in `sa`. Positions are clipped to a workspace box. Pure numpy, batched over a leading
dimension B so all trials of a subject × condition advance in lock-step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sa_cli.algorithms.rotations import (
    _norm,
    quat_conjugate,
    quat_from_rotvec,
    quat_from_rpy,
    quat_multiply,
    quat_to_rotvec,
)

__all__ = [
    "EndEffector",
    "Workspace",
    "pose_error",
    "quat_conjugate",
    "quat_from_rotvec",
    "quat_from_rpy",
    "quat_multiply",
    "quat_to_rotvec",
]


def pose_error(x: np.ndarray, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """6-D error toward a goal pose: (x_g − x, rotvec(q_g ⊗ q⁻¹)) in the base frame.

    Args:
        x: (..., 3) positions.
        q: (..., 4) orientations (x, y, z, w).
        goal: (..., 7) goal poses (position + quaternion).

    Returns:
        (..., 6) error: metres, then radians about world axes (the twist direction that reduces it).
    """
    dp = goal[..., :3] - x
    dr = quat_to_rotvec(quat_multiply(goal[..., 3:7], quat_conjugate(q)))
    return np.concatenate([dp, dr], axis=-1)


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box the end effector is kept in (metres, base frame)."""

    low: tuple[float, float, float] = (-0.8, -0.8, -0.05)
    high: tuple[float, float, float] = (0.8, 0.8, 1.0)


class EndEffector:
    """Batched kinematic end effector: B poses integrated from base-frame twists.

    Args:
        x: (B, 3) initial positions.
        q: (B, 4) initial orientations (x, y, z, w).
        workspace: position limits.
    """

    def __init__(self, x: np.ndarray, q: np.ndarray, workspace: Workspace | None = None) -> None:
        self.x = np.array(x, dtype=float, copy=True).reshape(-1, 3)
        q = np.array(q, dtype=float, copy=True).reshape(-1, 4)
        self.q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        self.gripper = np.zeros(self.x.shape[0])
        ws = workspace or Workspace()
        self._low, self._high = np.asarray(ws.low), np.asarray(ws.high)

    def step(self, twist: np.ndarray, dt: float, active: np.ndarray | None = None,
             gripper_velocity: np.ndarray | None = None) -> None:
        """Advance every (active) pose by `twist` (B, 6) for `dt` seconds."""
        twist = np.asarray(twist, dtype=float)
        if active is not None:
            twist = np.where(active[:, None], twist, 0.0)
        self.x = np.clip(self.x + twist[:, :3] * dt, self._low, self._high)
        dq = quat_from_rotvec(twist[:, 3:] * dt)
        q = quat_multiply(dq, self.q)
        self.q = q / _norm(q)
        if gripper_velocity is not None:
            g = np.asarray(gripper_velocity, dtype=float)
            if active is not None:
                g = np.where(active, g, 0.0)
            self.gripper = np.clip(self.gripper + g * dt, 0.0, 1.0)
