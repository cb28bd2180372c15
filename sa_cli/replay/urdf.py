"""Forward kinematics of a URDF joint chain in plain numpy, vectorised over samples.

Replay needs the pose of a recorded arm's tool from its logged joint angles (HARMONIC logs joints and the
fork-tip position, not the orientation: docs/harmonic.md). This module reads the kinematic part of a URDF
(joints' ``origin xyz/rpy``, ``axis``, type, parent and child links) and composes the chain from the root
link to a named link, for N joint vectors at once, with no physics engine (the simulator's `sa_cli.sim.arm`
loads the same asset into PyBullet; a test checks both agree to 1e-6).

URDF conventions (ROS REP 103 / the URDF spec): a joint's origin is the child frame in the parent frame,
translation ``xyz`` then rotation ``rpy`` = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes x, y, z); a revolute or
continuous joint then rotates the child about ``axis`` (in the joint frame) by q, a prismatic joint
translates along it by q; a fixed joint adds its origin only. Link poses are link frames (not the inertial
or visual frames).
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sa_cli.data import FloatArray
from sa_cli.errors import SchemaError
from sa_cli.resources import assets_dir

MOVABLE = ("revolute", "continuous", "prismatic")
KNOWN_TYPES = (*MOVABLE, "fixed")


@dataclass(frozen=True)
class Joint:
    """One URDF joint: its origin (child frame in the parent link's frame) and its motion.

    Attributes:
        name: joint name.
        kind: ``revolute``, ``continuous``, ``prismatic`` or ``fixed``.
        parent: parent link name.
        child: child link name.
        xyz: origin translation (m), shape (3,).
        rotation: origin rotation matrix Rz(yaw) Ry(pitch) Rx(roll), shape (3, 3).
        quat: the same rotation as a unit quaternion (x, y, z, w), shape (4,).
        axis: unit motion axis in the joint frame, shape (3,) (URDF default 1 0 0).
    """

    name: str
    kind: str
    parent: str
    child: str
    xyz: FloatArray
    rotation: FloatArray
    quat: FloatArray
    axis: FloatArray


def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """The URDF origin rotation Rz(yaw) Ry(pitch) Rx(roll) as a (3, 3) matrix."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rpy_quat(roll: float, pitch: float, yaw: float) -> FloatArray:
    """The URDF origin rotation Rz(yaw) Ry(pitch) Rx(roll) as a quaternion (x, y, z, w) (half-angle products)."""
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ])


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton products a * b of quaternions (x, y, z, w), broadcast over leading axes."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def _vector(elem: ET.Element | None, attr: str, default: str, what: str, path: Path) -> FloatArray:
    text = default if elem is None else elem.get(attr, default)
    try:
        v = np.array([float(s) for s in text.split()], float)
    except ValueError:
        raise SchemaError(f"{what}: {attr}={text!r} is not three numbers", path) from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SchemaError(f"{what}: {attr}={text!r} is not three finite numbers", path)
    return v


def parse_joints(path: Path) -> dict[str, Joint]:
    """The joints of a URDF file by child link name (each link has at most one parent joint).

    Raises:
        SchemaError: not XML, or a joint without parent/child, of an unknown type, with bad numbers or a zero
            axis.
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise SchemaError(f"not a readable URDF: {exc}", path) from None
    out: dict[str, Joint] = {}
    for j in root.iter("joint"):
        name = j.get("name", "?")
        kind = j.get("type", "")
        parent, child = j.find("parent"), j.find("child")
        if kind not in KNOWN_TYPES:
            raise SchemaError(f"joint {name}: type {kind!r} not supported (known: {', '.join(KNOWN_TYPES)})", path)
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise SchemaError(f"joint {name}: needs <parent link=...> and <child link=...>", path)
        origin = j.find("origin")
        xyz = _vector(origin, "xyz", "0 0 0", f"joint {name} origin", path)
        rpy = _vector(origin, "rpy", "0 0 0", f"joint {name} origin", path)
        axis = _vector(j.find("axis"), "xyz", "1 0 0", f"joint {name} axis", path)
        norm = float(np.linalg.norm(axis))
        if kind in MOVABLE and norm == 0.0:
            raise SchemaError(f"joint {name}: zero axis", path)
        out[str(child.get("link"))] = Joint(
            name, kind, str(parent.get("link")), str(child.get("link")), xyz, rpy_matrix(*rpy.tolist()),
            rpy_quat(*rpy.tolist()), axis / norm if norm else axis,
        )
    return out


@dataclass(frozen=True)
class Chain:
    """The joints from a URDF's root link to one link, in order (root first).

    Attributes:
        joints: every joint on the path, fixed ones included.
        source: the URDF file.
    """

    joints: tuple[Joint, ...]
    source: Path

    @property
    def movable(self) -> tuple[str, ...]:
        """Names of the movable joints, in chain order: the columns `fk` expects."""
        return tuple(j.name for j in self.joints if j.kind in MOVABLE)

    def fk(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pose of the chain's last link in the root frame for (N, D) joint values (rad, or m for prismatic).

        The orientation is composed as quaternions joint by joint (origin, then the joint's rotation
        ``(sin(q/2) axis, cos(q/2))``), so it varies smoothly with the joint angles (no sign switches of a
        matrix-to-quaternion conversion along a path); it is normalised once at the end.

        Returns:
            positions (N, 3) and unit quaternions (x, y, z, w), shape (N, 4).

        Raises:
            ValueError: `q` does not have one column per movable joint.
        """
        q = np.asarray(q, float)
        d = len(self.movable)
        if q.ndim != 2 or q.shape[1] != d:
            raise ValueError(f"expected (N, {d}) joint values for {', '.join(self.movable)}, got {q.shape}")
        n = q.shape[0]
        pos = np.zeros((n, 3))
        rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        quat = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (n, 4)).copy()
        k = 0
        for j in self.joints:
            pos = pos + rot @ j.xyz
            rot = rot @ j.rotation
            quat = quat_mul(quat, j.quat)
            if j.kind == "prismatic":
                pos = pos + (rot @ j.axis) * q[:, k, None]
            elif j.kind in MOVABLE:
                half = q[:, k] / 2
                rot = rot @ axis_rotations(j.axis, q[:, k])
                quat = quat_mul(quat, np.concatenate([np.sin(half)[:, None] * j.axis, np.cos(half)[:, None]], axis=1))
            k += j.kind in MOVABLE
        out: FloatArray = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        return pos, out


def axis_rotations(axis: FloatArray, angles: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3) about a unit `axis` by each of `angles` (Rodrigues' formula)."""
    x, y, z = axis.tolist()
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    out: FloatArray = np.eye(3) + s * k + (1.0 - c) * (k @ k)
    return out


def load_chain(path: Path, tip: str) -> Chain:
    """The chain of joints from `path`'s root link to link `tip`.

    Raises:
        SchemaError: unreadable URDF, or no link `tip`, or a loop in the parent links.
    """
    path = Path(path)
    by_child = parse_joints(path)
    if tip not in by_child:
        raise SchemaError(f"no joint has child link {tip!r}", path)
    chain: list[Joint] = []
    link = tip
    while link in by_child:
        j = by_child[link]
        chain.append(j)
        link = j.parent
        if len(chain) > len(by_child):
            raise SchemaError(f"the parent links above {tip!r} form a loop", path)
    return Chain(tuple(reversed(chain)), path)


@functools.lru_cache(maxsize=8)
def asset_chain(file_name: str, tip: str) -> Chain:
    """`load_chain` of a URDF shipped with sa (`sa_cli.resources.assets_dir`, the simulator's arm models),
    parsed once per process."""
    return load_chain(assets_dir() / file_name, tip)
