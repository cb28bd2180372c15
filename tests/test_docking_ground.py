"""`sa perceive docking --ground-from-cloud`: the camera's height and tilt from the floor in the cloud.

A rendered scene seen by a tilted camera (the pose is known from the renderer) must give back the height
and up axis; a cloud with only a table top, or with no horizontal plane, must say so; on the real PCL and
mOSD clouds (no recorded pose) every run says what it found and why there is no docking location.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sa_cli.algorithms.perception.cloud import camera_pose_from_transform
from sa_cli.algorithms.perception.docking import DockingConfig, detect_docking, estimate_ground
from sa_cli.config import replace


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


@pytest.fixture(scope="module")
def tilted() -> tuple[np.ndarray, dict, np.ndarray]:
    """A rectangular table seen from 1.45 m up, looking at the floor under it (pitched down ~25.6°)."""
    from sa_cli.sim import scenes as sc

    scene = sc.make_docking_scene(0, 3, configuration="rect_table")
    view = {"view": 0, "eye": [0.4, -3.0, 1.45], "target": [0.0, 0.0, 0.0]}
    optical = sc.render_scene_views(scene, [view], frame="optical")[0]
    level = sc.render_scene_views(scene, [view], frame="level")[0]
    return optical["xyz"].reshape(-1, 3), {"optical": optical, "level": level}, np.asarray(scene["structure"]["height"])


def _finite(xyz: np.ndarray) -> np.ndarray:
    return xyz[np.all(np.isfinite(xyz), axis=1)]


def test_tilted_camera_height_and_tilt_recovered(tilted: tuple[np.ndarray, dict, np.ndarray]) -> None:
    xyz, renders, table_height = tilted
    true_h, true_up = camera_pose_from_transform(renders["optical"]["world_from_camera"])
    assert true_h == pytest.approx(1.45)
    true_tilt = _angle_deg(true_up, np.array([0.0, -1.0, 0.0]))
    assert true_tilt == pytest.approx(np.degrees(np.arctan2(1.45, np.hypot(0.4, 3.0))), abs=0.01)  # 25.6°
    est = estimate_ground(_finite(xyz))
    assert est.kind == "floor"
    assert est.camera_height == pytest.approx(true_h, abs=0.01)
    assert _angle_deg(est.up_axis, true_up) < 0.3
    assert est.tilt_deg == pytest.approx(true_tilt, abs=0.3)
    # the table top is the highest plane of the family, its height above the floor the scene's
    heights = [est.camera_height - pl["below_camera_m"] for pl in est.planes]
    assert max(heights) == pytest.approx(float(table_height), abs=0.02)


def test_docking_with_the_estimated_pose_equals_the_level_frame_with_the_true_pose(
    tilted: tuple[np.ndarray, dict, np.ndarray],
) -> None:
    xyz, renders, table_height = tilted
    est = estimate_ground(_finite(xyz))
    cfg = replace(DockingConfig(), camera_height=float(est.camera_height), up_axis=tuple(est.up_axis))
    tilted_res = detect_docking(_finite(xyz), cfg)
    level_res = detect_docking(_finite(renders["level"]["xyz"].reshape(-1, 3)),
                               replace(DockingConfig(), camera_height=1.45))
    assert [s.shape for s in tilted_res.structures] == ["rectangular"]
    assert tilted_res.structures[0].height == pytest.approx(float(table_height), abs=0.02)
    assert [loc.status for loc in tilted_res.locations] == [loc.status for loc in level_res.locations]
    np.testing.assert_allclose([loc.ground for loc in tilted_res.locations],
                               [loc.ground for loc in level_res.locations], atol=0.03)


def _table_top(rng: np.random.Generator, below: float, pitch_deg: float, with_wall: bool) -> np.ndarray:
    """A 1.2 × 0.8 m table top `below` m under a camera pitched down by `pitch_deg` (optical frame)."""
    u, v = rng.uniform(-0.6, 0.6, 20000), rng.uniform(0.6, 1.4, 20000)
    world = np.column_stack([u, v, np.full_like(u, -below)])  # x right, y forward, z up; camera at 0
    if with_wall:  # a wall 2 m ahead reaching down to the floor, below the table top
        a, z = rng.uniform(-1.5, 1.5, 8000), rng.uniform(-1.3, 0.5, 8000)
        world = np.vstack([world, np.column_stack([a, np.full_like(a, 2.0), z])])
    p = np.radians(pitch_deg)
    forward = np.array([0.0, np.cos(p), -np.sin(p)])
    down = np.array([0.0, -np.sin(p), -np.cos(p)])
    right = np.array([1.0, 0.0, 0.0])
    return world @ np.column_stack([right, down, forward])  # optical: x right, y down, z forward


@pytest.mark.parametrize("with_wall", [False, True])
def test_only_a_table_top_in_view_is_said(with_wall: bool) -> None:
    xyz = _table_top(np.random.default_rng(1), 0.55, 35.0, with_wall)
    est = estimate_ground(xyz)
    assert est.kind == "table_top" and np.isnan(est.camera_height)
    assert est.tilt_deg == pytest.approx(35.0, abs=0.5)
    assert est.planes[0]["below_camera_m"] == pytest.approx(0.55, abs=0.01)
    assert "only a table top" in est.reason
    assert ("points below it" in est.reason) == with_wall


def test_no_horizontal_plane() -> None:
    rng = np.random.default_rng(2)
    a, z = rng.uniform(-1, 1, 5000), rng.uniform(-1, 1, 5000)
    wall = np.column_stack([a, z, np.full_like(a, 2.0)])  # facing the camera: normal 90° from up
    est = estimate_ground(wall)
    assert est.kind == "none" and "no horizontal plane" in est.reason


def test_cli_table_top_cloud_says_why(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from sa_cli.cli import app

    np.savez(tmp_path / "top.npz", xyz=_table_top(np.random.default_rng(3), 0.55, 35.0, True).astype(np.float32))
    res = CliRunner().invoke(app, ["perceive", "docking", str(tmp_path / "top.npz"), "--ground-from-cloud", "--json"])
    assert res.exit_code == 0, res.output
    record = json.loads(res.stdout[res.stdout.index("{"):])["records"][0]
    assert record["ground"]["kind"] == "table_top" and record["pose_source"] == "config"
    assert record["ground"]["tilt_deg"] == pytest.approx(35.0, abs=0.5)
    assert record["no_locations_reason"]
    assert any("only a table top" in w and "--camera-height" in w for w in record["warnings"])


# ------------------------------------------------------------------------ real clouds (external)

REAL = {
    "pcldata_tutorials_table_scene_mug_stereo_textured.pcd": "table_top",
    "magicmirror_table_scene_lms400_downsampled.pcd": "floor",
    "pcldata_segmentation_mOSD_test_test0.pcd": "table_top",
}


@pytest.mark.external
@pytest.mark.parametrize("name", sorted(REAL))
def test_real_clouds_without_pose_say_what_they_see(external: Path, name: str) -> None:
    from typer.testing import CliRunner

    from sa_cli.cli import app

    res = CliRunner().invoke(app, ["perceive", "docking", str(external / "pcl" / name), "--ground-from-cloud",
                                   "--json"])
    assert res.exit_code == 0, res.output
    record = json.loads(res.stdout[res.stdout.index("{"):])["records"][0]
    ground = record["ground"]
    assert ground["kind"] == REAL[name]
    assert record["locations"] == [] and record["no_locations_reason"]
    assert record["warnings"]
    if name.startswith("magicmirror"):
        # the LMS400 scan: floor 1.18 m below the scanner, the table top 0.68 m above it (below τ = 28 in)
        assert record["pose_source"] == "ground-from-cloud"
        assert ground["camera_height"] == pytest.approx(1.18, abs=0.02)
        table = max(ground["camera_height"] - pl["below_camera_m"] for pl in ground["planes"])
        assert table == pytest.approx(0.68, abs=0.02) and table < 28 * 0.0254
    else:
        assert record["pose_source"] == "config" and ground["camera_height"] is None
        assert any("only a table top" in w for w in record["warnings"])
    # without the option the run still says why nothing was found, and points at the option
    plain = CliRunner().invoke(app, ["perceive", "docking", str(external / "pcl" / name), "--json"])
    assert plain.exit_code == 0
    rec = json.loads(plain.stdout[plain.stdout.index("{"):])["records"][0]
    assert rec["no_locations_reason"] and any("--ground-from-cloud" in w for w in rec["warnings"])
