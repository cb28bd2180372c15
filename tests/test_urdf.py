"""The numpy URDF chain (sa_cli.replay.urdf): against PyBullet's FK of the simulator's arms, and by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sa_cli.errors import SchemaError
from sa_cli.replay.urdf import asset_chain, load_chain, quat_mul, rpy_matrix, rpy_quat


def _canonical(q: np.ndarray) -> np.ndarray:
    """q and -q are one rotation: the sign that makes the largest |component| positive."""
    big = np.take_along_axis(q, np.abs(q).argmax(axis=1)[:, None], axis=1)
    return q * np.sign(big)


@pytest.mark.parametrize(("model", "tip", "tool_yaw"), [
    ("mico", "m1n6s200_end_effector", 0.0),
    ("j2s7s300", "j2s7s300_end_effector", -np.pi / 2),
])
def test_fk_equals_pybullet_on_random_joint_angles(model: str, tip: str, tool_yaw: float) -> None:
    from sa_cli.sim.arm import Arm

    rng = np.random.default_rng(7)
    with Arm(model, gravity=False) as arm:
        chain = asset_chain(arm.spec.urdf, tip)
        assert chain.movable == arm.joint_names
        q = rng.uniform(-2 * np.pi, 2 * np.pi, (200, arm.dof))
        pos_b, quat_b = arm.fk_many(q)
    pos, quat = chain.fk(q)
    # sim.arm's tool frame is the URDF end effector turned by tool_yaw about its z axis
    quat = quat_mul(quat, rpy_quat(0.0, 0.0, tool_yaw))
    quat_b = quat_b / np.linalg.norm(quat_b, axis=1, keepdims=True)
    np.testing.assert_allclose(pos, pos_b, rtol=0, atol=1e-6)
    np.testing.assert_allclose(_canonical(quat), _canonical(quat_b), rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)


PLANAR = """<robot name="planar">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="slide"/><link name="tip"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="1 0 0"/><axis xyz="0 0 2"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="s" type="prismatic"><parent link="l2"/><child link="slide"/>
    <origin xyz="2 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>
  <joint name="fix" type="fixed"><parent link="slide"/><child link="tip"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/></joint>
</robot>
"""


def test_planar_chain_by_hand(tmp_path: Path) -> None:
    path = tmp_path / "planar.urdf"
    path.write_text(PLANAR)
    chain = load_chain(path, "tip")
    assert chain.movable == ("j1", "j2", "s")
    a, b, d = 0.3, -0.8, 0.25
    pos, quat = chain.fk(np.array([[a, b, d], [0.0, 0.0, 0.0]]))
    # planar arm in z = 0.5: link 1 of length 1, link 2 of length 2 + the slide d, both turning about z
    want = [np.cos(a) + (2 + d) * np.cos(a + b), np.sin(a) + (2 + d) * np.sin(a + b), 0.5]
    np.testing.assert_allclose(pos[0], want, atol=1e-12)
    np.testing.assert_allclose(pos[1], [3.0, 0.0, 0.5], atol=1e-12)
    # orientation: about z by a + b, then the fixed +90 degrees about x
    h, r = (a + b) / 2, np.sqrt(0.5)
    want_q = quat_mul(np.array([0.0, 0.0, np.sin(h), np.cos(h)]), np.array([r, 0.0, 0.0, r]))
    np.testing.assert_allclose(quat[0], want_q, atol=1e-12)
    np.testing.assert_allclose(quat[1], [r, 0.0, 0.0, r], atol=1e-12)


def test_rpy_matrix_and_quaternion_agree() -> None:
    from scipy.spatial.transform import Rotation

    for rpy in [(0.1, -0.4, 2.0), (np.pi, 0.0, np.pi / 2), (-1.2, 1.5, -3.0)]:
        want = Rotation.from_euler("xyz", rpy)  # extrinsic x, y, z = Rz Ry Rx (the URDF convention)
        np.testing.assert_allclose(rpy_matrix(*rpy), want.as_matrix(), atol=1e-12)
        np.testing.assert_allclose(_canonical(rpy_quat(*rpy)[None]), _canonical(want.as_quat()[None]), atol=1e-12)


def test_bad_urdf_is_a_schema_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.urdf"
    path.write_text(PLANAR.replace('type="prismatic"', 'type="planar"'))
    with pytest.raises(SchemaError, match="type 'planar' not supported"):
        load_chain(path, "tip")
    path.write_text(PLANAR.replace('<origin xyz="1 0 0"/>', '<origin xyz="1 0"/>'))
    with pytest.raises(SchemaError, match="j2 origin: xyz='1 0' is not three"):
        load_chain(path, "tip")
    path.write_text(PLANAR)
    with pytest.raises(SchemaError, match="no joint has child link 'hand'"):
        load_chain(path, "hand")
    path.write_text("<robot")
    with pytest.raises(SchemaError, match="not a readable URDF"):
        load_chain(path, "tip")
    path.write_text(PLANAR)
    with pytest.raises(ValueError, match=r"expected \(N, 3\) joint values"):
        load_chain(path, "tip").fk(np.zeros((2, 2)))


def test_replay_does_not_load_the_simulator() -> None:
    import subprocess
    import sys

    code = ("import sys, numpy as np; from sa_cli.replay.harmonic import fk_orientation; "
            "fk_orientation(np.zeros((3, 6))); "
            "print(any(m.startswith(('sa_cli.sim', 'pybullet')) for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
