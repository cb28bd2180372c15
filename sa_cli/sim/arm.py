"""Kinova arm models in PyBullet (DESIGN §6): loading headless, FK, IK, limits, collisions, gripper, frames.

Two models live in `sa_cli/sim/assets/`: the JACO2 7-DoF spherical-wrist arm (`j2s7s300.urdf`) and the
MICO 6-DoF (`mico.urdf`, m1n6s200). Both are written from Kinova's published kinematics with simple
cylinder/box geometry; their hands are prismatic finger pads closing along the end-effector y axis.

Frames: FK returns the **tool frame**, the frame Kinova's driver publishes as `tool_pose`. Its origin is
the URDF end effector (0.16 m beyond the last joint); its orientation is the end effector's turned by
`ArmSpec.tool_yaw` about its z axis (−π/2 on the JACO2, found by comparing the URDF with the recorded
`tool_pose` of the argallab/kd bags: the difference is a constant 90° about z to within 0.1°).

Everything runs in `p.DIRECT` (no display); frames use the tiny renderer.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sa_cli.algorithms.rotations import quat_angle, quat_from_yaw
from sa_cli.algorithms.rotations import quat_multiply as quat_mul
from sa_cli.errors import ConfigError, SimulationError


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level prints of pybullet: `argv[0]=` on stdout and the `pybullet build time` banner, which
    it writes to stderr on import (buffered, so it would otherwise appear when the process exits)."""
    fds = []
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
            fds.append(stream.fileno())
        except (AttributeError, OSError, ValueError):
            continue
    saved = [os.dup(fd) for fd in fds]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(devnull, fd)
        yield
    finally:
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
        for fd, keep in zip(fds, saved, strict=True):
            os.dup2(keep, fd)
            os.close(keep)
        os.close(devnull)


with _quiet_stdout():
    import pybullet as p
    from pybullet_utils.bullet_client import BulletClient


@dataclass(frozen=True)
class ArmSpec:
    """What `Arm` needs to know about one model beyond its URDF.

    Attributes:
        name: model name (`j2s7s300`, `mico`).
        urdf: file name in `sa_cli/sim/assets/`.
        prefix: joint/link name prefix of the URDF (and of the Kinova driver's `joint_state`).
        dof: number of arm joints.
        tool_yaw: rotation about the end-effector z axis from the URDF end effector to the tool frame.
        home: a comfortable configuration (rad), used as IK seed and starting pose.
        finger_closed_rad: recorded Kinova finger angle of a closed hand (maps joint_state fingers to pads).
    """

    name: str
    urdf: str
    prefix: str
    dof: int
    tool_yaw: float
    home: tuple[float, ...]
    finger_closed_rad: float = 1.51


ARMS: dict[str, ArmSpec] = {
    "j2s7s300": ArmSpec(
        name="j2s7s300", urdf="j2s7s300.urdf", prefix="j2s7s300", dof=7, tool_yaw=-np.pi / 2,
        home=(4.71, 2.84, 0.0, 0.75, 4.62, 4.48, 4.88),
    ),
    "mico": ArmSpec(
        name="mico", urdf="mico.urdf", prefix="m1n6s200", dof=6, tool_yaw=0.0,
        home=(4.80, 2.92, 1.00, 4.20, 1.45, 1.32),
    ),
}

#: Joint angles, positions or quaternions: a sequence or an array of floats (read with ``np.asarray(v, float)``).
Vector = Sequence[float] | NDArray[np.float64]

# PyBullet IK stops iterating when the position residual (m) falls below this.
IK_RESIDUAL = 1e-5

# Links closer than this (m) count as in collision.
COLLISION_MARGIN = 0.0


def arm_spec(name: str) -> ArmSpec:
    """The spec of a named arm.

    Raises:
        ConfigError: unknown arm name.
    """
    key = {"m1n6s200": "mico", "jaco2": "j2s7s300", "jaco": "j2s7s300"}.get(name, name)
    if key not in ARMS:
        raise ConfigError(f"unknown arm {name!r}; choose one of {', '.join(ARMS)}")
    return ARMS[key]


def asset_path(file_name: str) -> Path:
    """Absolute path of a file in `sa_cli/sim/assets/`."""
    return Path(str(resources.files("sa_cli.sim").joinpath("assets", file_name)))


def connect() -> BulletClient:
    """A new headless PyBullet client (`p.DIRECT`)."""
    with _quiet_stdout():
        return BulletClient(connection_mode=p.DIRECT)


@dataclass(frozen=True)
class IKResult:
    """One IK solution.

    Attributes:
        q: joint angles (rad), length `dof`, inside the joint limits.
        position_error: distance (m) between FK(q) and the target.
        rotation_error: angle (rad) between FK(q) and the target orientation (0 when none was given).
        reached: both errors are within the tolerances.
    """

    q: np.ndarray
    position_error: float
    rotation_error: float
    reached: bool


class Arm:
    """One Kinova arm in a PyBullet world (a context manager; closes the client it created).

    Args:
        name: `j2s7s300` or `mico`.
        client: an existing client to load into (scenes share it); a new `p.DIRECT` client when None.
        base_position: base position in the world (m).
        base_orientation: base quaternion (x, y, z, w).
        gravity: set gravity −9.81 z on a client this arm created.
        time_step: physics step (s) on a client this arm created.

    Raises:
        ConfigError: unknown arm.
        SimulationError: the URDF cannot be loaded.
    """

    def __init__(
        self,
        name: str = "j2s7s300",
        client: BulletClient | None = None,
        base_position: Sequence[float] = (0.0, 0.0, 0.0),
        base_orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
        gravity: bool = True,
        time_step: float = 1.0 / 240.0,
    ) -> None:
        self.spec = arm_spec(name)
        self._own_client = client is None
        self.client: BulletClient = connect() if client is None else client
        if self._own_client:
            self.client.setGravity(0, 0, -9.81 if gravity else 0.0)
            self.client.setTimeStep(time_step)
        self.time_step = float(self.client.getPhysicsEngineParameters()["fixedTimeStep"])
        urdf = asset_path(self.spec.urdf)
        try:
            self.body = self.client.loadURDF(
                str(urdf), list(base_position), list(base_orientation), useFixedBase=True,
                flags=p.URDF_USE_INERTIA_FROM_FILE,
            )
        except p.error as exc:  # pragma: no cover - the asset ships with the package
            raise SimulationError(f"cannot load arm model: {exc}", urdf) from None
        self.base_position = np.asarray(base_position, float)
        self.base_orientation = np.asarray(base_orientation, float)
        names: dict[str, int] = {}
        self._movable: list[int] = []
        for j in range(self.client.getNumJoints(self.body)):
            info = self.client.getJointInfo(self.body, j)
            names[info[1].decode()] = j
            if info[2] != p.JOINT_FIXED:
                self._movable.append(j)
        pre = self.spec.prefix
        self.joint_names = tuple(f"{pre}_joint_{i + 1}" for i in range(self.spec.dof))
        self.joint_indices = np.array([names[n] for n in self.joint_names])
        self.finger_names = tuple(sorted(n for n in names if n.startswith(f"{pre}_joint_finger_")))
        self.finger_indices = np.array([names[n] for n in self.finger_names])
        self.ee_index = names[f"{pre}_joint_end_effector"]
        lower, upper = [], []
        for j in self.joint_indices:
            info = self.client.getJointInfo(self.body, int(j))
            lo, hi = float(info[8]), float(info[9])
            lower.append(lo if hi > lo else -np.inf)
            upper.append(hi if hi > lo else np.inf)
        self.lower = np.array(lower)
        self.upper = np.array(upper)
        self.continuous = ~np.isfinite(self.lower)
        self.finger_max = float(self.client.getJointInfo(self.body, int(self.finger_indices[0]))[9])
        # Link pairs checked for self-collision: not adjacent in the chain (and fingers only against the arm).
        self.arm_links = [-1, *[int(j) for j in self.joint_indices]]
        self._self_pairs = [
            (a, b) for i, a in enumerate(self.arm_links) for b in self.arm_links[i + 2:]
        ] + [(int(f), a) for f in self.finger_indices for a in self.arm_links[:-2]]
        self._tool = quat_from_yaw(self.spec.tool_yaw)
        self._tool_inv = quat_from_yaw(-self.spec.tool_yaw)
        self.set_joints(np.array(self.spec.home))
        self.set_gripper(self.finger_max)

    # -- lifecycle ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the client if this arm created it."""
        if self._own_client and self.client is not None:
            with contextlib.suppress(Exception):
                self.client.disconnect()
            self._own_client = False

    def __enter__(self) -> Arm:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def dof(self) -> int:
        """Number of arm joints."""
        return self.spec.dof

    # -- kinematics --------------------------------------------------------------------------------
    def set_joints(self, q: Vector) -> None:
        """Teleport the arm joints to `q` (rad), zero velocity."""
        for j, v in zip(self.joint_indices, np.asarray(q, float), strict=True):
            self.client.resetJointState(self.body, int(j), float(v), 0.0)

    def joints(self) -> np.ndarray:
        """Current arm joint angles (rad)."""
        return np.array([s[0] for s in self.client.getJointStates(self.body, [int(j) for j in self.joint_indices])])

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current tool-frame pose in the arm's base frame: position (3,), quaternion (x, y, z, w)."""
        state = self.client.getLinkState(self.body, self.ee_index, computeForwardKinematics=True)
        pos_w, quat_w = np.array(state[4]), np.array(state[5])
        return self.world_to_base(pos_w, quat_mul(quat_w, self._tool))

    def fk(self, q: Vector) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of the tool frame (base frame) at joint angles `q` (sets the arm to `q`)."""
        self.set_joints(q)
        return self.tool_pose()

    def fk_many(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """FK of (N, dof) joint angles → positions (N, 3) and quaternions (N, 4) in the base frame."""
        q = np.asarray(q, float)
        pos = np.empty((q.shape[0], 3))
        quat = np.empty((q.shape[0], 4))
        for i, qi in enumerate(q):
            pos[i], quat[i] = self.fk(qi)
        return pos, quat

    def world_to_base(self, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A world-frame pose expressed in the arm's base frame."""
        inv_p, inv_q = self.client.invertTransform(self.base_position.tolist(), self.base_orientation.tolist())
        out_p, out_q = self.client.multiplyTransforms(inv_p, inv_q, pos.tolist(), quat.tolist())
        return np.array(out_p), np.array(out_q)

    def base_to_world(self, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A base-frame pose expressed in the world frame."""
        out_p, out_q = self.client.multiplyTransforms(
            self.base_position.tolist(), self.base_orientation.tolist(), list(pos), list(quat)
        )
        return np.array(out_p), np.array(out_q)

    def ee_to_tool(self, quat_ee: np.ndarray) -> np.ndarray:
        """Tool-frame quaternion of an end-effector (URDF) orientation: pads close along the EE y axis,
        the hand approaches along the EE z axis."""
        return quat_mul(np.asarray(quat_ee, float), self._tool)

    def wrap_to_limits(self, q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Continuous joints to the turn nearest `reference`; limited joints clipped into their limits."""
        q = np.asarray(q, float).copy()
        ref = np.asarray(self.spec.home if reference is None else reference, float)
        c = self.continuous
        q[c] = ref[c] + (q[c] - ref[c] + np.pi) % (2 * np.pi) - np.pi
        q[~c] = np.clip(q[~c], self.lower[~c], self.upper[~c])
        return q

    def ik(
        self,
        position: Vector,
        orientation: Vector | None = None,
        seed: Vector | None = None,
        *,
        position_tolerance: float = 1e-3,
        rotation_tolerance: float = np.radians(2.0),
        max_iterations: int = 100,
        refinements: int = 12,
        restarts: int = 0,
    ) -> IKResult:
        """Inverse kinematics of the tool frame (base-frame target) with PyBullet's damped least squares.

        PyBullet's solver is run from `seed`, the arm is set to the answer, and the solve is repeated
        (`refinements` times at most) until the pose is within tolerance; joints are then put inside
        their limits and the final errors measured by FK.

        Args:
            position: target position (m) in the base frame.
            orientation: target tool quaternion (x, y, z, w); position-only IK when None.
            seed: starting joint angles (the previous solution along a path); `home` when None.
            position_tolerance: reached when FK is within this distance (m).
            rotation_tolerance: reached when FK is within this angle (rad).
            max_iterations: PyBullet iterations per solve.
            refinements: solves at most per start.
            restarts: when the seed's solve misses, retry from this many random starts (fixed sequence,
                deterministic).

        Returns:
            The best `IKResult` found.
        """
        seed_q = np.asarray(self.spec.home if seed is None else seed, float)
        best = self._ik_from(position, orientation, seed_q, position_tolerance, rotation_tolerance,
                             max_iterations, refinements)
        rng = np.random.default_rng(12345)
        lo = np.where(self.continuous, seed_q - np.pi, self.lower)
        hi = np.where(self.continuous, seed_q + np.pi, self.upper)
        for _ in range(restarts):
            if best.reached:
                break
            start = rng.uniform(lo, hi)
            res = self._ik_from(position, orientation, start, position_tolerance, rotation_tolerance,
                                max_iterations, refinements)
            res = IKResult(self.wrap_to_limits(res.q, seed_q), res.position_error, res.rotation_error, res.reached)
            if (res.reached and not best.reached) or (
                res.reached == best.reached
                and res.position_error + 0.1 * res.rotation_error < best.position_error + 0.1 * best.rotation_error
            ):
                best = res
        self.set_joints(best.q)
        return best

    def _ik_from(
        self,
        position: Vector,
        orientation: Vector | None,
        seed_q: np.ndarray,
        position_tolerance: float,
        rotation_tolerance: float,
        max_iterations: int,
        refinements: int,
    ) -> IKResult:
        pos_w, quat_w = self.base_to_world(
            np.asarray(position, float),
            np.array([0, 0, 0, 1.0]) if orientation is None else np.asarray(orientation, float),
        )
        target_ee = quat_mul(quat_w, self._tool_inv) if orientation is not None else None
        n_mov = len(self._movable)
        lower = np.full(n_mov, -1e3)
        upper = np.full(n_mov, 1e3)
        ranges = np.full(n_mov, 2e3)
        arm_pos = [self._movable.index(int(j)) for j in self.joint_indices]
        rest = np.zeros(n_mov)
        for k, m in enumerate(arm_pos):
            if self.continuous[k]:
                lower[m], upper[m] = seed_q[k] - 2 * np.pi, seed_q[k] + 2 * np.pi
            else:
                lower[m], upper[m] = self.lower[k], self.upper[k]
            ranges[m] = upper[m] - lower[m]
            rest[m] = seed_q[k]
        fingers = [self.client.getJointState(self.body, int(j))[0] for j in self.finger_indices]
        q = seed_q.copy()
        self.set_joints(q)
        best: IKResult | None = None
        for _ in range(max(1, refinements)):
            kwargs: dict[str, Any] = dict(
                lowerLimits=lower.tolist(), upperLimits=upper.tolist(), jointRanges=ranges.tolist(),
                restPoses=rest.tolist(), maxNumIterations=max_iterations, residualThreshold=IK_RESIDUAL,
            )
            if target_ee is not None:
                kwargs["targetOrientation"] = target_ee.tolist()
            sol = self.client.calculateInverseKinematics(self.body, self.ee_index, pos_w.tolist(), **kwargs)
            q = self.wrap_to_limits(np.array([sol[m] for m in arm_pos]), q)
            p_fk, q_fk = self.fk(q)
            e_pos = float(np.linalg.norm(p_fk - np.asarray(position, float)))
            e_rot = 0.0 if orientation is None else float(quat_angle(q_fk, np.asarray(orientation, float)))
            ok = e_pos <= position_tolerance and e_rot <= rotation_tolerance
            if best is None or (e_pos + 0.1 * e_rot) < (best.position_error + 0.1 * best.rotation_error):
                best = IKResult(q=q.copy(), position_error=e_pos, rotation_error=e_rot, reached=ok)
            if ok:
                break
            for k, m in enumerate(arm_pos):
                rest[m] = q[k]
        for j, v in zip(self.finger_indices, fingers, strict=True):
            self.client.resetJointState(self.body, int(j), v, 0.0)
        assert best is not None
        return best

    def limit_violations(self, q: np.ndarray, tolerance: float = np.radians(0.5)) -> np.ndarray:
        """(…, dof) bool: joint outside its limits by more than `tolerance` (rad)."""
        q = np.asarray(q, float)
        lo = np.where(self.continuous, -np.inf, self.lower)
        hi = np.where(self.continuous, np.inf, self.upper)
        return (q < lo - tolerance) | (q > hi + tolerance)

    # -- collisions --------------------------------------------------------------------------------
    def self_collisions(self, margin: float = COLLISION_MARGIN) -> list[tuple[int, int]]:
        """Pairs of non-adjacent links of the arm in contact at the current configuration."""
        out = []
        for a, b in self._self_pairs:
            if self.client.getClosestPoints(self.body, self.body, margin, linkIndexA=a, linkIndexB=b):
                out.append((a, b))
        return out

    def scene_collisions(self, bodies: Sequence[int], margin: float = COLLISION_MARGIN) -> list[tuple[int, int]]:
        """(arm link, body) pairs in contact between the arm and the given scene bodies."""
        out = []
        for body in bodies:
            for pt in self.client.getClosestPoints(self.body, int(body), margin):
                pair = (int(pt[3]), int(body))
                if pair not in out:
                    out.append(pair)
        return out

    def link_name(self, index: int) -> str:
        """Name of a link (−1 is the base)."""
        if index < 0:
            return f"{self.spec.prefix}_link_base"
        return self.client.getJointInfo(self.body, index)[12].decode()

    # -- gripper and motion ------------------------------------------------------------------------
    def set_gripper(self, opening: float) -> None:
        """Teleport the finger pads to a total opening (m) between opposite pads."""
        half = float(np.clip(opening / 2, 0.0, self.finger_max))
        for j in self.finger_indices:
            self.client.resetJointState(self.body, int(j), half, 0.0)

    def gripper_opening(self) -> float:
        """Current distance (m) between opposite pads."""
        return 2.0 * float(np.mean([self.client.getJointState(self.body, int(j))[0] for j in self.finger_indices]))

    def finger_angles_to_opening(self, angles: np.ndarray) -> np.ndarray:
        """Recorded Kinova finger angles (rad, 0 = open) → pad opening (m) of this model."""
        frac = np.clip(np.asarray(angles, float) / self.spec.finger_closed_rad, 0.0, 1.0)
        return 2.0 * self.finger_max * (1.0 - frac)

    def command(
        self,
        q: Vector,
        gripper_half: float | None = None,
        gripper_force: float = 40.0,
        arm_force: float = 500.0,
    ) -> None:
        """Position-control targets for the arm joints (and fingers, per-pad half opening in m)."""
        idx = [int(j) for j in self.joint_indices]
        self.client.setJointMotorControlArray(
            self.body, idx, p.POSITION_CONTROL, targetPositions=list(map(float, q)),
            forces=[arm_force] * len(idx), positionGains=[0.3] * len(idx),
        )
        if gripper_half is not None:
            fidx = [int(j) for j in self.finger_indices]
            self.client.setJointMotorControlArray(
                self.body, fidx, p.POSITION_CONTROL, targetPositions=[float(gripper_half)] * len(fidx),
                forces=[gripper_force] * len(fidx), positionGains=[0.05] * len(fidx),
                targetVelocities=[0.0] * len(fidx),
            )

    def step(self, n: int = 1) -> None:
        """Advance the physics `n` steps."""
        for _ in range(n):
            self.client.stepSimulation()

    # -- rendering ---------------------------------------------------------------------------------
    def render(
        self,
        width: int = 320,
        height: int = 240,
        target: Sequence[float] = (0.3, 0.0, 0.3),
        distance: float = 1.6,
        yaw: float = 45.0,
        pitch: float = -25.0,
        fov: float = 60.0,
    ) -> np.ndarray:
        """An RGB frame (height, width, 3) uint8 of the world with PyBullet's tiny renderer."""
        view = self.client.computeViewMatrixFromYawPitchRoll(list(target), distance, yaw, pitch, 0.0, 2)
        proj = self.client.computeProjectionMatrixFOV(fov, width / height, 0.05, 10.0)
        _, _, rgba, _, _ = self.client.getCameraImage(
            width, height, view, proj, renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()


def add_marker(
    client: BulletClient,
    position: Sequence[float],
    radius: float = 0.02,
    rgba: Sequence[float] = (1.0, 0.5, 0.0, 0.8),
    collide: bool = False,
) -> int:
    """A static sphere marker (a goal) in the world; visual only unless `collide`."""
    vis = client.createVisualShape(p.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba))
    col = client.createCollisionShape(p.GEOM_SPHERE, radius=radius) if collide else -1
    return int(client.createMultiBody(0.0, col, vis, list(position)))
